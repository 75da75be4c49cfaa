"""Time EvoGym 2.0.0's env.step on one task (Walker-v0 by default) for given bodies, in one process.

Run with a Python that has `evogym==2.0.0`: python evogym_bench.py JOB.json -> JSON on stdout.
JOB: {"bodies": [[[...]]], "steps": N, "task": "UpStepper-v0" (optional)}. Actions are the benchmark's sine schedule.
"""

import json
import math
import os
import sys
import time

import numpy as np


def sine_actions(t, n):
    return 1.1 + 0.5 * np.sin(2 * math.pi * t / 25 + 0.9 * np.arange(n))


def time_body(task, body, steps):
    """(robot-steps, seconds stepping) of one body on `task`."""
    import gymnasium as gym
    import evogym.envs  # noqa: F401  (registers the tasks)
    from evogym import get_full_connectivity

    env = gym.make(task, body=body, connections=get_full_connectivity(body))
    env.reset(seed=0)
    n = env.action_space.shape[0]
    start = time.perf_counter()
    for t in range(steps):
        _, _, terminated, truncated, _ = env.step(sine_actions(t, n))
        if terminated or truncated:
            env.reset(seed=0)
    seconds = time.perf_counter() - start
    env.close()
    return steps, seconds


def main():
    """Each body in a forked child: EvoGym 2.0.0 crashes building a second Traverser-v0 world in one
    process (a segmentation fault in its world set-up), and a fresh process per body keeps one
    body's leftovers from another's timing. Only the stepping loop is timed."""
    job = json.load(open(sys.argv[1]))
    total_steps = 0
    total_time = 0.0
    for body in job["bodies"]:
        read, write = os.pipe()
        pid = os.fork()
        if pid == 0:
            os.close(read)
            try:
                result = time_body(job.get("task", "Walker-v0"), np.array(body), job["steps"])
            except BaseException as exc:  # the parent says what went wrong
                os.write(write, json.dumps({"error": f"{type(exc).__name__}: {exc}"}).encode())
                os._exit(1)
            os.write(write, json.dumps(result).encode())
            os._exit(0)
        os.close(write)
        with os.fdopen(read) as pipe:
            text = pipe.read()
        _, status = os.waitpid(pid, 0)
        reply = json.loads(text) if text else {"error": f"EvoGym died on a body (wait status {status})"}
        if status != 0 or isinstance(reply, dict):
            sys.exit(reply.get("error", "EvoGym failed") if isinstance(reply, dict) else "EvoGym failed")
        steps, seconds = reply
        total_steps += steps
        total_time += seconds
    print(json.dumps({"robot_steps": total_steps, "seconds": total_time}))


if __name__ == "__main__":
    main()
