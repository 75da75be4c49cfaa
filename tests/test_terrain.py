"""The kernel's general terrain path against its Walker-v0 fast path: on Walker-v0's ground both
must visit the same robot-terrain pairs in the same order, so trajectories are bit-identical."""

from pathlib import Path

import numpy as np
import torch

from voxtai.sim.replay import load_case
from voxtai.sim.simulator import BatchSim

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
