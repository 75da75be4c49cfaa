"""The kernel's general terrain path against its Walker-v0 fast path: on Walker-v0's ground both
must visit the same robot-terrain pairs in the same order, so trajectories are bit-identical; and
the invariant the edge limits' shortcut rests on."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from voxtai.bench import bench_bodies, sine_schedule
from voxtai.sim.replay import load_case
from voxtai.sim.simulator import BatchSim
from voxtai.sim.worlds import TASK_NAMES

CASES = ["walker_worm_sine", "walker_triped_random", "walker_random1_2_random", "walker_block_sine"]


def test_general_terrain_path_is_bit_identical_to_the_walker_fast_path():
    data = Path(__file__).parent / "data"
    cases = [load_case(data / f"{n}.npz") for n in CASES]
    runs = []
    for fast in (True, False):
        sim = BatchSim([c.body for c in cases], fast_ground=fast)
        assert sim.walker_ground == fast
        states = []
        for t in range(120):
            sim.step([c.actions[t] for c in cases])
            states.append(torch.cat([sim.pos, sim.vel], dim=-1).numpy().copy())
        runs.append(np.stack(states))
    assert np.array_equal(runs[0], runs[1])
    assert np.abs(runs[0][-1] - runs[0][0]).max() > 1e-3  # the robots did move


@pytest.mark.usefixtures("world_kernels")  # the worlds' kernels: conftest.py
def test_no_position_is_negative_zero():
    # edge_limits skips the zero corrections of edges within their limits; that is exact because
    # x + 0.0 == x bit for bit unless x is -0.0, which no position may be (at reset or later)
    for task in TASK_NAMES:
        sim = BatchSim(bench_bodies(6, seed=1), task=task)
        for t in range(15):
            assert not bool((torch.signbit(sim.pos) & (sim.pos == 0)).any()), task
            sim.step(sine_schedule(sim, t))


RUNAWAY = """
import sys, torch
from voxtai.bench import bench_bodies, sine_schedule
from voxtai.sim.simulator import BatchSim
for case in sys.argv[1:]:
    task, path = case.split(":")
    for value in (1e12, -1e12, 3e9, float("inf"), float("nan")):
        clean, hit = (BatchSim(bench_bodies(3), task=task, fast_ground=path == "fast") for _ in range(2))
        for sim in (clean, hit):
            sim.step(sine_schedule(sim, 0))
        hit.pos[1, 0, 0] = value  # one point of robot 1 runs off
        for t in (1, 2):
            for sim in (clean, hit):
                sim.step(sine_schedule(sim, t))
        same = all(torch.equal(clean.state[:, r], hit.state[:, r]) for r in (0, 2))
        print(case, value, "others unchanged" if same else "others changed", flush=True)
"""


@pytest.mark.usefixtures("kernel_cache")
def test_a_point_run_off_to_huge_or_non_finite_coordinates_reads_nothing_outside_the_terrain():
    """Cell and ground index ranges of a box at 1e12, inf or NaN: no integer overflow, so no read
    outside the terrain tables (this crashed the process before) and no effect on other robots.
    A child process (one for the three cases), so that a crash is a failed assertion."""
    cases = ["Balancer-v0:general", "Walker-v0:fast", "Walker-v0:general"]
    out = subprocess.run([sys.executable, "-c", RUNAWAY, *cases], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, (out.returncode, out.stdout, out.stderr[-500:])
    lines = out.stdout.strip().splitlines()
    assert len(lines) == 3 * 5 and all(l.endswith("others unchanged") for l in lines), lines
