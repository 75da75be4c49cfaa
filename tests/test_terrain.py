"""The kernel's general terrain path against its Walker-v0 fast path: on Walker-v0's ground both
must visit the same robot-terrain pairs in the same order, so trajectories are bit-identical; and
the invariant the edge limits' shortcut rests on."""

from pathlib import Path

import numpy as np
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


def test_no_position_is_negative_zero():
    # edge_limits skips the zero corrections of edges within their limits; that is exact because
    # x + 0.0 == x bit for bit unless x is -0.0, which no position may be (at reset or later)
    for task in TASK_NAMES:
        sim = BatchSim(bench_bodies(6, seed=1), task=task)
        for t in range(15):
            assert not bool((torch.signbit(sim.pos) & (sim.pos == 0)).any()), task
            sim.step(sine_schedule(sim, t))
