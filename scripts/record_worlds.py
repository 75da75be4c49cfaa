"""Export every fixed-terrain task's world from EvoGym 2.0.0 into voxtai's own data files.

Run under the EvoGym interpreter (voxtai never imports EvoGym):
    evogym-venv/bin/python scripts/record_worlds.py voxtai/sim/data/worlds

Per task, `<task>.json` holds the episode length, the robot's start cell (lower-left corner of
the body array, world grid units), the sight distance of the floor/ceiling observation where the
task has one, and every terrain object: its lower-left cell, its structure (row 0 = top, as a body
matrix; every object is checked to be fully connected, as voxtai builds it) and, to test voxtai's
terrain mesh against, the points EvoGym built for it at reset (voxel units, EvoGym's point order).
"""

import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

import evogym.envs  # noqa: F401  (registers the tasks)
from evogym import get_full_connectivity

TASKS = [
    "Walker-v0", "UpStepper-v0", "DownStepper-v0", "ObstacleTraverser-v0", "ObstacleTraverser-v1",
    "Hurdler-v0", "GapJumper-v0", "PlatformJumper-v0", "Climber-v0", "Climber-v2", "Jumper-v0",
    "Flipper-v0", "Balancer-v0", "Balancer-v1", "AreaMaximizer-v0", "AreaMinimizer-v0",
    "WingspanMazimizer-v0", "HeightMaximizer-v0",
]
PROBE = np.array([[4, 4, 4], [4, 0, 4]])  # any valid body: the world does not depend on it


def record(task: str) -> dict:
    env = gym.make(task, body=PROBE, connections=get_full_connectivity(PROBE))
    env.reset(seed=0)
    base = env.unwrapped
    objects = base.world.objects
    terrain = []
    for name in sorted(n for n in objects if n != "robot"):
        obj = objects[name]
        structure = obj.get_structure()
        if set(np.unique(structure)) - {0, 5}:
            raise SystemExit(f"{task}: object {name} is not fixed terrain")
        pairs = {tuple(sorted(p)) for p in np.asarray(obj.get_connections()).reshape(2, -1).T.tolist()}
        if pairs != {tuple(sorted(p)) for p in get_full_connectivity(structure).T.tolist()}:
            raise SystemExit(f"{task}: object {name} is not fully connected; voxtai assumes it is")
        terrain.append({
            "name": name,
            "cell": list(obj.get_pos()),
            "structure": structure.tolist(),
            "points": base.sim.object_pos_at_time(0, name).tolist(),
        })
    world = {
        "task": task,
        "max_episode_steps": int(env.spec.max_episode_steps),
        "robot_cell": list(objects["robot"].get_pos()),
        "terrain": terrain,
    }
    if hasattr(base, "sight_dist"):
        world["sight_dist"] = int(base.sight_dist)
    env.close()
    return world


def main(out: str) -> None:
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    for task in TASKS:
        world = record(task)
        (folder / f"{task}.json").write_text(json.dumps(world, separators=(",", ":")) + "\n")
        sizes = ", ".join(f"{t['name']} {np.count_nonzero(t['structure'])}" for t in world["terrain"])
        print(f"{task}: {world['max_episode_steps']} steps, robot at {world['robot_cell']}, {sizes}")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "voxtai/sim/data/worlds")
