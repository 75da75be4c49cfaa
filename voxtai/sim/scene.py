"""Robot + the world's other bodies -> one mesh per batch entry, in EvoGym's load order (spec §2.1).

The kernel simulates a batch entry as one set of points, edges and voxels: the robot's first (so
its indices are EvoGym's `object_pos_at_time('robot')` order), then each other body's, sorted by
name as EvoGym loads them. Each voxel keeps the index of the body it belongs to (0 = the robot):
that decides how a touching pair collides (spec §4: twice each way within a body, once each way
between two) and what the instability check counts (the robot's own pairs). Fixed voxels (material
5) pin their corners: those points never move.

Bodies that a task's random draw places (Catcher-v0's package and pegs) keep their topology from
draw to draw; only their start positions change, meshed at the drawn cell as EvoGym builds them.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from voxtai.errors import VoxtaiError
from voxtai.sim.mesh import Mesh, object_mesh
from voxtai.sim.worlds import World, load_world


@dataclass(frozen=True)
class Scene:
    """One batch entry's bodies as one mesh: the robot (body 0), then the world's other bodies."""

    mesh: Mesh
    voxel_body: np.ndarray  # (n_voxels,) int: the body each voxel belongs to
    point_ranges: tuple[tuple[int, int], ...]  # each body's points [start, stop), robot first
    names: tuple[str, ...]  # "robot", then the world's bodies

    @property
    def robot_points(self) -> int:
        return self.point_ranges[0][1]

    @property
    def robot_voxels(self) -> int:
        return int(np.count_nonzero(self.voxel_body == 0))


def combine(robot: Mesh, world: World) -> Scene:
    """The scene of `robot` in `world` (the robot alone where the world has no other bodies)."""
    meshes = [robot] + [b.mesh for b in world.bodies]
    if len(meshes) == 1:
        return Scene(robot, np.zeros(robot.n_voxels, np.int64), ((0, robot.n_points),), ("robot",))
    point_start = np.cumsum([0] + [m.n_points for m in meshes])
    edge_start = np.cumsum([0] + [m.n_edges for m in meshes])
    act_start = np.cumsum([0] + [m.n_actuators for m in meshes])

    def shifted(a: np.ndarray, by: int) -> np.ndarray:
        return np.where(a >= 0, a + by, a)

    mesh = Mesh(
        body=robot.body,
        pos=np.concatenate([m.pos for m in meshes]),
        edge_ends=np.concatenate([m.edge_ends + point_start[i] for i, m in enumerate(meshes)]),
        edge_k=np.concatenate([m.edge_k for m in meshes]),
        edge_l0=np.concatenate([m.edge_l0 for m in meshes]),
        voxel_cell=np.concatenate([m.voxel_cell for m in meshes]),
        voxel_material=np.concatenate([m.voxel_material for m in meshes]),
        voxel_points=np.concatenate([m.voxel_points + point_start[i] for i, m in enumerate(meshes)]),
        voxel_edges=np.concatenate([m.voxel_edges + edge_start[i] for i, m in enumerate(meshes)]),
        voxel_surface_side=np.concatenate([m.voxel_surface_side for m in meshes]),
        actuator_voxels=robot.actuator_voxels,
        edge_actuators=np.concatenate([shifted(m.edge_actuators, act_start[i]) for i, m in enumerate(meshes)]),
    )
    if act_start[-1] != robot.n_actuators:
        raise VoxtaiError(f"{world.task}: a body other than the robot has actuators")
    voxel_body = np.concatenate([np.full(m.n_voxels, i, np.int64) for i, m in enumerate(meshes)])
    ranges = tuple((int(point_start[i]), int(point_start[i + 1])) for i in range(len(meshes)))
    return Scene(mesh, voxel_body, ranges, ("robot",) + tuple(b.name for b in world.bodies))


@lru_cache(maxsize=None)
def _drawn_points(task: str, name: str, offset: tuple[int, int]) -> np.ndarray:
    body = load_world(task).body(name)
    return object_mesh(body.mesh.body, (body.cell[0] + offset[0], body.cell[1] + offset[1])).pos


def drawn_start(world: World, scene: Scene, offset: tuple[int, int]) -> np.ndarray:
    """(n_points, 2) start positions of the scene with the drawn bodies moved by `offset` cells."""
    pos = scene.mesh.pos.copy()
    for name in world.drawn:
        lo, hi = scene.point_ranges[scene.names.index(name)]
        pos[lo:hi] = _drawn_points(world.task, name, offset)
    return pos
