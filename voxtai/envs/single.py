"""`gymnasium.make("voxtai/<task>", body=...)`: one robot on any of voxtai's tasks, EvoGym's spaces
and semantics.

Observation, reward and termination are EvoGym 2.0.0's for the task (voxtai.sim.tasks: goals,
falls, turning over, the instability penalty); the time limit comes from gymnasium's TimeLimit
wrapper that `make` adds with the task's max_episode_steps, as EvoGym's registration does. One
difference: after termination voxtai's simulator freezes the robot, so a further step without
reset raises ResetNeeded instead of moving on. A task that draws at reset (Catcher-v0's package,
BidirectionalWalker-v0's goals) draws from a generator that `reset(seed=...)` seeds; `options=
{"draws": [...]}` gives the draw instead (voxtai.sim.tasks.draws).
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym

from voxtai.envs.core import OnTaskBatch, ResetNeeded, TaskBatch, host, reset_run


class VoxtaiEnv(OnTaskBatch, gym.Env):
    metadata = {"render_modes": []}

    def __init__(self, body=None, task: str = "Walker-v0", arch: str = "cpu", precision: str = "f64"):
        self._batch = TaskBatch(task, body, 1, arch, precision, max_episode_steps=math.inf)
        self.action_space = self._batch.action_space
        self.observation_space = self._batch.observation_space

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)  # the simulation itself is deterministic, as EvoGym's
        reset_run(self._batch.run, seed=seed, draws=(options or {}).get("draws"))
        return host(self._batch.run.observe())[0], {}

    def step(self, action):
        run = self._batch.run
        if bool(run.terminated[0]):  # its limit is TimeLimit's, so TaskRun never truncates here
            raise ResetNeeded("the episode has terminated (goal, fall, turning over or instability); "
                              "call reset() before step()")
        reward, terminated, _ = run.step(self._batch.actions(action, (self._batch.n_actions,)))
        return host(run.observe())[0], float(reward[0]), bool(terminated[0]), False, {}
