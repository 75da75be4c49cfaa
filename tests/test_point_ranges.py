"""A thread-local scene integrates its points as a few runs of consecutive indices
(kernels.integrated_ranges): every integrated point lies in a run, and a point outside the
integrated ones only in a short gap or after the runs' cap, where integrating a fixed point deeper
in keeps the bits (tests/test_bodies.py checks those). A run that missed an integrated point would
freeze it; same_bits.py sees that only where some world's indices hit the case."""

import numpy as np
import pytest

from voxtai.sim import kernels
from voxtai.sim.backend import use_backend

POINTS = 400


def _ranges(points: np.ndarray) -> list[tuple[int, int]]:
    import taichi as ti

    use_backend("cpu", "f64")

    @ti.kernel
    def runs(L: ti.types.ndarray(), n_int: ti.i32, out: ti.types.ndarray()):
        ti.loop_config(serialize=True)
        for _ in range(1):
            ranges = ti.Vector.zero(ti.i32, 1 + 2 * kernels.MAX_RANGES)
            kernels.integrated_ranges(ranges, L, n_int)
            for j in range(1 + 2 * kernels.MAX_RANGES):
                out[j] = ranges[j]

    out = np.zeros(1 + 2 * kernels.MAX_RANGES, np.int32)
    runs(points.astype(np.int32), len(points), out)
    return [(int(out[1 + 2 * r]), int(out[2 + 2 * r])) for r in range(out[0])]


def _integrated_sets():
    """Ascending index sets as Topology.points lists them: all points, one block, rows of a body
    with deeper fixed rows between, and scattered points (more runs than the cap)."""
    rng = np.random.default_rng(0)
    yield np.arange(POINTS)
    yield np.arange(12, 210)
    yield np.concatenate([np.arange(r * 30, r * 30 + 12) for r in range(10)])
    for _ in range(5):
        yield np.sort(rng.choice(POINTS, int(rng.integers(1, POINTS)), replace=False))


@pytest.mark.parametrize("points", list(_integrated_sets()), ids=lambda p: f"{len(p)} points")
def test_runs_hold_every_integrated_point_and_little_else(points):
    runs = _ranges(points)
    assert 1 <= len(runs) <= kernels.MAX_RANGES
    assert all(lo < hi for lo, hi in runs) and all(a[1] < b[0] for a, b in zip(runs, runs[1:]))
    covered = np.concatenate([np.arange(lo, hi) for lo, hi in runs])
    assert np.isin(points, covered).all()
    assert runs[0][0] == 0 and runs[-1][1] == points[-1] + 1  # the first from point 0: a scene's robot
    if len(runs) < kernels.MAX_RANGES:  # no cap reached: every gap taken in is short, every gap left long
        starts = {lo for lo, _ in runs}
        taken = [g for g, p in zip(np.diff(points) - 1, points[1:]) if p not in starts]
        left = [g for g, p in zip(np.diff(points) - 1, points[1:]) if p in starts]
        assert max(taken, default=0) <= kernels.RANGE_GAP < min(left, default=kernels.RANGE_GAP + 1)
