"""When a CPU launch should run on the calling thread instead of Taichi's thread pool.

A parallel Taichi launch on the CPU wakes the pool's sleeping workers and waits for them. A worker
that wakes late does only the work that is left when it arrives, and on a VM whose idle virtual
CPUs halt it can arrive milliseconds late: on the 2-core VM of the README a one-step launch of 17
robots took 1.3-1.5x as long on the pool as serially, one of 34 robots 1.2x, and one of 64 about
as long. So a launch with little work runs serially: `serial_pays(work_s, device)` compares the
work the pool would save with what it costs, measured once per process on this machine
(pool_cost_s). Which path a launch takes changes nothing in its results: every robot's
arithmetic is the same either way.
"""

import functools
import statistics
import time

import taichi as ti
import torch

# The probe: 64 iterations (robots, as it were, which the pool shares out as it does a batch's) of
# about 31 us of square roots each, 2 ms of one core in all, the work of about 45 robot-steps in
# float64; launches in blocks, each launch after PROBE_GAP_S of busy work, as a simulation loop's
# torch work between steps.
PROBE_ITERATIONS = 64
PROBE_REPS = 12_000
PROBE_LAUNCHES = 6  # per block
PROBE_GAP_S = 1e-3
PROBE_COMPARISONS = 3
# The most the probe can measure: the share of its 2 ms that a second thread could take. Work that
# would save more than this goes to the pool without a probe.
POOL_COST_BOUND_S = 1e-3


@ti.kernel
def _probe(serial: ti.template(), out: ti.types.ndarray(), reps: ti.i32):
    ti.loop_config(serialize=serial)
    for b in range(out.shape[0]):
        total = 0.0
        for r in range(reps):
            total += ti.sqrt(ti.cast(r + b, float))
        out[b] = total


def cpu_threads() -> int:
    return int(ti.lang.impl.current_cfg().cpu_max_num_threads)


def _launch_s(serial: bool, out: torch.Tensor) -> float:
    """Median time of a block of probe launches, each after PROBE_GAP_S of busy work. Blocks,
    not alternating launches: a serial launch right after a parallel one runs slower."""
    times = []
    for _ in range(PROBE_LAUNCHES):
        start = time.perf_counter()
        while time.perf_counter() - start < PROBE_GAP_S:
            pass
        start = time.perf_counter()
        _probe(serial, out, PROBE_REPS)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


@functools.cache
def pool_cost_s() -> float:
    """Seconds a parallel launch takes beyond its share of the work: the median time of a block of
    pool launches minus 1/threads of a serial block's, for the same work (the median of
    PROBE_COMPARISONS comparisons). A late worker's delay counts in it at half (the other worker
    does the work meanwhile), beside the pool's own hand-over: 1.2-1.4 ms on the README's VM, where
    a probe of two iterations, which sees the hand-over alone, measured 0.04-0.21 ms."""
    out = torch.zeros(PROBE_ITERATIONS, dtype=torch.float64)
    for serial in (True, False):
        _probe(serial, out, PROBE_REPS)  # compile, or load from the offline cache
    threads = cpu_threads()
    costs = [_launch_s(False, out) - _launch_s(True, out) / threads for _ in range(PROBE_COMPARISONS)]
    return max(statistics.median(costs), 0.0)


def serial_pays(work_s: float, device: str) -> bool:
    """Whether a launch on `device` ("cpu" or "cuda") should run on the calling thread: on the CPU
    when one thread finishes `work_s` seconds of work (one core's time) sooner than the pool, which
    would take work_s / threads + pool_cost_s(); never on CUDA."""
    if device != "cpu":
        return False
    threads = cpu_threads()
    if threads <= 1:
        return True
    saved = work_s * (1 - 1 / threads)
    if saved >= POOL_COST_BOUND_S:
        return False
    return saved < pool_cost_s()
