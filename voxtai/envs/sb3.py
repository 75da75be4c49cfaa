"""stable-baselines3 on a voxtai vector env (needs the `rl` extra).

SB3 has its own VecEnv API rather than gymnasium's VectorEnv: it resets within the ending step,
hands back one info dict per environment, and expects the ended copies' last observation under
"terminal_observation" (for bootstrapping truncated episodes). `SB3VecEnv` adapts a
VoxtaiVectorEnv in SAME_STEP autoreset mode to it; the copies stay one simulator batch.

    vec = SB3VecEnv(make_vec("Walker-v0", "biped", 64, autoreset_mode="SameStep"))
    PPO("MlpPolicy", VecMonitor(vec)).learn(100_000)
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env import VecEnv

from voxtai.envs.vector import VoxtaiVectorEnv


class SB3VecEnv(VecEnv):
    def __init__(self, venv: VoxtaiVectorEnv):
        if venv.autoreset_mode != AutoresetMode.SAME_STEP or venv.as_torch:
            raise gym.error.Error("SB3VecEnv needs make_vec(..., autoreset_mode='SameStep') with numpy arrays")
        self.venv = venv
        self._actions: np.ndarray | None = None
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)

    def reset(self) -> np.ndarray:
        obs, _ = self.venv.reset(seed=self._seeds[0])  # SB3's seed(s) gives s, s+1, ...: one stream here
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        obs, reward, terminated, truncated, infos = self.venv.step(self._actions)
        dones = terminated | truncated
        # SB3's API is a list of per-environment dicts; only the ended copies get entries.
        per_env: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(dones):
            per_env[i]["terminal_observation"] = infos["final_obs"][i]
            per_env[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return obs, reward.astype(np.float32), dones, per_env

    def close(self) -> None:
        self.venv.close()

    # The copies share one simulator, so attributes and methods are the vector env's, per index.
    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self.venv, attr_name)] * len(self._get_indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result] * len(self._get_indices(indices))

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices=None) -> list[bool]:
        return [False] * len(self._get_indices(indices))
