import numpy as np
import torch

from voxtai.sim.body import ACTUATORS, is_connected, named_body, validate_body
from voxtai.evolve.mutation import mutate_body, mutate_controllers, normalise, random_body


def _valid(body):
    assert is_connected(body)
    assert np.count_nonzero(body) >= 5
    assert np.isin(body, ACTUATORS).sum() >= 2
    assert body[-1].any() and body[:, 0].any()  # moved to the bottom-left
    validate_body(body)


def test_random_bodies_obey_the_constraints_and_are_small():
    rng = np.random.default_rng(0)
    bodies = [random_body(rng) for _ in range(400)]
    for b in bodies:
        _valid(b)
    mean = np.mean([np.count_nonzero(b) for b in bodies])
    assert 5.2 < mean < 6.1  # method spec: about 5.6


def test_body_mutation_constraints_and_typical_change():
    rng = np.random.default_rng(1)
    biped = named_body("biped")
    changes = []
    for _ in range(400):
        child = mutate_body(biped, rng)
        _valid(child)
        changes.append(np.count_nonzero(child != biped))
    assert 2.2 < np.mean(changes) < 3.1  # method spec: mean Hamming change about 2.6
    for variant in ("code", "reject"):
        body = random_body(rng)
        for _ in range(50):
            body = mutate_body(body, rng, variant)
            _valid(body)


def test_mutation_is_seeded():
    a = [mutate_body(named_body("worm"), np.random.default_rng(5)) for _ in range(3)]
    assert all(np.array_equal(a[0], x) for x in a)


def test_normalise_moves_to_bottom_left():
    body = np.zeros((5, 5), dtype=np.int64)
    body[1, 2] = body[1, 3] = 3
    out = normalise(body)
    assert out[4, 0] == 3 and out[4, 1] == 3 and np.count_nonzero(out) == 2


def test_controller_mutation_is_gaussian_with_sigma_0_1():
    genomes = torch.zeros(4, 20000, dtype=torch.float64)
    child = mutate_controllers(genomes, torch.Generator().manual_seed(0))
    assert abs(float(child.std()) - 0.1) < 0.002 and abs(float(child.mean())) < 0.002
    assert torch.equal(child, mutate_controllers(genomes, torch.Generator().manual_seed(0)))


def test_connectivity_agrees_with_scipy_labelling_on_random_grids():
    from scipy import ndimage

    rng = np.random.default_rng(5)
    four = ndimage.generate_binary_structure(2, 1)
    seen = set()
    for rows, cols, p in [(5, 5, 0.3), (5, 5, 0.5), (5, 5, 0.8), (1, 1, 0.5), (3, 7, 0.6), (8, 2, 0.7)]:
        for _ in range(500):
            grid = rng.integers(1, 5, (rows, cols)) * (rng.random((rows, cols)) < p)
            _, components = ndimage.label(grid != 0, structure=four)
            assert is_connected(grid) == (components == 1), grid
            seen.add(components == 1)
    assert seen == {True, False}
