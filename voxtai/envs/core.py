"""Copies of one body on one task in one BatchSim: what the single and the vector env share.

Input checks live here so that a bad body or bad actions end in one gymnasium-style error that
names the problem, before anything reaches torch or the Taichi kernel.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch

from voxtai.sim.body import load_body, validate_body
from voxtai.errors import VoxtaiError
from voxtai.sim.simulator import BatchSim

from voxtai.envs.tasks import OBS_BOUND, Task, get_task

ACTION_LOW, ACTION_HIGH = 0.6, 1.6  # EvoGym's action box; the simulator clips to it, as EvoGym does


class InvalidBody(VoxtaiError, gym.error.Error):
    """A body that EvoGym would reject, or that voxtai cannot simulate."""


class InvalidAction(VoxtaiError, gym.error.InvalidAction):
    """Actions of the wrong shape, not numbers, or NaN."""


class ResetNeeded(VoxtaiError, gym.error.ResetNeeded):
    """A step of an episode that has already ended."""


def check_body(body) -> np.ndarray:
    """A body matrix, or a name (biped, worm, triped, block) or body string, as a valid int64 matrix."""
    if body is None:
        raise InvalidBody("no body given: pass body=<5x5 material matrix> (or a name such as 'biped')")
    try:
        return load_body(body) if isinstance(body, str) else validate_body(body, "body")
    except VoxtaiError as exc:
        raise InvalidBody(str(exc)) from None


def host(t: torch.Tensor) -> np.ndarray:
    """A float64 (or bool) numpy array that owns its data, for returning to the caller."""
    t = t.detach()
    return t.cpu().numpy().copy() if t.dtype == torch.bool else t.to("cpu", torch.float64).numpy().copy()


class TaskBatch:
    def __init__(self, task: str, body, copies: int, arch: str = "cpu", precision: str = "f64"):
        if not isinstance(copies, (int, np.integer)) or copies < 1:
            raise gym.error.Error(f"num_envs must be a positive integer, got {copies!r}")
        self.task: Task = get_task(task)
        self.body = check_body(body)
        self.copies = int(copies)
        self.sim = BatchSim([self.body] * self.copies, names=[f"env {i}" for i in range(self.copies)],
                            arch=arch, precision=precision)
        self.n_actions = self.sim.max_actuators
        n_obs = self.task.observation_size(self.sim.meshes[0].n_points)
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

    def step(self, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One env step of every running copy; (reward, terminated) of each, copies of the state."""
        self.sim.step(actions)
        return self.sim.reward.clone(), self.sim.done.clone()

    def reset(self, mask: torch.Tensor | None = None) -> None:
        self.sim.reset(mask)

    def observe(self) -> torch.Tensor:
        return self.task.observation(self.sim)
