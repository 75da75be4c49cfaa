"""Copies of one body on one task in one BatchSim: what the single and the vector env share.

The task's episodes (reward, termination, truncation, observation: EvoGym 2.0.0's) are
voxtai.sim.tasks' TaskRun; this module adds the gymnasium spaces and the input checks, so that a
bad task, body or action ends in one gymnasium-style error that names the problem, before
anything reaches torch or the Taichi kernel.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch

from voxtai.errors import VoxtaiError
from voxtai.sim.body import load_body, validate_body
from voxtai.sim.simulator import MAX_BATCH, BatchSim
from voxtai.sim.tasks import TASKS, TaskRun
from voxtai.sim.worlds import check_start, load_world

ACTION_LOW, ACTION_HIGH = 0.6, 1.6  # EvoGym's action box; the simulator clips to it, as EvoGym does
OBS_BOUND = 100.0  # EvoGym's Box(-100, 100) for every observation entry of every task


class InvalidBody(VoxtaiError, gym.error.Error):
    """A body that EvoGym would reject, or that voxtai cannot simulate."""


class InvalidAction(VoxtaiError, gym.error.InvalidAction):
    """Actions of the wrong shape, not numbers, or NaN."""


class ResetNeeded(VoxtaiError, gym.error.ResetNeeded):
    """A step of an episode that has already ended."""


class InvalidDraws(VoxtaiError, gym.error.Error):
    """reset(options={"draws": ...}) that the task cannot draw: not numbers, NaN, out of range."""


def reset_run(run: TaskRun, mask=None, seed: int | None = None, draws=None) -> None:
    """run.reset, with a bad `draws` option as gymnasium's error naming it."""
    try:
        run.reset(mask, seed=seed, draws=draws)
    except VoxtaiError as exc:
        if draws is None:
            raise
        raise InvalidDraws(f"options['draws']: {exc}") from None


def check_task(task: str) -> str:
    if task not in TASKS:
        raise gym.error.UnregisteredEnv(f"voxtai has no task {task!r}; known: {', '.join(TASKS)}")
    return task


def max_episode_steps(task: str) -> int:
    """EvoGym's time limit of the task (the TimeLimit that gym.make adds)."""
    return load_world(check_task(task)).max_episode_steps


def check_body(body, task: str = "Walker-v0") -> np.ndarray:
    """A body matrix, or a name (biped, worm, triped, block) or body string, as a valid int64
    matrix that fits the task's start area (EvoGym refuses one that overlaps the terrain)."""
    if body is None:
        raise InvalidBody("no body given: pass body=<5x5 material matrix> (or a name such as 'biped')")
    try:
        matrix = load_body(body) if isinstance(body, str) else validate_body(body, "body")
        check_start(load_world(check_task(task)), matrix, "body")
    except VoxtaiError as exc:
        raise InvalidBody(str(exc)) from None
    return matrix


def host(t: torch.Tensor) -> np.ndarray:
    """A float64 (or bool) numpy array that owns its data, for returning to the caller."""
    t = t.detach()
    return t.cpu().numpy().copy() if t.dtype == torch.bool else t.to("cpu", torch.float64).numpy().copy()


def check_batch_count(value, name: str) -> None:
    """A number of robots for one simulator batch: an integer (not a bool) from 1 to MAX_BATCH."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 1 <= value <= MAX_BATCH:
        raise gym.error.Error(f"{name} must be an integer from 1 to {MAX_BATCH:,} (one simulator batch), got {value!r}")


class TaskBatch:
    """`copies` of one body on `task`; `max_episode_steps` as TaskRun's (None: the task's)."""

    def __init__(self, task: str, body, copies: int, arch: str = "cpu", precision: str = "f64",
                 max_episode_steps: float | None = None):
        check_batch_count(copies, "num_envs")  # before a name or body per copy is made
        if max_episode_steps is not None and not max_episode_steps >= 1:
            raise gym.error.Error(f"max_episode_steps must be positive, got {max_episode_steps!r}")
        self.task = check_task(task)
        self.body = check_body(body, self.task)
        self.copies = int(copies)
        self.sim = BatchSim([self.body] * self.copies, names=[f"env {i}" for i in range(self.copies)],
                            arch=arch, precision=precision, task=self.task)
        self.run = TaskRun(self.sim, self.task, max_episode_steps)
        self.n_actions = self.sim.max_actuators
        n_obs = int(self.run.obs_size[0])  # EvoGym's size: every copy has the body's points
        self.action_space = gym.spaces.Box(ACTION_LOW, ACTION_HIGH, (self.n_actions,), np.float64)
        self.observation_space = gym.spaces.Box(-OBS_BOUND, OBS_BOUND, (n_obs,), np.float64)

    @property
    def device(self) -> torch.device:
        return self.sim.backend.device

    def actions(self, actions, shape: tuple[int, ...]) -> torch.Tensor:
        """`actions` of the given shape as a (copies, n_actions) tensor on the simulator's device."""
        try:
            a = torch.as_tensor(actions if torch.is_tensor(actions) else np.asarray(actions, dtype=np.float64))
        except (TypeError, ValueError) as exc:
            raise InvalidAction(f"actions must be an array of numbers ({exc})") from None
        if tuple(a.shape) != shape:
            raise InvalidAction(f"action has shape {tuple(a.shape)}, expected {shape}: one target length "
                                f"ratio in [{ACTION_LOW}, {ACTION_HIGH}] per actuator of the body")
        if a.dtype == torch.bool or a.is_complex():
            raise InvalidAction(f"actions must be real numbers, got dtype {a.dtype}")
        a = a.to(device=self.device, dtype=self.sim.backend.dtype).reshape(self.copies, self.n_actions)
        nan = torch.isnan(a).any(dim=1)
        if bool(nan.any()):
            envs = torch.nonzero(nan).flatten().tolist()
            where = "" if shape == (self.n_actions,) else f" of env(s) {envs[:8]}{' ...' if len(envs) > 8 else ''}"
            raise InvalidAction(f"NaN in the actions{where}; every action must be a number")
        return a.contiguous()


class OnTaskBatch:
    """What the single and the vector env read off their TaskBatch."""

    _batch: TaskBatch

    @property
    def body(self) -> np.ndarray:
        return self._batch.body.copy()

    @property
    def task(self) -> str:
        return self._batch.task
