"""Batched episodes: every (individual, body) pair of a population in one simulator batch.

Protocol (method spec §1-§2): 500 env steps; the controller is queried at steps 0, 4, ..., 496
and its action held for 4 steps; a robot that reaches the goal or goes unstable stops while the
others go on. Fitness (paper, Eq. 1) = dx + 1[goal] - 0.01 T + 5 - 3 1[unstable], written here as
dx + 1[goal] + 0.01 (limit - T) - 3 1[unstable] so a robot that runs to the limit scores dx for
any limit (identical to Eq. 1 at the paper's 500). `fitness="code"` is the plain Walker-v0 return
dx + 1[goal] - 3 1[unstable]. Multi-body individuals score the minimum over their bodies.

On any other task (`task`, tasks/) an episode is the task's own: it lasts the task's
max_episode_steps (`steps` is Walker-v0's), ends where EvoGym's task ends it, and its fitness is
the summed task reward; the controllers get the task's world inputs (terrain sight, other bodies,
goals) after the paper's inputs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import torch

from voxtai.control.bridge import Bridge
from voxtai.control.controllers import Architecture
from voxtai.errors import VoxtaiError
from voxtai.control.observations import INPUTS
from voxtai.sim.simulator import BatchSim
from voxtai.sim.tasks import DEFAULT_TASK, TaskRun, world_inputs

FITNESS_KINDS = ("paper", "code")


@dataclass(frozen=True)
class EpisodeConfig:
    controller: str = "modular"
    steps: int = 500
    action_repeat: int = 4
    fitness: str = "paper"
    volume_bug: bool = False
    arch: str = "cpu"
    precision: str = "f64"
    task: str = DEFAULT_TASK

    def __post_init__(self):
        if self.fitness not in FITNESS_KINDS:
            raise VoxtaiError(f"unknown fitness {self.fitness!r}; choose paper or code")
        if self.steps < 1 or self.action_repeat < 1:
            raise VoxtaiError("episode steps and action repeat must be positive")
        task_architecture(self.controller, self.task)  # validates both names
        if self.task != DEFAULT_TASK and self.fitness != "paper":
            raise VoxtaiError(f"fitness {self.fitness!r} is Walker-v0's; {self.task} scores its summed task reward")


def task_architecture(controller: str, task: str = DEFAULT_TASK) -> Architecture:
    """The paper's controller with the task's world inputs appended."""
    return Architecture(controller, inputs=INPUTS + world_inputs(task))


@dataclass
class Individual:
    bodies: list[np.ndarray]
    genome: torch.Tensor  # (n_params,)
    name: str = "individual"


@dataclass
class Evaluation:
    """Per individual (N) and body (K, NaN/-1/'' where an individual has fewer bodies)."""

    fitness: np.ndarray  # (N,) min over bodies
    body_fitness: np.ndarray  # (N, K)
    distance: np.ndarray  # (N, K) COM x change, sim units
    steps: np.ndarray  # (N, K) env steps executed (the unstable one included)
    reason: np.ndarray  # (N, K) 'goal' | 'unstable' | 'time', or 'ended' (a task's own end)
    query_times: list[int] = field(default_factory=list)  # time inputs seen, first robot
    seconds: float = 0.0
    bridge_seconds: float = 0.0  # observations + controller, the torch side


def _synchronize(sim: BatchSim) -> None:
    if sim.backend.arch == "cuda":
        torch.cuda.synchronize()


def run_episodes(sim: BatchSim, arch: Architecture, genomes: torch.Tensor, config: EpisodeConfig,
                 after_query: Callable[[BatchSim], None] | None = None):
    """Drive `sim` (fresh from reset) with one genome per robot; returns (query_times, bridge_s,
    the TaskRun on tasks other than Walker-v0, else None).

    `after_query(sim)` (e.g. a recorder) runs after each held action block."""
    run = None if config.task == DEFAULT_TASK else TaskRun(sim, config.task)
    world = run.world_inputs if run is not None and run.task.world_terms else None
    to_actions = Bridge(sim, arch, genomes, config.volume_bug, world)
    steps = config.steps if run is None else run.limit
    queries = -(-steps // config.action_repeat)
    times, bridge = [], 0.0
    for q in range(queries):
        if bool(sim.done.all()):
            break
        start = time.perf_counter()
        act, clock = to_actions()
        _synchronize(sim)
        bridge += time.perf_counter() - start
        times.append(int(clock[0, 0]))
        held = min(config.action_repeat, steps - q * config.action_repeat)
        if run is None:
            sim.step(act, held)
        else:
            for _ in range(held):
                run.step(act)
        if after_query is not None:
            after_query(sim)
    return times, bridge, run


def fitness_of(sim: BatchSim, config: EpisodeConfig, run: TaskRun | None = None):
    """Per-robot fitness, distance, executed steps and termination reason."""
    if run is not None:
        unstable = sim.unstable.cpu().numpy()
        reason = np.where(unstable, "unstable", np.where(run.terminated.cpu().numpy(), "ended", "time"))
        dx = (sim.com_x - sim.com_x0).double().cpu().numpy()
        return (run.total_reward.double().cpu().numpy(), dx, run.steps.cpu().numpy().astype(np.int64),
                reason)
    unstable = sim.unstable.double().cpu().numpy()
    goal = sim.reached_goal.double().cpu().numpy()
    executed = sim.steps.double().cpu().numpy() + unstable
    dx = (sim.com_x - sim.com_x0).double().cpu().numpy()
    score = dx + goal - 3.0 * unstable
    if config.fitness == "paper":
        score = score + 0.01 * (config.steps - executed)
    reason = np.where(goal > 0, "goal", np.where(unstable > 0, "unstable", "time"))
    return score, dx, executed.astype(np.int64), reason


def evaluate(individuals: list[Individual], config: EpisodeConfig) -> Evaluation:
    """Evaluate every individual on each of its bodies, all in one simulator batch."""
    if not individuals:
        raise VoxtaiError("nothing to evaluate")
    arch = task_architecture(config.controller, config.task)
    owners, bodies, names, genomes = [], [], [], []
    for i, ind in enumerate(individuals):
        if not ind.bodies:
            raise VoxtaiError(f"{ind.name}: no body to evaluate on")
        genome = arch.check(torch.as_tensor(ind.genome), ind.name)[0]
        for k, body in enumerate(ind.bodies):
            owners.append((i, k))
            bodies.append(body)
            names.append(ind.name if len(ind.bodies) == 1 else f"{ind.name} body {k}")
            genomes.append(genome)
    start = time.perf_counter()
    sim = BatchSim(bodies, names=names, arch=config.arch, precision=config.precision, task=config.task)
    shapes = sorted({m.body.shape for m in sim.meshes})
    if not arch.takes(shapes):
        raise VoxtaiError(f"controllers expect bodies in one {arch.cells}-cell box (5x5); got {shapes}")
    query_times, bridge, run = run_episodes(sim, arch, torch.stack(genomes), config)
    score, dx, executed, reason = fitness_of(sim, config, run)
    seconds = time.perf_counter() - start
    n, k = len(individuals), max(len(ind.bodies) for ind in individuals)
    body_fitness = np.full((n, k), np.nan)
    distance = np.full((n, k), np.nan)
    steps = np.full((n, k), -1, dtype=np.int64)
    reasons = np.full((n, k), "", dtype=object)
    rows, cols = np.array(owners).T
    body_fitness[rows, cols] = score
    distance[rows, cols] = dx
    steps[rows, cols] = executed
    reasons[rows, cols] = reason
    return Evaluation(np.nanmin(body_fitness, axis=1), body_fitness, distance, steps, reasons,
                      query_times, seconds, bridge)
