"""Age-fitness Pareto selection exactly as the paper's code does it (method spec §6.1-§6.2)."""

from __future__ import annotations

import math

import numpy as np


def dominance_levels(fitness: np.ndarray, age: np.ndarray) -> np.ndarray:
    """Number of individuals dominating each one (a count, not a front index).

    b dominates a iff f_b >= f_a and age_b <= age_a (weak). Walking the age-sorted order, a is not
    marked dominated by b when b is already marked dominated by a, so of two exact ties the one
    earlier in that order is the dominated one.
    """
    n = len(fitness)
    order = sorted(range(n), key=lambda i: age[i])  # stable
    dominated_by = [set() for _ in range(n)]
    for a in order:
        for b in order:
            if b != a and fitness[b] >= fitness[a] and age[b] <= age[a] and a not in dominated_by[b]:
                dominated_by[a].add(b)
    return np.array([len(d) for d in dominated_by], dtype=np.int64)


def log_rank_index(size: int, r: float) -> int:
    """The i in 1..size-1 with ln i / ln size <= r < ln(i+1) / ln size, i.e. P(i) = ln((i+1)/i)/ln size."""
    i = int(math.floor(math.exp(r * math.log(size))))
    while i + 1 < size and math.log(i + 1) / math.log(size) <= r:  # guard against exp/log round-off
        i += 1
    while i > 1 and math.log(i) / math.log(size) > r:
        i -= 1
    return min(max(i, 1), size - 1)


def select(fitness: np.ndarray, age: np.ndarray, keep: int, rng: np.random.Generator) -> list[int]:
    """Indices of the `keep` survivors, best first (so element 0 is the fittest individual)."""
    fitness = np.asarray(fitness, dtype=np.float64)
    age = np.asarray(age)
    level = dominance_levels(fitness, age)
    order = sorted(range(len(fitness)), key=lambda i: age[i])
    order = sorted(order, key=lambda i: -fitness[i])
    order = sorted(order, key=lambda i: level[i])
    chosen: list[int] = []
    for lv in sorted(set(level.tolist())):
        group = [i for i in order if level[i] == lv]
        room = keep - len(chosen)
        if room <= 0:
            break
        if len(group) <= room:
            chosen.extend(group)
            continue
        chosen.append(group[0])
        taken = {group[0]}
        while len(chosen) < keep:
            pick = group[log_rank_index(len(group), float(rng.random()))]
            if pick not in taken:
                taken.add(pick)
                chosen.append(pick)
    return chosen
