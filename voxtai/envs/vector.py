"""`make_vec(task, body, num_envs)`: a gymnasium VectorEnv whose copies are one simulator batch.

Every step is one batched simulator call for all copies plus a few whole-batch tensor operations;
there is no Python loop over environments. Autoreset follows gymnasium 1.x (`autoreset_mode`):
  NEXT_STEP (default): a step after an episode ended resets that copy, ignores its action and
                       returns its first observation with reward 0 and both flags False;
  SAME_STEP:           the copy is reset within the ending step; its last observation is in
                       infos["final_obs"] (masked by infos["_final_obs"]), as SyncVectorEnv does;
  DISABLED:            reset(options={"reset_mask": mask}) restarts chosen copies; stepping an
                       ended copy raises ResetNeeded.
Truncation at max_episode_steps (the task's: 500 for Walker-v0) is TaskRun's per-copy count, and
a restart is TaskRun.reset(mask), so the copies keep their own steps, flags and task memory.
Arrays in and out are numpy, or torch tensors on the simulator's device with `as_torch=True`.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from voxtai.envs.core import OnTaskBatch, ResetNeeded, TaskBatch, host, reset_run


class VoxtaiVectorEnv(OnTaskBatch, VectorEnv):
    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, body=None, num_envs: int = 1, task: str = "Walker-v0", *,
                 max_episode_steps: int | None = None,
                 autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
                 as_torch: bool = False, arch: str = "cpu", precision: str = "f64"):
        try:
            self.autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise gym.error.Error(f"unknown autoreset_mode {autoreset_mode!r}; choose "
                                  f"{', '.join(m.value for m in AutoresetMode)}") from None
        self._batch = TaskBatch(task, body, num_envs, arch, precision, max_episode_steps)
        self._run = self._batch.run
        self.num_envs = self._batch.copies
        self.max_episode_steps = int(self._run.limit)
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        self.single_action_space = self._batch.action_space
        self.single_observation_space = self._batch.observation_space
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.as_torch = as_torch

    def _out(self, t: torch.Tensor):
        return t.clone() if self.as_torch else host(t)

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)  # the simulation is deterministic; seeds only reach np_random
        mask = None if options is None else options.get("reset_mask")
        if mask is not None:
            mask = np.asarray(mask.cpu() if torch.is_tensor(mask) else mask)
            if mask.dtype != np.bool_ or mask.shape != (self.num_envs,):
                raise gym.error.Error(f"options['reset_mask'] must be a bool array of shape ({self.num_envs},), "
                                      f"got {mask.dtype} {mask.shape}")
            mask = torch.from_numpy(mask).to(self._batch.device)
        first = seed[0] if isinstance(seed, (list, tuple)) else seed  # one stream for the copies' draws
        reset_run(self._run, mask, seed=first, draws=None if options is None else options.get("draws"))
        return self._out(self._run.observe()), {}

    def step(self, actions):
        a = self._batch.actions(actions, (self.num_envs, self._batch.n_actions))
        mode, run = self.autoreset_mode, self._run
        if mode == AutoresetMode.DISABLED and bool(run.ended.any()):
            envs = torch.nonzero(run.ended).flatten().tolist()
            raise ResetNeeded(f"env(s) {envs[:8]} ended; reset them with reset(options={{'reset_mask': mask}}) "
                              "or use autoreset_mode NEXT_STEP or SAME_STEP")
        # Copies that ended last step are halted: TaskRun gives them reward 0 and no flags.
        restart = run.ended.clone() if mode == AutoresetMode.NEXT_STEP else None
        reward, terminated, truncated = run.step(a)
        infos: dict[str, Any] = {}
        if restart is not None and bool(restart.any()):
            run.reset(restart)
        ended = terminated | truncated
        if mode == AutoresetMode.SAME_STEP and bool(ended.any()):
            infos = self._final_infos(ended)
            run.reset(ended)
        obs = run.observe()
        return self._out(obs), self._out(reward), self._out(terminated), self._out(truncated), infos

    def _final_infos(self, ended: torch.Tensor) -> dict[str, Any]:
        """SyncVectorEnv's layout: an object array of the ended copies' last observations."""
        mask = host(ended)
        final = np.full(self.num_envs, None, dtype=object)
        last = self._out(self._run.observe()[ended])
        final[np.flatnonzero(mask)] = list(last)
        return {"final_obs": final, "_final_obs": mask, "final_info": {}, "_final_info": mask.copy()}


def make_vec(task: str = "Walker-v0", body=None, num_envs: int = 1, **kwargs) -> VoxtaiVectorEnv:
    """`num_envs` copies of `body` on `task` in one simulator batch (see VoxtaiVectorEnv)."""
    return VoxtaiVectorEnv(body=body, num_envs=num_envs, task=task, **kwargs)
