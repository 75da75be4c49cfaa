"""A run's log format: the two CSV logs' headers and rows, and the saved genomes' names (written by
runner.py, replayed against by rebuild.py)."""

from __future__ import annotations

import numpy as np

from voxtai.evolve.evolution import Member, Repetition
from voxtai.sim.body import body_to_string

FITNESS_HEADER = ["rep", "gen", "best", "mean", "median"]
GENEALOGY_HEADER = ["rep", "gen", "id", "parent", "mutation", "fitness", "parent_fitness", "survived",
                    "body", "body_fitness"]
LOGS = ("fitness.csv", "genealogy.csv")


def _fmt(x: float) -> str:
    return repr(float(x))


def genealogy_rows(rep: Repetition, members: list[Member], survived: list[bool]) -> list[list]:
    return [[rep.index, m.born, m.id, m.parent, m.kind, _fmt(m.fitness), _fmt(m.parent_fitness), int(s),
             body_to_string(m.body) if m.body is not None else "",
             ";".join(_fmt(x) for x in m.body_fitness)] for m, s in zip(members, survived)]


def fitness_rows(generation: int, reps: list[Repetition]) -> list[list]:
    rows = []
    for rep in reps:
        f = np.array([m.fitness for m in rep.members])
        rows.append([rep.index, generation, _fmt(f.max()), _fmt(f.mean()), _fmt(np.median(f))])
    return rows


def genome_name(rep: int, generation: int) -> str:
    return f"rep{rep:03d}_gen{generation:05d}.npz"
