"""How much of each world with other bodies moves: the parts the kernel integrates per substep
against the parts fixed voxels pin, for a robot in each world (docs/tasks.md's size table).

    python scripts/world_sizes.py [--body biped] [--task Climber-v1 ...]

Points: moving, fixed beside a moving point (integrated inside RK4's stages: their stage positions
reach the moving points through a spring), fixed deeper in; springs: live, inert (mesh.inert_edges,
skipped); surface voxels: with a corner that can move, pinned (all four corners fixed; their boxes
are computed once per kernel call). The world's terrain (worlds.TerrainArrays) is not a body and
is not counted.
"""

import argparse

import numpy as np

from voxtai.sim.body import named_body
from voxtai.sim.mesh import build_mesh, fixed_points, inert_edges, integrated_points, side_flags
from voxtai.sim.scene import combine
from voxtai.sim.worlds import load_world

WORLDS = ("BidirectionalWalker-v0", "Carrier-v0", "Carrier-v1", "Pusher-v0", "Pusher-v1", "Thrower-v0", "Catcher-v0",
          "BeamToppler-v0", "BeamSlider-v0", "Lifter-v0", "BridgeWalker-v0", "CaveCrawler-v0", "Climber-v1",
          "Traverser-v0")


def world_sizes(task: str, body: np.ndarray) -> dict[str, int]:
    """Counts of the scene of `body` in `task`'s world, as the kernel sees them."""
    world = load_world(task)
    mesh = combine(build_mesh(body, "robot", world.robot_cell), world).mesh
    fixed = fixed_points(mesh)
    inert = inert_edges(mesh)
    beside_moving = integrated_points(mesh) & fixed
    surface = (side_flags(mesh) & 1).any(axis=1)
    pinned = fixed[mesh.voxel_points].all(axis=1)
    return {
        "points": mesh.n_points, "moving points": int(np.count_nonzero(~fixed)),
        "fixed beside moving": int(np.count_nonzero(beside_moving)),
        "fixed deeper": int(np.count_nonzero(fixed & ~beside_moving)),
        "springs": mesh.n_edges, "live springs": int(np.count_nonzero(~inert)),
        "inert springs": int(np.count_nonzero(inert)),
        "surface voxels": int(np.count_nonzero(surface)), "moving surface": int(np.count_nonzero(surface & ~pinned)),
        "pinned surface": int(np.count_nonzero(surface & pinned)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--body", default="biped", help="a named body (voxtai.sim.body.named_body)")
    parser.add_argument("--task", nargs="*", default=list(WORLDS))
    args = parser.parse_args()
    body = named_body(args.body)
    print(f"| task ({args.body}) | points: moving / fixed beside moving / fixed deeper | springs: live / inert "
          "| surface voxels: movable / pinned |")
    print("|---|---|---|---|")
    for task in args.task:
        s = world_sizes(task, body)
        print(f"| {task} | {s['points']}: {s['moving points']} / {s['fixed beside moving']} / {s['fixed deeper']} "
              f"| {s['springs']}: {s['live springs']} / {s['inert springs']} "
              f"| {s['surface voxels']}: {s['moving surface']} / {s['pinned surface']} |")


if __name__ == "__main__":
    main()
