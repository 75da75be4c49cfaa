"""Batched measurements the tasks' rewards and observations are made of (EvoGym 2.0.0 semantics).

All take robot point arrays (B, NP, 2) in sim units with a (B, NP) mask of real points; padding
never changes a real robot's value. Sums run point by point in index order (a torch reduction
may choose its order by the padded shape, and a robot's value must not depend on its batch).
"""

from __future__ import annotations

import math

import torch

from voxtai.mesh import VOXEL_SIZE
from voxtai.tasks.hull import hull_area_kernel

ORIENTATION_PI = 3.1415926  # the constant EvoGym's orientation uses for its 2 pi flip
TINY_MAGNITUDE = 1e-7
NEAR_ONE = 0.99999


def ordered_sum(x: torch.Tensor) -> torch.Tensor:
    """Sum over dim 1, one index after another (padding must be zero)."""
    total = x[:, 0]
    for i in range(1, x.shape[1]):
        total = total + x[:, i]
    return total


def exact_sqrt(s: torch.Tensor) -> torch.Tensor:
    """Correctly rounded sqrt. torch's CPU float64 sqrt can be 1 ulp off, and EvoGym's orientation
    clamps unit-vector dot products above 1, which turns that ulp into a visible angle: of torch's
    result and its two neighbours keep the one whose exact square (Dekker) lies closest to s."""
    def miss(c):  # |c * c - s|, with c * c split exactly (Veltkamp, Dekker)
        big = c * 134217729.0
        hi = big - (big - c)
        lo = c - hi
        sq = c * c
        return torch.abs((sq - s) + (((hi * hi - sq) + 2.0 * hi * lo) + lo * lo))

    r = torch.sqrt(s)
    if s.dtype != torch.float64:  # the split constant below is float64's; float32 is not faithful anyway
        return r
    down, up = torch.nextafter(r, torch.zeros_like(r)), torch.nextafter(r, torch.full_like(r, math.inf))
    m_r, m_down, m_up = miss(r), miss(down), miss(up)
    best = torch.where(m_down < m_r, down, r)
    return torch.where(m_up < torch.minimum(m_r, m_down), up, best)


def eigen_sum(x: torch.Tensor, n: torch.Tensor) -> torch.Tensor:
    """Sum over dim 1 of each robot's first n entries (padding zero) in the order of Eigen's
    vectorised full reduction on 2-wide packets: two packet accumulators over blocks of 4, the
    packets combined, one more packet if 2 or 3 entries are left, the two lanes, then an odd last
    entry. EvoGym's orientation sums this way; its discontinuities make the order visible."""
    width = x.shape[1] + (-x.shape[1]) % 4
    x = torch.nn.functional.pad(x, (0, width - x.shape[1]))
    block_end = (n // 4) * 4
    acc0 = torch.zeros_like(x[:, :2])
    acc1 = torch.zeros_like(x[:, :2])
    for k in range(0, width, 4):
        inside = (k < block_end)[:, None]
        acc0 = torch.where(inside, acc0 + x[:, k: k + 2], acc0)
        acc1 = torch.where(inside, acc1 + x[:, k + 2: k + 4], acc1)
    acc0 = acc0 + acc1
    index = block_end.long()[:, None] + torch.arange(2, device=x.device)[None, :]
    left = torch.gather(x, 1, index.clamp_max(width - 1))
    acc0 = torch.where((n % 4 >= 2)[:, None], acc0 + left, acc0)
    res = acc0[:, 0] + acc0[:, 1]
    last = torch.gather(x, 1, (n.long() - 1)[:, None].clamp_min(0))[:, 0]
    return torch.where(n % 2 == 1, res + last, res)


def eigen_row_sum(x: torch.Tensor, n: torch.Tensor) -> torch.Tensor:
    """(B, 2) sum over the points (dim 1) of (B, NP, 2), in the order of Eigen's vectorised
    row-wise reduction of a 2 x n matrix: the first column, then (n - 1) // 4 blocks of four
    columns summed as (c0 + c1) + (c2 + c3), then the (n - 1) % 4 last columns one by one."""
    n = n.long()
    blocks, rest = (n - 1) // 4, (n - 1) % 4
    width = 1 + 4 * ((x.shape[1] - 1 + 3) // 4)
    x = torch.nn.functional.pad(x, (0, 0, 0, width - x.shape[1]))
    q = x[:, 1:].reshape(x.shape[0], -1, 4, 2)
    quads = (q[:, :, 0] + q[:, :, 1]) + (q[:, :, 2] + q[:, :, 3])
    total = x[:, 0]
    for k in range(quads.shape[1]):
        total = torch.where((k < blocks)[:, None], total + quads[:, k], total)
    for j in range(3):
        index = (1 + 4 * blocks + j).clamp_max(width - 1)
        column = torch.gather(x, 1, index[:, None, None].expand(-1, 1, 2))[:, 0]
        total = torch.where((j < rest)[:, None], total + column, total)
    return total


def mean_point(p: torch.Tensor, mask: torch.Tensor, count: torch.Tensor) -> torch.Tensor:
    """(B, 2) plain mean of the real points."""
    return ordered_sum(p * mask[..., None]) / count[:, None]


def centred(p: torch.Tensor, mask: torch.Tensor, count: torch.Tensor):
    """Offsets of the real points from their centre (Eigen's sum order), their lengths and unit
    vectors (a zero offset stays zero): what orientation() compares, at reset and now."""
    m = mask[..., None]
    off = (p - (eigen_row_sum(p * m, mask.sum(dim=1)) / count[:, None])[:, None]) * m
    mag = exact_sqrt(off[..., 0] * off[..., 0] + off[..., 1] * off[..., 1])
    unit = torch.where(mag[..., None] > 0, off / mag.clamp_min(1e-300)[..., None], off)
    return mag, unit


def orientation(p: torch.Tensor, start: tuple, mask: torch.Tensor, count: torch.Tensor) -> torch.Tensor:
    """(B,) EvoGym's orientation estimate in [0, 2 pi): the mean angle between each point's offset
    from the centre now and at reset (`start` = centred(reset positions)), weighted by the reset
    offset's length; the turning direction is the sign of the summed cross products."""
    n = mask.sum(dim=1)
    mag_new, unit_new = centred(p, mask, count)
    mag_old, unit_old = start
    dot = unit_new[..., 0] * unit_old[..., 0] + unit_new[..., 1] * unit_old[..., 1]
    dot = torch.where(mag_new * mag_old < TINY_MAGNITUDE, NEAR_ONE, dot)
    dot = torch.where(dot > 1.0, NEAR_ONE, dot)
    dot = torch.where(dot < -1.0, -NEAR_ONE, dot)
    angle = eigen_sum(torch.acos(dot) * mag_old * mask, n) / eigen_sum(mag_old * mask, n)
    cross = eigen_sum((unit_new[..., 0] * unit_old[..., 1] - unit_new[..., 1] * unit_old[..., 0]) * mask, n)
    return torch.where(cross > 0, 2 * ORIENTATION_PI - angle, angle)


def terrain_sight(com_voxels: torch.Tensor, terrain_voxels: torch.Tensor, sight_dist: int,
                  above: bool, sight_range: float = 5.0) -> torch.Tensor:
    """(B, 2 sight_dist + 1) EvoGym's floor (or, `above`, ceiling) observation in sim units.

    For each voxel column i = -d..d around the COM (voxel units), the vertical distance from the
    COM to the highest terrain point below it (lowest above it) whose x lies strictly within
    half a voxel of COM x + i, clipped to 0..sight_range; sight_range where no point is seen."""
    tx, ty = terrain_voxels[:, 0], terrain_voxels[:, 1]  # (NT,)
    cx, cy = com_voxels[:, :1], com_voxels[:, 1:]  # (B, 1)
    offsets = torch.arange(-sight_dist, sight_dist + 1, device=tx.device, dtype=tx.dtype)
    lo = cx + (offsets - 0.5)  # (B, K)
    hi = cx + (offsets + 0.5)
    side = ty[None, :] > cy if above else ty[None, :] < cy  # (B, NT)
    near = (tx[None, :] > cx - (sight_dist + 0.5)) & (tx[None, :] < cx + (sight_dist + 0.5)) & side
    seen = near[:, None, :] & (tx[None, None, :] > lo[..., None]) & (tx[None, None, :] < hi[..., None])
    if above:
        nearest = torch.where(seen, ty[None, None, :], math.inf).amin(dim=2)
        height = torch.where(seen.any(dim=2), nearest, cy + sight_range) - cy
    else:
        nearest = torch.where(seen, ty[None, None, :], -math.inf).amax(dim=2)
        height = cy - torch.where(seen.any(dim=2), nearest, cy - sight_range)
    return height.clamp(0, sight_range) * VOXEL_SIZE


def span(p: torch.Tensor, mask: torch.Tensor, axis: int) -> torch.Tensor:
    """(B,) extent of the real points along `axis`."""
    v = p[..., axis]
    return torch.where(mask, v, -math.inf).amax(dim=1) - torch.where(mask, v, math.inf).amin(dim=1)


def hull_area(p: torch.Tensor, n_points: torch.Tensor) -> torch.Tensor:
    """(B,) area of the convex hull of each robot's first n_points points (hull.py)."""
    area = torch.zeros(p.shape[0], dtype=p.dtype, device=p.device)
    hull_area_kernel(p.shape[1], p.contiguous(), n_points, area)
    return area
