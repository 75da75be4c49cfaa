"""Batched measurements the tasks' rewards and observations are made of (EvoGym 2.0.0 semantics).

All take robot point arrays (B, NP, 2) in sim units with a (B, NP) mask (or the counts) of real
points; padding never changes a real robot's value. Sums run point by point in index order (a
torch reduction may choose its order by the padded shape, and a robot's value must not depend on
its batch); what is sequential within a robot runs in Taichi (kernels.py).
"""

from __future__ import annotations

import math

import torch

from voxtai.sim.mesh import VOXEL_SIZE
from voxtai.sim.tasks.kernels import hull_area_kernel, mean_point_kernel, orientation_kernel
from voxtai.sim.backend import current_backend
from voxtai.sim.threads import serial_pays

# Each measure's work per robot on one CPU core (README's VM, the bench mix at batch 1024, 36-point
# padding), which decides whether a batch's launch is worth Taichi's thread pool (threads.py).
MEAN_POINT_S, ORIENTATION_S, HULL_AREA_S = 0.05e-6, 0.6e-6, 0.7e-6


def mean_point(p: torch.Tensor, n_points: torch.Tensor) -> torch.Tensor:
    """(B, 2) plain mean of each robot's first n_points points, summed in index order (kernels.py)."""
    out = torch.zeros(p.shape[0], 2, dtype=p.dtype, device=p.device)
    serial = serial_pays(p.shape[0] * MEAN_POINT_S, current_backend().arch)
    mean_point_kernel(serial, p.contiguous(), n_points.contiguous(), out)
    return out


def orientation(p: torch.Tensor, start: torch.Tensor, n_points: torch.Tensor) -> torch.Tensor:
    """(B,) EvoGym's orientation estimate in [0, 2 pi) of each robot's points against its reset
    positions `start`: the mean angle between each point's offset from the centre now and at
    reset, weighted by the reset offset's length, turned by the sign of the summed cross products
    (kernels.py, in EvoGym's summation order)."""
    out = torch.zeros(p.shape[0], dtype=p.dtype, device=p.device)
    serial = serial_pays(p.shape[0] * ORIENTATION_S, current_backend().arch)
    orientation_kernel(serial, p.shape[1], p.contiguous(), start.contiguous(), n_points.contiguous(), out)
    return out


def terrain_sight(com_voxels: torch.Tensor, terrain_voxels: torch.Tensor, sight_dist: int,
                  above: bool, sight_range: float = 5.0) -> torch.Tensor:
    """(B, 2 sight_dist + 1) EvoGym's floor (or, `above`, ceiling) observation in sim units.

    For each voxel column i = -d..d around the COM (voxel units), the vertical distance from the
    COM to the highest terrain point below it (lowest above it) whose x lies strictly within
    half a voxel of COM x + i, clipped to 0..sight_range; sight_range where no point is seen.
    `terrain_voxels` is (NT, 2), the same for every robot, or (B, NT, 2) where the terrain moves
    (bodies of the world that the task counts as terrain)."""
    terrain = terrain_voxels if terrain_voxels.ndim == 3 else terrain_voxels[None]
    tx, ty = terrain[:, None, :, 0], terrain[:, None, :, 1]  # (B or 1, 1, NT)
    cx, cy = com_voxels[:, :1], com_voxels[:, 1:]  # (B, 1)
    offsets = torch.arange(-sight_dist, sight_dist + 1, device=tx.device, dtype=tx.dtype)
    lo = cx + (offsets - 0.5)  # (B, K)
    hi = cx + (offsets + 0.5)
    side = ty > cy[..., None] if above else ty < cy[..., None]  # (B, 1, NT)
    near = (tx > cx[..., None] - (sight_dist + 0.5)) & (tx < cx[..., None] + (sight_dist + 0.5)) & side
    seen = near & (tx > lo[..., None]) & (tx < hi[..., None])  # (B, K, NT)
    if above:
        nearest = torch.where(seen, ty, math.inf).amin(dim=2)
        height = torch.where(seen.any(dim=2), nearest, cy + sight_range) - cy
    else:
        nearest = torch.where(seen, ty, -math.inf).amax(dim=2)
        height = cy - torch.where(seen.any(dim=2), nearest, cy - sight_range)
    return height.clamp(0, sight_range) * VOXEL_SIZE


def span(p: torch.Tensor, mask: torch.Tensor, axis: int) -> torch.Tensor:
    """(B,) extent of the real points along `axis`."""
    v = p[..., axis]
    return torch.where(mask, v, -math.inf).amax(dim=1) - torch.where(mask, v, math.inf).amin(dim=1)


def hull_area(p: torch.Tensor, n_points: torch.Tensor) -> torch.Tensor:
    """(B,) area of the convex hull of each robot's first n_points points (kernels.py)."""
    area = torch.zeros(p.shape[0], dtype=p.dtype, device=p.device)
    serial = serial_pays(p.shape[0] * HULL_AREA_S, current_backend().arch)
    hull_area_kernel(serial, p.shape[1], p.contiguous(), n_points.contiguous(), area)
    return area
