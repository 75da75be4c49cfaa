import numpy as np
import torch

from voxtai.sim.body import named_body
from voxtai.control.observations import (CellLayout, cell_features, global_observation, modular_observation,
                                 time_input)
from voxtai.sim.simulator import BatchSim


def _observe(bodies):
    sim = BatchSim(bodies)
    layout = CellLayout.of(sim)
    blocks = cell_features(sim, layout)
    t = time_input(sim)
    glob, mod = global_observation(blocks, t, layout), modular_observation(blocks, t, layout)
    assert torch.all(glob[:, 201:] == 0) and torch.all(mod[..., 201:] == 0)  # alignment padding
    return sim, layout, blocks, glob[:, :201], mod[..., :201]


def test_biped_rest_state_observation():
    biped = named_body("biped")
    _, layout, blocks, glob, mod = _observe([biped])
    assert glob.shape == (1, 201) and mod.shape == (1, 25, 201)
    cells = glob[0, :200].view(25, 8)
    filled = torch.from_numpy(biped.reshape(-1) != 0)
    assert torch.allclose(cells[filled, 5], torch.full((18,), 0.01, dtype=torch.float64), rtol=1e-12, atol=0)
    assert torch.all(cells[~filled, 5] == 0) and torch.all(cells[:, 6:] == 0)  # zero velocity at rest
    assert torch.equal(cells[~filled, :5], torch.tensor([[1.0, 0, 0, 0, 0]] * 7, dtype=torch.float64))
    assert torch.equal(cells[filled, :5], torch.tensor([[0, 0, 0, 1.0, 0]] * 18, dtype=torch.float64))
    assert glob[0, 200] == 0  # time
    # Modular rows: one per actuator (18), the centre block (12) is the voxel itself.
    assert int(layout.actuator_mask.sum()) == 18
    actuator_cells = np.flatnonzero(biped.reshape(-1))
    for j, cell in enumerate(actuator_cells):
        assert torch.equal(mod[0, j, 96:104], cells[cell])
    # Actuator at (1, 0): the window's top two rows and left two columns are outside the box.
    window = mod[0, 0, :200].view(5, 5, 8)
    outside = torch.tensor([1.0, 0, 0, 0, 0, 0, 0, 0], dtype=torch.float64)
    assert all(torch.equal(window[r, c], outside) for r in range(5) for c in range(5) if r < 1 or c < 2)
    assert torch.equal(window[1, 2], cells[0])  # (0, 0): an empty cell inside the box
    assert torch.all(mod[0, :, 200] == 0)


def test_time_is_step_counter_mod_25_and_velocity_appears():
    sim, layout, _, _, _ = _observe([named_body("worm")])
    seen = []
    for _ in range(8):
        seen.append(int(time_input(sim)[0, 0]))
        sim.step(torch.full((1, 10), 1.3, dtype=torch.float64), 4)
    assert seen == [0, 4, 8, 12, 16, 20, 24, 3]
    blocks = cell_features(sim, layout)
    assert blocks[0, 15:, 6:].abs().sum() > 0  # the worm's voxels move


def test_int_volume_bug_zeroes_volumes():
    sim = BatchSim([named_body("block")])
    layout = CellLayout.of(sim)
    assert torch.all(cell_features(sim, layout, volume_bug=True)[..., 5] == 0)
