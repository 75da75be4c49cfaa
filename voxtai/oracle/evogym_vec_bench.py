"""Time EvoGym 2.0.0's gymnasium.vector.SyncVectorEnv of one task and body, on request.

Run with a Python that has `evogym==2.0.0`: python evogym_vec_bench.py TASK BODY_JSON, then one
JSON request per stdin line, {"num_envs": N, "steps": K}, answered by one JSON line
{"env_steps": ..., "seconds": ...}. Each N's vector env is built once (untimed) and kept, so
repeated requests time only stepping, with the benchmark's sine actions and autoreset.
Stdout carries the answers only: EvoGym prints a banner when it loads, which would otherwise be
read as the first answer and pair every later answer with the request before it (and let the
caller time voxtai while EvoGym still works on the request whose answer it has not read).
"""

import json
import math
import os
import sys
import time

import numpy as np


def sine_actions(t, shape):
    return np.broadcast_to(1.1 + 0.5 * np.sin(2 * math.pi * t / 25 + 0.9 * np.arange(shape[1])), shape).copy()


def main():
    answers = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)  # whatever EvoGym (Python or C++) prints goes to stderr
    import gymnasium as gym
    import evogym.envs  # noqa: F401  (registers the tasks)
    from evogym import get_full_connectivity

    task, body = sys.argv[1], np.array(json.loads(sys.argv[2]))
    envs, clocks = {}, {}
    for line in sys.stdin:
        job = json.loads(line)
        n = job["num_envs"]
        if n not in envs:
            make = lambda: gym.make(task, body=body, connections=get_full_connectivity(body))  # noqa: E731
            envs[n] = gym.vector.SyncVectorEnv([make] * n)
            envs[n].reset(seed=0)
            clocks[n] = 0
        env = envs[n]
        start = time.perf_counter()
        for _ in range(job["steps"]):
            env.step(sine_actions(clocks[n], env.action_space.shape))
            clocks[n] += 1
        print(json.dumps({"env_steps": n * job["steps"], "seconds": time.perf_counter() - start}), file=answers,
              flush=True)


if __name__ == "__main__":
    main()
