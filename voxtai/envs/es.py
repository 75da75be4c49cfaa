"""Batched evaluation for evolution strategies: a whole population of controller genomes, on one
body or jointly on several, in one simulator batch, through the same `episodes.evaluate` that the
paper's pipeline uses (controller queried every 4th step). On Walker-v0 an episode is the paper's
(500 steps, its fitness); on any other task it is the task's own (its max_episode_steps, EvoGym's
endings, fitness the summed task reward) and the controllers get the task's world inputs too,
so their genomes are longer there (`genome_size(controller, task)`).

    x = initial_genomes("modular", 16, seed=0)             # (16, 6497) float64
    f = evaluate(x, "biped", "modular", "Walker-v0")       # (16,) fitness, higher is better
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch

from voxtai.control.controllers import init_genomes
from voxtai.evolve.episodes import EpisodeConfig, Individual, task_architecture
from voxtai.evolve.episodes import evaluate as evaluate_individuals
from voxtai.sim.tasks import DEFAULT_TASK

from voxtai.envs.core import check_batch_count, check_body, check_task, max_episode_steps


def genome_size(controller: str = "modular", task: str = DEFAULT_TASK) -> int:
    return task_architecture(controller, check_task(task)).n_params


def initial_genomes(controller: str, count: int, seed: int = 0, task: str = DEFAULT_TASK) -> np.ndarray:
    """PyTorch's default initialisation of `count` controllers, as the paper's runs start; at most
    one simulator batch of them (what evaluate() takes at once)."""
    check_batch_count(count, "count")
    net = task_architecture(controller, check_task(task))
    return init_genomes(net, count, torch.Generator().manual_seed(seed)).numpy()


def evaluate(genomes, bodies, controller: str = "modular", task: str = "Walker-v0", *,
             steps: int | None = None, fitness: str = "paper", arch: str = "cpu",
             precision: str = "f64") -> np.ndarray:
    """(N,) fitness of each genome (rows of an (N, n_params) array; numpy or torch) on `bodies`:
    one body (matrix, name or body string) or a list of them, scored by the minimum over bodies.
    On Walker-v0, `steps` is the episode length (default 500) and fitness "paper" is Eq. 1 of the
    paper, "code" the plain Walker-v0 return; other tasks score the summed task reward over their
    own episodes, which `steps` and `fitness` do not change (the pipeline's episodes.evaluate)."""
    task = check_task(task)
    if task != DEFAULT_TASK and (steps is not None or fitness != "paper"):
        raise gym.error.Error(f"steps and fitness apply to Walker-v0 only; {task} runs its own "
                              f"{max_episode_steps(task)}-step episodes scored by the summed task reward")
    single = isinstance(bodies, str) or np.asarray(bodies, dtype=object).ndim == 2
    body_list = [check_body(b, task) for b in ([bodies] if single else bodies)]
    net = task_architecture(controller, task)
    population = net.check(torch.as_tensor(np.asarray(genomes) if not torch.is_tensor(genomes) else genomes,
                                            dtype=torch.float64), "genomes")
    individuals = [Individual(body_list, g, f"genome {i}") for i, g in enumerate(population)]
    config = EpisodeConfig(controller=controller, steps=steps or max_episode_steps(DEFAULT_TASK),
                           fitness=fitness, arch=arch, precision=precision, task=task)
    return evaluate_individuals(individuals, config).fitness
