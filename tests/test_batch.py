import numpy as np
import pytest
import torch

from voxtai.sim.body import named_body
from voxtai.evolve.mutation import random_body
from voxtai.sim.simulator import BatchSim

STEPS = 60


def _sine(sim, t):
    phase = 0.9 * torch.arange(sim.max_actuators, dtype=torch.float64)
    return (1.1 + 0.5 * torch.sin(2 * np.pi * t / 25 + phase)).expand(sim.batch_size, -1).clone()


def _run(bodies, steps=STEPS):
    sim = BatchSim(bodies)
    out = []
    for t in range(steps):
        sim.step(_sine(sim, t))
    for r in range(sim.batch_size):
        out.append((sim.positions(r), sim.velocities(r), float(sim.total_reward[r]), int(sim.steps[r])))
    return out


def test_mixed_batch_equals_each_body_alone():
    rng = np.random.default_rng(3)
    bodies = [named_body("biped"), random_body(rng), named_body("triped"), random_body(rng),
              np.array([[3, 3, 3, 3, 3]]), named_body("worm")]
    together = _run(bodies)
    for body, joint in zip(bodies, together):
        alone = _run([body])[0]
        assert np.array_equal(joint[0], alone[0]) and np.array_equal(joint[1], alone[1])
        assert joint[2:] == alone[2:]


def test_finished_robot_is_frozen_while_others_go_on():
    sim = BatchSim([named_body("biped"), named_body("worm")])
    sim.step(_sine(sim, 0))
    sim.halt(torch.tensor([True, False]))
    frozen = sim.pos[0].clone()
    worm = sim.pos[1].clone()
    for t in range(1, 5):
        sim.step(_sine(sim, t))
    assert torch.equal(sim.pos[0], frozen) and int(sim.steps[0]) == 1
    assert not torch.equal(sim.pos[1], worm) and int(sim.steps[1]) == 5
    assert sim.done.tolist() == [True, False]


def test_actions_are_clipped_to_evogym_range():
    low, clipped = BatchSim([named_body("worm")]), BatchSim([named_body("worm")])
    for _ in range(10):
        low.step(torch.full((1, 10), 0.6, dtype=torch.float64))
        clipped.step(torch.full((1, 10), -5.0, dtype=torch.float64))
    assert torch.equal(low.pos, clipped.pos)


def test_device_observables_at_rest():
    sim = BatchSim([named_body("biped"), np.array([[3, 3, 3, 3, 3]])])
    vol = sim.voxel_volume()
    n_vox = sim.topology.n_voxels.tolist()
    assert n_vox == [18, 5]
    assert torch.allclose(vol[0, :18], torch.full((18,), 0.01, dtype=torch.float64), rtol=1e-12, atol=0)
    assert torch.all(vol[1, 5:] == 0)
    assert torch.all(sim.voxel_velocity() == 0)
    assert sim.com_x[1].item() == pytest.approx(0.35)  # x from 0.1 to 0.6
    sim.step(torch.full((2, 18), 1.0, dtype=torch.float64))
    assert torch.all(sim.voxel_velocity()[0, :18].norm(dim=1) > 0)
    assert sim.reward[0].item() == pytest.approx((sim.com_x[0] - sim.com_x0[0]).item(), abs=1e-15)
