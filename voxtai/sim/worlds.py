"""Task worlds: fixed terrain, the world's other bodies and the robot's start cell, read from
voxtai's own data files.

`voxtai/sim/data/worlds/<task>.json` was exported from EvoGym 2.0.0 by `scripts/record_worlds.py`.
Terrain objects (fixed voxels only, in the same place every episode) are meshed like robots
(physics spec §2), so their voxel corners carry EvoGym's exact coordinates; the kernel only needs
their surface voxels, as corner, box and side-flag arrays plus a cell grid for its broad phase.
The other bodies (packages, beams, pegs that a random draw places) are simulated with the robot,
in every batch entry (scene.py).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources

import numpy as np
import torch

from voxtai.errors import VoxtaiError
from voxtai.sim.mesh import Mesh, object_mesh, side_flags

TASK_NAMES = (
    "Walker-v0", "UpStepper-v0", "DownStepper-v0", "ObstacleTraverser-v0", "ObstacleTraverser-v1",
    "Hurdler-v0", "GapJumper-v0", "PlatformJumper-v0", "Climber-v0", "Climber-v2", "Jumper-v0",
    "Flipper-v0", "Balancer-v0", "Balancer-v1", "AreaMaximizer-v0", "AreaMinimizer-v0",
    "WingspanMazimizer-v0", "HeightMaximizer-v0",
    "BidirectionalWalker-v0", "Carrier-v0", "Carrier-v1", "Pusher-v0", "Pusher-v1", "Thrower-v0", "Catcher-v0",
    "BeamToppler-v0", "BeamSlider-v0", "Lifter-v0", "BridgeWalker-v0", "CaveCrawler-v0", "Climber-v1", "Traverser-v0",
)


def check_task(name: str) -> str:
    if name not in TASK_NAMES:
        raise VoxtaiError(f"unknown task {name!r}; known tasks: {', '.join(TASK_NAMES)}")
    return name


@dataclass(frozen=True)
class TerrainObject:
    name: str
    cell: tuple[int, int]  # lower-left world cell of the structure
    mesh: Mesh
    evogym_points: np.ndarray  # (2, n) EvoGym's points at reset, voxel units (for tests)


@dataclass(frozen=True)
class World:
    task: str
    max_episode_steps: int
    robot_cell: tuple[int, int]
    sight_dist: int | None
    terrain: tuple[TerrainObject, ...]
    bodies: tuple[TerrainObject, ...] = ()  # simulated with the robot, in load order (sorted by name)
    drawn: tuple[str, ...] = ()  # the bodies the task's random draw moves (recorded at offset zero)

    def body(self, name: str) -> TerrainObject:
        return next(b for b in self.bodies if b.name == name)

    def cells(self) -> dict[tuple[int, int], str]:
        """World cell (x, y) -> the name of the terrain object or body that fills it."""
        return {cell: t.name for t in self.terrain + self.bodies for cell in occupied(t.mesh.body, t.cell)}


def occupied(structure: np.ndarray, cell: tuple[int, int]) -> list[tuple[int, int]]:
    """World cells (x, y) of a structure whose array's lower-left corner is at `cell`."""
    rows = structure.shape[0]
    r, c = np.nonzero(structure)
    return [(int(cell[0] + cc), int(cell[1] + rows - 1 - rr)) for rr, cc in zip(r, c)]


@lru_cache(maxsize=None)
def load_world(task: str) -> World:
    text = resources.files("voxtai.sim").joinpath("data", "worlds", f"{check_task(task)}.json").read_text()
    data = json.loads(text)

    def objects(key):
        return tuple(TerrainObject(t["name"], tuple(t["cell"]), object_mesh(np.array(t["structure"]), tuple(t["cell"])),
                                   np.array(t["points"], dtype=np.float64))
                     for t in data.get(key, []))

    return World(data["task"], int(data["max_episode_steps"]), tuple(data["robot_cell"]),
                 data.get("sight_dist"), objects("terrain"), objects("bodies"), tuple(data.get("draws", [])))


def check_start(world: World, body: np.ndarray, name: str) -> None:
    """EvoGym refuses a body whose voxels would overlap terrain, or another body, at the task's start
    cell. (Bodies that a draw places, Catcher-v0's, lie far above any body's reach.)"""
    taken = {cell: owner for cell, owner in world.cells().items() if owner not in world.drawn}
    clash = sorted(cell for cell in occupied(body, world.robot_cell) if cell in taken)
    if clash:
        owners = ", ".join(dict.fromkeys(taken[c] for c in clash))
        what = "its terrain" if all(taken[c] in {t.name for t in world.terrain} for c in clash) else owners
        raise VoxtaiError(f"{name}: does not fit {world.task}'s start area (body placed at cell "
                          f"{world.robot_cell} overlaps {what} at {', '.join(map(str, clash[:4]))}"
                          f"{' ...' if len(clash) > 4 else ''})")


@dataclass
class TerrainArrays:
    """The kernel's view of the terrain: surface voxels only, any number of objects."""

    geometry: torch.Tensor  # (NT, 12) real, sim units: the corners' x, y, then the box (views below)
    flags: torch.Tensor  # (NT, 4) i32: side flags as mesh.side_flags
    # (2, rows + 1, cols + 1) i32: [0, r, c] the surface voxel in world cell (r, c) (row = y,
    # col = x), -1 none and in the extra row and column; [1, r, c] the summed-area table, how many
    # surface voxels lie in rows < r and cols < c, which tells the kernel in four reads that the
    # cells around a robot voxel hold none (most do not) and need not be scanned.
    cells: torch.Tensor

    corners = property(lambda t: t.geometry[:, :8].reshape(-1, 4, 2))  # (NT, 4, 2) TL, TR, BR, BL
    box = property(lambda t: t.geometry[:, 8:])  # (NT, 4) x_lo, y_lo, x_hi, y_hi
    grid = property(lambda t: t.cells[0, :-1, :-1])  # (rows, cols) surface voxel per cell, -1 none


def terrain_arrays(world: World, device: torch.device, dtype: torch.dtype) -> TerrainArrays:
    corners, flags, cells = [], [], []
    for t in world.terrain:
        m = t.mesh
        surface = m.voxel_is_surface
        corners.append(m.pos[m.voxel_points[surface]])
        flags.append(side_flags(m)[surface])
        rows = m.body.shape[0]
        r, c = m.voxel_cell[surface].T
        cells.append(np.stack([t.cell[1] + rows - 1 - r, t.cell[0] + c], axis=1))
    if not corners:  # no fixed terrain (Climber-v1: its pipe is a body): a grid of one empty cell, and
        # one voxel row that no cell points to (Taichi takes no empty arrays)
        corners, flags, cells = [np.zeros((1, 4, 2))], [np.zeros((1, 4), np.int32)], [np.zeros((0, 2), np.int64)]
    corners_a = np.concatenate(corners)
    cells_a = np.concatenate(cells)
    n_rows, n_cols = cells_a.max(axis=0) + 1 if len(cells_a) else (1, 1)
    table = np.full((2, n_rows + 1, n_cols + 1), -1, dtype=np.int32)
    if len(np.unique(cells_a, axis=0)) != len(cells_a):
        raise VoxtaiError(f"{world.task}: two terrain voxels share a cell")
    table[0, cells_a[:, 0], cells_a[:, 1]] = np.arange(len(cells_a), dtype=np.int32)
    table[1] = 0
    table[1, 1:, 1:] = (table[0, :-1, :-1] >= 0).cumsum(axis=0).cumsum(axis=1)
    box = np.concatenate([corners_a.min(axis=1), corners_a.max(axis=1)], axis=1)

    def real(a):
        return torch.from_numpy(np.ascontiguousarray(a)).to(device=device, dtype=dtype)

    return TerrainArrays(real(np.concatenate([corners_a.reshape(-1, 8), box], axis=1)),
                         torch.from_numpy(np.concatenate(flags).astype(np.int32)).to(device),
                         torch.from_numpy(table).to(device))
