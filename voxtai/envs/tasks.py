"""The EvoGym tasks that voxtai.envs serves: episode length and observation of each.

Rewards and terminations of Walker-v0 come from the simulator (kernels: COM-x change, +1 at the
goal, -3 and the end on instability); a task here adds what the gymnasium interface needs on top.
Only Walker-v0 exists while the simulator knows only its terrain; each later task is one more
entry in TASKS, and `voxtai.envs` registers every entry.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import gymnasium as gym
import torch

from voxtai.sim.simulator import BatchSim

OBS_BOUND = 100.0  # EvoGym's Box(-100, 100) for every observation entry


def walker_observation(sim: BatchSim) -> torch.Tensor:
    """(B, 2 + 2 n) Walker-v0 observation, sim units: COM velocity, then every point's position
    relative to the COM, all x then all y (EvoGym's get_vel_com_obs and get_relative_pos_obs).

    The batch holds copies of one body, so every row has the same n points and no padding."""
    n = sim.meshes[0].n_points
    pos, vel = sim.pos[:, :n], sim.vel[:, :n]
    relative = pos - pos.mean(dim=1, keepdim=True)
    return torch.cat([vel.mean(dim=1), relative.transpose(1, 2).reshape(sim.batch_size, 2 * n)], dim=1)


@dataclass(frozen=True)
class Task:
    id: str
    max_episode_steps: int
    observation: Callable[[BatchSim], torch.Tensor]
    observation_size: Callable[[int], int]  # from the robot's number of points


TASKS: dict[str, Task] = {
    "Walker-v0": Task("Walker-v0", 500, walker_observation, lambda n_points: 2 + 2 * n_points),
}


def get_task(task: str) -> Task:
    if task not in TASKS:
        raise gym.error.UnregisteredEnv(f"voxtai has no task {task!r}; known: {', '.join(TASKS)}")
    return TASKS[task]
