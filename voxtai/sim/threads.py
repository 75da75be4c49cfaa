"""When a CPU launch should run on the calling thread instead of Taichi's thread pool.

A parallel Taichi launch on the CPU wakes the pool's worker threads and waits for them. On a VM
whose idle virtual CPUs sleep, that costs hundreds of microseconds per launch (0.2-0.45 ms
measured on the 2-core VM of the README, against 0.03 ms for a serial launch), more than a
handful of robot-steps. So a kernel launch with little work runs serially: `serial_pays(work_s, device)`
compares the work with the pool's cost, measured once per process on this machine. Which path a
launch takes changes nothing in its results: every robot's arithmetic is the same either way.
"""

import functools
import statistics
import time

import taichi as ti
import torch

# No thread pool costs more than this per launch: work above it goes parallel without a probe.
POOL_COST_BOUND_S = 2e-3
PROBE_REPS = 10_000  # about 20 us of square roots per probe iteration
PROBE_LAUNCHES = 8  # per block
PROBE_GAP_S = 5e-4  # busy time between launches, as a simulation loop's torch work between steps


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
    """Extra seconds of a parallel launch over a serial one with the same small work (two
    iterations, which the pool gives one thread, as it does a small batch of robots): the lower
    of two serial-block / parallel-block comparisons (0.17-0.4 ms on the README's VM, where a
    one-robot step's launch costs 0.46 ms more in parallel than serially)."""
    out = torch.zeros(2, dtype=torch.float64)
    for serial in (True, False):
        _probe(serial, out, PROBE_REPS)  # compile, or load from the offline cache
    return max(min(_launch_s(False, out) - _launch_s(True, out) for _ in range(2)), 0.0)


def serial_pays(work_s: float, device: str) -> bool:
    """Whether a launch on `device` ("cpu" or "cuda") should run on the calling thread: on the CPU
    when one thread finishes `work_s` seconds of its work (one core's time) sooner than the pool,
    which would save (1 - 1/threads) of it and cost pool_cost_s(); never on CUDA."""
    if device != "cpu":
        return False
    threads = cpu_threads()
    if threads <= 1:
        return True
    saved = work_s * (1 - 1 / threads)
    if saved >= POOL_COST_BOUND_S:
        return False
    return saved < pool_cost_s()
