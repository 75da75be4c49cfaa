import math

import numpy as np
import pytest
import torch

from voxtai.control.controllers import Architecture, Policy, init_genomes, to_module
from voxtai.errors import VoxtaiError


def observation_rows(batch: int, rows: int, seed: int, zeros: float = 0.3) -> torch.Tensor:
    """(batch, rows, 208) random rows shaped as observations are: per window cell a one-hot
    material, then volume and velocity (a share of them zero, as empty cells are); time; padding."""
    g = torch.Generator().manual_seed(seed)
    materials = torch.randint(0, 5, (batch, rows, 25), generator=g)
    values = torch.rand((batch, rows, 25, 3), generator=g, dtype=torch.float64) * 2 - 1
    values[torch.rand((batch, rows, 25, 3), generator=g) < zeros] = 0.0
    cells = torch.cat([torch.nn.functional.one_hot(materials, 5).to(torch.float64), values], dim=-1)
    time = torch.randint(0, 25, (batch, rows, 1), generator=g).to(torch.float64)
    return torch.cat([cells.reshape(batch, rows, 200), time, torch.zeros((batch, rows, 7), dtype=torch.float64)], -1)


@pytest.mark.parametrize("kind, count", [("modular", 6497), ("global", 7289)])
def test_parameter_counts(kind, count):
    arch = Architecture(kind)
    assert arch.n_params == count
    assert sum(p.numel() for p in to_module(arch, torch.zeros(count, dtype=torch.float64)).parameters()) == count


@pytest.mark.parametrize("kind", ["modular", "global"])
def test_genome_round_trip_through_torch_modules(kind):
    arch = Architecture(kind)
    genome = init_genomes(arch, 1, torch.Generator().manual_seed(5))[0]
    net = to_module(arch, genome)
    back = torch.nn.utils.parameters_to_vector(net.parameters())
    assert torch.equal(back, genome)
    # layer views are W1 [out, in], b1, W2, b2 in that order
    w1, b1, w2, b2 = arch.layers(genome.unsqueeze(0))
    assert torch.equal(w1[0], net[0].weight) and torch.equal(b2[0], net[2].bias)


@pytest.mark.parametrize("kind", ["modular", "global"])
def test_policy_equals_torch_module(kind):
    arch = Architecture(kind)
    genomes = init_genomes(arch, 3, torch.Generator().manual_seed(2))
    rows = 25 if kind == "modular" else 1
    x = observation_rows(3, rows, 3)
    out = Policy.of(arch, genomes)(x)  # rows are stored 208 wide
    for i in range(3):
        assert torch.allclose(out[i], to_module(arch, genomes[i])(x[i, :, :201]), rtol=0, atol=1e-15)


def test_default_init_bounds_and_seeding():
    arch = Architecture("global")
    g = init_genomes(arch, 200, torch.Generator().manual_seed(0))
    w1, b1, w2, b2 = arch.layers(g)
    for tensor, fan_in in ((w1, 201), (b1, 201), (w2, 32), (b2, 32)):
        bound = 1 / math.sqrt(fan_in)
        assert tensor.abs().max() <= bound
        assert tensor.abs().max() > 0.99 * bound  # the whole range is used
        assert abs(float(tensor.mean())) < 0.05 * bound
    again = init_genomes(arch, 200, torch.Generator().manual_seed(0))
    assert torch.equal(g, again)
    assert not torch.equal(g, init_genomes(arch, 200, torch.Generator().manual_seed(1)))
    assert g.dtype == torch.float64


def test_zero_weights_give_ratio_1_1():
    arch = Architecture("modular")
    out = Policy.of(arch, torch.zeros(2, arch.n_params, dtype=torch.float64))(observation_rows(2, 25, 1))
    assert torch.equal(0.6 + out, torch.full((2, 25, 1), 1.1, dtype=torch.float64))


def test_global_outputs_at_non_actuator_cells_are_dropped():
    arch = Architecture("global")
    genome = torch.zeros(1, arch.n_params, dtype=torch.float64)
    genome[0, -25:] = torch.arange(25, dtype=torch.float64)  # b2: output z = cell index
    table = torch.zeros((26, 4), dtype=torch.float64)
    rows = torch.arange(26, dtype=torch.int32).view(1, 1, 26)
    cells = torch.tensor([[3, 7, 24]], dtype=torch.int32)
    act = Policy.of(arch, genome).actions(table, rows, torch.tensor([3], dtype=torch.int32), cells,
                                          torch.zeros((1, 1, 1), dtype=torch.float64),
                                          torch.ones((1, 3), dtype=torch.float64), serial=True)
    assert torch.allclose(act[0], 0.6 + torch.sigmoid(torch.tensor([3.0, 7.0, 24.0], dtype=torch.float64)),
                          rtol=0, atol=5e-16)  # an ulp of the action either way


def _sigmoid(z: list[float]) -> list[float]:
    """fmath's sigmoid, run on its own."""
    import taichi as ti

    from voxtai.sim import fmath

    @ti.kernel
    def apply(z: ti.types.ndarray(), out: ti.types.ndarray()):
        for i in range(z.shape[0]):
            out[i] = fmath.sigmoid(z[i])

    out = np.zeros(len(z))
    apply(np.array(z), out)
    return out.tolist()


@pytest.mark.parametrize("kind", ["modular", "global"])
def test_the_forward_pass_is_its_stated_order_of_operations(kind):
    """Each sum from +0 in index order, each product and sum rounded once, the bias last, zero
    inputs skipped (which must change no bit): written out in Python floats, the same bits."""
    arch = Architecture(kind)
    genome = init_genomes(arch, 1, torch.Generator().manual_seed(8))
    x = observation_rows(1, 1, 9, zeros=0.5)
    ours = Policy.of(arch, genome)(x)[0, 0].tolist()
    w1, b1, w2, b2 = (t[0].tolist() for t in arch.layers(genome))
    row = x[0, 0].tolist()
    hidden = []
    for j in range(arch.hidden):
        acc = 0.0
        for k in range(arch.inputs):
            acc = acc + row[k] * w1[j][k]
        hidden.append(max(acc + b1[j], 0.0))
    z = []
    for o in range(arch.outputs):
        acc = 0.0
        for j in range(arch.hidden):
            acc = acc + hidden[j] * w2[o][j]
        z.append(acc + b2[o])
    assert ours == _sigmoid(z)


def test_rows_that_are_not_observations_are_refused():
    arch = Architecture("modular")
    policy = Policy.of(arch, init_genomes(arch, 1, torch.Generator().manual_seed(1)))
    x = observation_rows(1, 2, 4)
    x[0, 1, 3] += 0.5  # a cell whose material one-hot is not one
    with pytest.raises(VoxtaiError, match="one-hot material"):
        policy(x)
    with pytest.raises(VoxtaiError, match="201"):
        policy(x[..., :150])


def test_bad_genomes_are_named():
    arch = Architecture("modular")
    with pytest.raises(VoxtaiError, match="6497 parameters"):
        arch.check(torch.zeros(7289), "g.npy")
    with pytest.raises(VoxtaiError, match="NaN"):
        arch.check(torch.full((6497,), float("nan")), "g.npy")
    with pytest.raises(VoxtaiError, match="unknown controller"):
        Architecture("hybrid")


def test_policy_is_batch_invariant_bit_for_bit():
    arch = Architecture("modular")
    genomes = init_genomes(arch, 300, torch.Generator().manual_seed(4))
    x = observation_rows(300, 25, 5)
    full = Policy.of(arch, genomes)(x)
    for i in np.random.default_rng(0).choice(300, 20, replace=False):
        assert torch.equal(Policy.of(arch, genomes[i:i + 1])(x[i:i + 1])[0], full[i])


@pytest.mark.parametrize("kind", ["modular", "global"])
def test_the_bridge_acts_as_the_dense_observation_says_bit_for_bit(kind):
    from voxtai.sim.body import named_body
    from voxtai.control.bridge import Bridge
    from voxtai.evolve.mutation import random_body
    from voxtai.control.observations import cell_features, global_observation, modular_observation, time_input
    from voxtai.sim.simulator import BatchSim

    rng = np.random.default_rng(0)
    bodies = [named_body("block"), random_body(rng), named_body("worm"), random_body(rng)]
    sim = BatchSim(bodies)
    sim.step(torch.full((4, sim.max_actuators), 1.3, dtype=torch.float64), 8)
    arch = Architecture(kind)
    genomes = init_genomes(arch, 4, torch.Generator().manual_seed(9))
    bridge = Bridge(sim, arch, genomes)
    act, _ = bridge()
    layout = bridge.layout
    blocks, clock = cell_features(sim, layout), time_input(sim)
    if kind == "modular":
        dense = Policy.of(arch, genomes)(modular_observation(blocks, clock, layout))[..., 0]
    else:
        out = Policy.of(arch, genomes)(global_observation(blocks, clock, layout)[:, None])[:, 0]
        dense = torch.gather(out, 1, layout.actuator_cells)
    for r, n in enumerate(sim.n_actuators):
        assert torch.equal(act[r, :n], 0.6 + dense[r, :n])
        assert torch.all(act[r, n:] == 1.0)  # padding
