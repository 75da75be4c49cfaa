"""Export every task's world from EvoGym 2.0.0 into voxtai's own data files.

Run under the EvoGym interpreter (voxtai never imports EvoGym):
    evogym-venv/bin/python scripts/record_worlds.py voxtai/sim/data/worlds

Per task, `<task>.json` holds the episode length, the robot's start cell (lower-left corner of
the body array, world grid units), the sight distance of the floor/ceiling observation where the
task has one, every terrain object (made of fixed voxels only, at the same place in every episode)
and every other body of the world (packages, beams, loose blocks, soft bridges pinned by fixed
voxels; Catcher-v0's pegs, which move with its random draw): each with its lower-left cell, its
structure (row 0 = top, as a body matrix; every object is checked to be fully connected, as voxtai
builds it) and, to test voxtai's meshes against, the points EvoGym built for it at reset (voxel
units, EvoGym's point order). Catcher-v0 is recorded with its random offsets at zero: its `draws`
key names the bodies that its draw moves.
"""

import json
import random
import sys
from unittest import mock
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
    "BridgeWalker-v0", "CaveCrawler-v0", "Climber-v1", "Traverser-v0", "BidirectionalWalker-v0",
    "Carrier-v0", "Carrier-v1", "Pusher-v0", "Pusher-v1", "Thrower-v0", "Catcher-v0",
    "BeamToppler-v0", "BeamSlider-v0", "Lifter-v0",
]
DRAWN = {"Catcher-v0": ["package", "peg1", "peg2"]}  # bodies placed by the task's random draw
PROBE = np.array([[4, 4, 4], [4, 0, 4]])  # any valid body: the world does not depend on it


def record(task: str) -> dict:
    with mock.patch.object(random, "randint", lambda lo, hi: 0):  # Catcher-v0's offsets at zero
        env = gym.make(task, body=PROBE, connections=get_full_connectivity(PROBE))
        env.reset(seed=0)
    base = env.unwrapped
    objects = base.world.objects
    terrain, bodies = [], []
    for name in sorted(n for n in objects if n != "robot"):
        obj = objects[name]
        structure = obj.get_structure()
        pairs = {tuple(sorted(p)) for p in np.asarray(obj.get_connections()).reshape(2, -1).T.tolist()}
        if pairs != {tuple(sorted(p)) for p in get_full_connectivity(structure).T.tolist()}:
            raise SystemExit(f"{task}: object {name} is not fully connected; voxtai assumes it is")
        fixed = not set(np.unique(structure)) - {0, 5} and name not in DRAWN.get(task, [])
        (terrain if fixed else bodies).append({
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
    if bodies:
        world["bodies"] = bodies
    if task in DRAWN:
        world["draws"] = DRAWN[task]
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
        sizes = ", ".join(f"{t['name']} {np.count_nonzero(t['structure'])}"
                          for t in world["terrain"] + world.get("bodies", []))
        print(f"{task}: {world['max_episode_steps']} steps, robot at {world['robot_cell']}, {sizes}")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "voxtai/sim/data/worlds")
