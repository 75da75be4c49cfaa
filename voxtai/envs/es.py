"""Batched evaluation for evolution strategies: a whole population of controller genomes, on one
body or jointly on several, in one simulator batch, through the same `episodes.evaluate` that the
paper's pipeline uses (500 steps, controller queried every 4th step, the paper's fitness).

    x = initial_genomes("modular", 16, seed=0)             # (16, 6497) float64
    f = evaluate(x, "biped", "modular", "Walker-v0")       # (16,) fitness, higher is better
"""

from __future__ import annotations

import numpy as np
import torch

from voxtai.control.controllers import Architecture, init_genomes
from voxtai.evolve.episodes import EpisodeConfig, Individual
from voxtai.evolve.episodes import evaluate as evaluate_individuals

from voxtai.envs.core import check_body
from voxtai.envs.tasks import get_task


def genome_size(controller: str = "modular") -> int:
    return Architecture(controller).n_params


def initial_genomes(controller: str, count: int, seed: int = 0) -> np.ndarray:
    """PyTorch's default initialisation of `count` controllers, as the paper's runs start."""
    return init_genomes(Architecture(controller), count, torch.Generator().manual_seed(seed)).numpy()


def evaluate(genomes, bodies, controller: str = "modular", task: str = "Walker-v0", *,
             steps: int | None = None, fitness: str = "paper", arch: str = "cpu",
             precision: str = "f64") -> np.ndarray:
    """(N,) fitness of each genome (rows of an (N, n_params) array; numpy or torch) on `bodies`:
    one body (matrix, name or body string) or a list of them, scored by the minimum over bodies.
    Fitness "paper" is Eq. 1 of the paper, "code" the plain Walker-v0 return."""
    spec = get_task(task)
    if task != "Walker-v0":  # episodes.evaluate runs the paper's protocol, defined on Walker-v0 only
        raise NotImplementedError(f"batched ES evaluation exists for Walker-v0 only, not {task}")
    single = isinstance(bodies, str) or np.asarray(bodies, dtype=object).ndim == 2
    body_list = [check_body(b) for b in ([bodies] if single else bodies)]
    net = Architecture(controller)
    population = net.check(torch.as_tensor(np.asarray(genomes) if not torch.is_tensor(genomes) else genomes,
                                            dtype=torch.float64), "genomes")
    individuals = [Individual(body_list, g, f"genome {i}") for i, g in enumerate(population)]
    config = EpisodeConfig(controller=controller, steps=steps or spec.max_episode_steps, fitness=fitness,
                           arch=arch, precision=precision)
    return evaluate_individuals(individuals, config).fitness
