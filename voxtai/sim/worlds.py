"""Task worlds: fixed terrain and the robot's start cell, read from voxtai's own data files.

`voxtai/sim/data/worlds/<task>.json` was exported from EvoGym 2.0.0 by `scripts/record_worlds.py`.
Terrain objects are meshed like robots (physics spec §2), so their voxel corners carry EvoGym's
exact coordinates; the kernel only needs the surface voxels, as corner, box and side-flag arrays
plus a cell grid for its broad phase.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources

import numpy as np
import torch

from voxtai.sim.batch import side_flags
from voxtai.errors import VoxtaiError
from voxtai.sim.mesh import Mesh, object_mesh

TASK_NAMES = (
    "Walker-v0", "UpStepper-v0", "DownStepper-v0", "ObstacleTraverser-v0", "ObstacleTraverser-v1",
    "Hurdler-v0", "GapJumper-v0", "PlatformJumper-v0", "Climber-v0", "Climber-v2", "Jumper-v0",
    "Flipper-v0", "Balancer-v0", "Balancer-v1", "AreaMaximizer-v0", "AreaMinimizer-v0",
    "WingspanMazimizer-v0", "HeightMaximizer-v0",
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


@lru_cache(maxsize=None)
def load_world(task: str) -> World:
    text = resources.files("voxtai.sim").joinpath("data", "worlds", f"{check_task(task)}.json").read_text()
    data = json.loads(text)
    terrain = tuple(
        TerrainObject(t["name"], tuple(t["cell"]), object_mesh(np.array(t["structure"]), tuple(t["cell"])),
                      np.array(t["points"], dtype=np.float64))
        for t in data["terrain"])
    return World(data["task"], int(data["max_episode_steps"]), tuple(data["robot_cell"]),
                 data.get("sight_dist"), terrain)


def check_start(world: World, body: np.ndarray, name: str) -> None:
    """EvoGym refuses a body whose voxels would overlap terrain at the task's start cell."""
    x0, y0 = world.robot_cell
    rows = body.shape[0]
    r, c = np.nonzero(body)
    robot = {(int(x0 + cc), int(y0 + rows - 1 - rr)) for rr, cc in zip(r, c)}
    terrain = set()
    for t in world.terrain:
        tr, tc = np.nonzero(t.mesh.body)
        terrain |= {(int(t.cell[0] + cc), int(t.cell[1] + t.mesh.body.shape[0] - 1 - rr)) for rr, cc in zip(tr, tc)}
    clash = sorted(robot & terrain)
    if clash:
        raise VoxtaiError(f"{name}: does not fit {world.task}'s start area (body placed at cell {x0, y0} overlaps "
                          f"its terrain at {', '.join(map(str, clash[:4]))}{' ...' if len(clash) > 4 else ''})")


@dataclass
class TerrainArrays:
    """The kernel's view of the terrain: surface voxels only, any number of objects."""

    geometry: torch.Tensor  # (NT, 12) real, sim units: the corners' x, y, then the box (views below)
    flags: torch.Tensor  # (NT, 4) i32: side flags as batch.side_flags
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
    corners_a = np.concatenate(corners)
    cells_a = np.concatenate(cells)
    n_rows, n_cols = cells_a.max(axis=0) + 1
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
