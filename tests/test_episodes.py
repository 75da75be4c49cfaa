import numpy as np
import pytest
import torch

from voxtai.sim.body import named_body
from voxtai.control.controllers import Architecture, init_genomes
from voxtai.evolve.episodes import EpisodeConfig, Individual, evaluate, fitness_of
from voxtai.evolve.mutation import random_body
from voxtai.sim.replay import load_case
from voxtai.sim.simulator import BatchSim


def _population(kind, n, seed=0):
    rng = np.random.default_rng(seed)
    genomes = init_genomes(Architecture(kind), n, torch.Generator().manual_seed(seed))
    return [Individual([random_body(rng)], genomes[i], f"ind {i}") for i in range(n)]


def test_full_episode_queries_at_0_4_to_496():
    ind = _population("modular", 1)[0]
    result = evaluate([Individual([named_body("biped")], ind.genome)], EpisodeConfig("modular"))
    assert len(result.query_times) == 125
    assert result.query_times[:8] == [0, 4, 8, 12, 16, 20, 24, 3]
    assert result.query_times[-1] == 496 % 25
    assert result.steps[0, 0] == 500 and result.reason[0, 0] == "time"
    assert result.fitness[0] == pytest.approx(result.distance[0, 0], abs=1e-12)  # Eq. 1 at the limit = dx


@pytest.mark.parametrize("kind", ["modular", "global"])
def test_batch_of_1700_equals_each_alone_bit_for_bit(kind):
    population = _population(kind, 1700, seed=7)
    config = EpisodeConfig(kind, steps=24)
    together = evaluate(population, config)
    assert together.fitness.shape == (1700,) and np.isfinite(together.fitness).all()
    picks = [0, 1, 613, 1102, 1699]
    for i in picks:
        alone = evaluate([population[i]], config)
        assert alone.fitness[0] == together.fitness[i], i
    mixed = evaluate([population[i] for i in picks] + population[100:140], config)
    assert np.array_equal(mixed.fitness[:5], together.fitness[picks])


def test_zero_controller_equals_constant_ratio_1_1():
    arch = Architecture("global")
    zero = torch.zeros(arch.n_params, dtype=torch.float64)
    biped = named_body("biped")
    result = evaluate([Individual([biped], zero)], EpisodeConfig("global"))
    sim = BatchSim([biped])
    for _ in range(500):
        sim.step(torch.full((1, 18), 1.1, dtype=torch.float64))
    dx = float(sim.com_x[0] - sim.com_x0[0])
    assert result.distance[0, 0] == dx
    assert result.fitness[0] == dx and result.steps[0, 0] == 500


def test_joint_fitness_is_min_over_bodies():
    genome = _population("modular", 1, seed=3)[0].genome
    bodies = [named_body(n) for n in ("biped", "worm", "triped", "block")]
    config = EpisodeConfig("modular", steps=60)
    joint = evaluate([Individual(bodies, genome)], config)
    singles = [evaluate([Individual([b], genome)], config).fitness[0] for b in bodies]
    assert np.array_equal(joint.body_fitness[0], singles)
    assert joint.fitness[0] == min(singles)


def test_fitness_formulas_on_an_unstable_episode():
    case = load_case("tests/data/walker_triped_sine.npz")
    sim = BatchSim([case.body])
    for a in case.actions:
        sim.step(torch.from_numpy(a).unsqueeze(0))
    paper, dx, steps, reason = fitness_of(sim, EpisodeConfig("global"))
    code, *_ = fitness_of(sim, EpisodeConfig("global", fitness="code"))
    assert steps[0] == 264 and reason[0] == "unstable"
    assert code[0] == pytest.approx(dx[0] - 3.0, abs=1e-12)
    assert paper[0] == pytest.approx(dx[0] - 3.0 + 0.01 * (500 - 264), abs=1e-12)
    assert code[0] == pytest.approx(float(sim.total_reward[0]), abs=1e-12)  # sum of Walker-v0 rewards
