"""Serial and thread-pool launches: the same robots give the same bits; which one a launch takes."""

import math

import pytest
import torch

from voxtai.bench import bench_bodies, sine_schedule
from voxtai.sim import simulator, threads
from voxtai.sim.simulator import BatchSim
from voxtai.sim.tasks import TaskRun, measures


@pytest.mark.parametrize("task", ["Walker-v0", pytest.param("Flipper-v0", marks=pytest.mark.slow),
                                  pytest.param("AreaMaximizer-v0", marks=pytest.mark.slow)])
def test_serial_and_pool_launches_agree_to_the_bit(task, monkeypatch):
    """The kernel and the task measures (orientation on Flipper-v0, hull area on
    AreaMaximizer-v0), all serial or all on the pool, over a few steps of a mixed batch."""
    runs = {}
    for serial in (True, False):
        for module in (simulator, measures):
            monkeypatch.setattr(module, "serial_pays", lambda work_s, device, s=serial: s)
        sim = BatchSim(bench_bodies(6), task=task)
        run = TaskRun(sim, task)
        for t in range(6):
            run.step(sine_schedule(sim, t))
        runs[serial] = (sim.state.clone(), sim.status.clone(), run.total_reward.clone(), run.observe())
    assert not torch.equal(runs[True][0][0], BatchSim(bench_bodies(6), task=task).pos)  # robots moved
    for a, b in zip(runs[True], runs[False]):
        assert torch.equal(a, b)


def test_small_work_runs_serially_and_large_work_on_the_pool(monkeypatch):
    monkeypatch.setattr(threads, "cpu_threads", lambda: 4)
    monkeypatch.setattr(threads, "pool_cost_s", lambda: 3e-4)
    assert threads.serial_pays(1e-4, "cpu")  # the pool would save 75 us and cost 300
    assert not threads.serial_pays(1e-4, "cuda")  # one GPU thread per robot, always
    assert not threads.serial_pays(1e-3, "cpu")  # it would save 750 us
    monkeypatch.setattr(threads, "pool_cost_s", lambda: pytest.fail("work this large needs no probe"))
    assert not threads.serial_pays(1.0, "cpu")
    monkeypatch.setattr(threads, "cpu_threads", lambda: 1)
    assert threads.serial_pays(1.0, "cpu")  # one thread: the pool saves nothing


def test_pool_cost_is_measured_on_this_machine():
    BatchSim(bench_bodies(1))  # Taichi started
    cost = threads.pool_cost_s()
    assert math.isfinite(cost) and 0.0 <= cost
    assert threads.pool_cost_s() == cost  # once per process
