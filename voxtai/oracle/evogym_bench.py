"""Time EvoGym 2.0.0's env.step on one task (Walker-v0 by default) for given bodies, in one process.

Run with a Python that has `evogym==2.0.0`: python evogym_bench.py JOB.json -> JSON on stdout.
JOB: {"bodies": [[[...]]], "steps": N, "task": "UpStepper-v0" (optional)}. Actions are the benchmark's sine schedule.
"""

import json
import math
import sys
import time

import numpy as np


def sine_actions(t, n):
    return 1.1 + 0.5 * np.sin(2 * math.pi * t / 25 + 0.9 * np.arange(n))


def main():
    job = json.load(open(sys.argv[1]))
    import gymnasium as gym
    import evogym.envs  # noqa: F401  (registers the tasks)
    from evogym import get_full_connectivity

    total_steps = 0
    total_time = 0.0
    for body in job["bodies"]:
        body = np.array(body)
        env = gym.make(job.get("task", "Walker-v0"), body=body, connections=get_full_connectivity(body))
        env.reset(seed=0)
        n = env.action_space.shape[0]
        start = time.perf_counter()
        for t in range(job["steps"]):
            _, _, terminated, truncated, _ = env.step(sine_actions(t, n))
            total_steps += 1
            if terminated or truncated:
                env.reset(seed=0)
        total_time += time.perf_counter() - start
        env.close()
    print(json.dumps({"robot_steps": total_steps, "seconds": total_time}))


if __name__ == "__main__":
    main()
