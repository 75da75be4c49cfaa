"""(mu + lambda) age-fitness evolution of body and controller, every repetition in one batch.

Per generation and repetition (method spec §5-§6): each of the 16 parents makes one child (body
mutation with probability mc_ratio when bodies evolve, else controller mutation), one random
newcomer joins, the 17 new individuals of *every* repetition are evaluated in one simulator batch,
and each repetition selects its 16 survivors from 33. Every repetition owns its RNG streams
(numpy for bodies and selection, torch for controllers), seeded from seed + k, so repetition k
gives the same result alone or beside 99 others.

The loop is ask/tell: `ask` makes a repetition's newcomers, `tell` hands their fitness back.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import torch

from voxtai.sim.body import load_body
from voxtai.evolve.config import RunConfig
from voxtai.control.controllers import init_genomes
from voxtai.evolve.episodes import EpisodeConfig, Evaluation, Individual, evaluate, task_architecture
from voxtai.evolve.mutation import mutate_body, mutate_controllers, random_body
from voxtai.evolve.selection import select

RANDOM, BODY, CONTROLLER = "random", "body", "controller"


@dataclass
class Member:
    id: int
    parent: int  # -1 for a random individual
    kind: str  # RANDOM, BODY or CONTROLLER: how it was made
    body: np.ndarray | None  # None in fixed-morphology runs (the run's bodies are used)
    genome: torch.Tensor
    born: int  # generation
    parent_fitness: float = float("nan")
    fitness: float = float("nan")
    body_fitness: tuple[float, ...] = ()
    age: int = 0


@dataclass
class Repetition:
    index: int
    seed: int
    rng: np.random.Generator
    torch_rng: torch.Generator
    next_id: int = 0
    members: list[Member] = field(default_factory=list)

    @classmethod
    def start(cls, index: int, seed: int) -> "Repetition":
        return cls(index, seed, np.random.default_rng(seed), torch.Generator().manual_seed(seed))

    def new_id(self) -> int:
        self.next_id += 1
        return self.next_id - 1


class Evolution:
    """The study's algorithm, independent of files (see `runner.py` for those)."""

    def __init__(self, config: RunConfig, legacy_noise: Callable[[int], bool] = lambda generation: False):
        self.config = config
        self.legacy_noise = legacy_noise  # generation -> its controller mutations drew torch.randn (noise.py)
        self.arch = task_architecture(config.controller, config.task)
        self.fixed_bodies = [load_body(b) for b in config.bodies]
        self.episode = EpisodeConfig(controller=config.controller, steps=config.episode_steps,
                                     fitness=config.fitness, volume_bug=config.int_volume_bug,
                                     arch=config.arch, precision=config.precision, task=config.task)

    @property
    def evolves_bodies(self) -> bool:
        return self.config.experiment == "coopt"

    # ---- ask ----
    def _newcomer(self, rep: Repetition, generation: int) -> Member:
        body = random_body(rep.rng) if self.evolves_bodies else None
        genome = init_genomes(self.arch, 1, rep.torch_rng)[0]
        return Member(rep.new_id(), -1, RANDOM, body, genome, generation)

    def initial(self, rep: Repetition) -> list[Member]:
        return [self._newcomer(rep, 0) for _ in range(self.config.population)]

    def ask(self, rep: Repetition, generation: int) -> list[Member]:
        """One child per parent, in the population's order, then the newcomers."""
        children = []
        brain_parents = []
        for parent in rep.members:
            u = int(rep.rng.integers(100))
            body_child = self.evolves_bodies and u < round(100 * self.config.mc_ratio)
            body = mutate_body(parent.body, rep.rng, self.config.body_mutation) if body_child else parent.body
            if not body_child:
                brain_parents.append(len(children))
            children.append(Member(rep.new_id(), parent.id, BODY if body_child else CONTROLLER, body,
                                   parent.genome, generation, parent.fitness))
        if brain_parents:
            stacked = torch.stack([children[i].genome for i in brain_parents])
            mutated = mutate_controllers(stacked, rep.torch_rng, self.config.controller_sigma,
                                         self.legacy_noise(generation))
            for row, i in enumerate(brain_parents):
                children[i].genome = mutated[row]
        return children + [self._newcomer(rep, generation) for _ in range(self.config.newcomers)]

    # ---- evaluate (all repetitions at once) ----
    def evaluate(self, batches: list[list[Member]]) -> Evaluation:
        flat = [m for batch in batches for m in batch]
        individuals = [Individual([m.body] if self.evolves_bodies else self.fixed_bodies, m.genome,
                                  f"individual {m.id}") for m in flat]
        result = evaluate(individuals, self.episode)
        for m, f, bf in zip(flat, result.fitness, result.body_fitness):
            m.fitness = float(f)
            m.body_fitness = tuple(float(x) for x in bf if not np.isnan(x))
        return result

    # ---- one generation of every repetition ----
    def generation(self, reps: list[Repetition], generation: int,
                   evaluate: Callable[[list[list[Member]]], Evaluation | None] | None = None
                   ) -> tuple[list[list[Member]], list[list[bool]], Evaluation | None]:
        """Generation 0 (random individuals, ranked) or one ask/evaluate/tell round; returns each
        repetition's new individuals, which of them survived, and the evaluation. `evaluate`
        replaces the episodes (a run rebuilt from its logs hands back the logged fitness)."""
        evaluate = evaluate or self.evaluate
        if generation == 0:
            batches = [self.initial(rep) for rep in reps]
            result = evaluate(batches)
            for rep, batch in zip(reps, batches):
                rep.members = sorted(batch, key=lambda m: -m.fitness)
            return batches, [[True] * len(b) for b in batches], result
        batches = [self.ask(rep, generation) for rep in reps]
        result = evaluate(batches)
        return batches, [self.tell(rep, batch) for rep, batch in zip(reps, batches)], result

    # ---- tell ----
    def tell(self, rep: Repetition, newcomers: list[Member]) -> list[bool]:
        """Select the survivors; returns, per newcomer, whether it survived."""
        pool = rep.members + newcomers
        keep = select(np.array([m.fitness for m in pool]), np.array([m.age for m in pool]),
                      self.config.population, rep.rng)
        rep.members = [pool[i] for i in keep]
        for m in rep.members:
            m.age += 1
        survivors = {id(m) for m in rep.members}
        return [id(m) in survivors for m in newcomers]
