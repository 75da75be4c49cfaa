import math

import numpy as np
import pytest

from voxtai.evolve.selection import dominance_levels, log_rank_index, select


def test_dominance_counts_on_a_hand_made_population():
    fitness = np.array([3.0, 2.0, 1.0, 2.5])
    age = np.array([2, 0, 0, 1])
    # Only individual 2 (f 1, age 0) has someone at least as fit and at most as old: individual 1.
    assert dominance_levels(fitness, age).tolist() == [0, 0, 1, 0]


def test_exact_ties_the_earlier_in_age_order_is_dominated():
    levels = dominance_levels(np.array([1.0, 1.0]), np.array([1, 1]))
    assert levels.tolist() == [1, 0]
    levels = dominance_levels(np.array([1.0, 1.0, 1.0]), np.array([4, 4, 4]))
    assert levels.tolist() == [2, 1, 0]


def test_weak_dominance_counts_every_dominator():
    fitness = np.array([5.0, 4.0, 3.0, 2.0])
    age = np.zeros(4, dtype=int)
    assert dominance_levels(fitness, age).tolist() == [0, 1, 2, 3]


def test_elitism_fittest_always_survives_and_comes_first():
    rng = np.random.default_rng(0)
    for _ in range(200):
        f = np.round(rng.normal(size=33), 1)  # rounding makes ties
        age = rng.integers(0, 4, size=33)
        best = int(np.argmax(f))
        if (f == f[best]).sum() > 1:
            continue
        chosen = select(f, age, 16, rng)
        assert len(chosen) == 16 and len(set(chosen)) == 16
        assert chosen[0] == best


def test_level_zero_kept_whole_when_it_fits():
    f = np.array([1.0, 2.0, 3.0, 0.5])
    age = np.array([0, 1, 2, 0])  # a Pareto front of three: (1,0), (2,1), (3,2); 0.5 is dominated
    chosen = select(f, age, 3, np.random.default_rng(1))
    assert sorted(chosen) == [0, 1, 2] and chosen[0] == 2  # ordered by -fitness within the level


def test_log_rank_draw_frequencies():
    n = 10
    rng = np.random.default_rng(2)
    draws = np.array([log_rank_index(n, r) for r in rng.random(100_000)])
    for i in range(1, n):
        expected = math.log((i + 1) / i) / math.log(n)
        assert abs(np.mean(draws == i) - expected) < 0.006
    assert draws.min() >= 1 and draws.max() <= n - 1


@pytest.mark.parametrize("r", [0.0, 0.3010299956639812, 0.5, 0.999999])
def test_log_rank_boundaries(r):
    i = log_rank_index(10, r)
    assert math.log(i) / math.log(10) <= r < math.log(i + 1) / math.log(10)
