"""voxtai as a gymnasium environment, a gymnasium vector env, and a batched ES evaluation.

    import gymnasium as gym, voxtai.envs
    env = gym.make("voxtai/Walker-v0", body="biped")          # or gym.make("voxtai.envs:voxtai/Walker-v0", ...)
    env = gym.make("voxtai/Carrier-v0", body="biped")         # any task of voxtai.sim.tasks
    vec = voxtai.envs.make_vec("Walker-v0", "biped", num_envs=64)
    fitness = voxtai.envs.evaluate(genomes, "biped", "modular", "Walker-v0")

Importing this module registers "voxtai/<task>" for every task in `voxtai.sim.tasks.TASKS`, with
the task's max_episode_steps: gymnasium 1.x no longer loads entry-point plugins, so registration
happens on import (the "module:id" form of gym.make imports it for you).
"""

import gymnasium as gym

from voxtai.envs.core import InvalidAction, InvalidBody, ResetNeeded, max_episode_steps
from voxtai.envs.es import evaluate, genome_size, initial_genomes
from voxtai.envs.single import VoxtaiEnv
from voxtai.envs.vector import VoxtaiVectorEnv, make_vec
from voxtai.sim.tasks import TASKS

NAMESPACE = "voxtai"


def register_envs() -> None:
    for task in TASKS:
        env_id = f"{NAMESPACE}/{task}"
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="voxtai.envs.single:VoxtaiEnv",
                         vector_entry_point="voxtai.envs.vector:VoxtaiVectorEnv",
                         max_episode_steps=max_episode_steps(task), kwargs={"task": task})


register_envs()

__all__ = ["InvalidAction", "InvalidBody", "ResetNeeded", "VoxtaiEnv", "VoxtaiVectorEnv", "evaluate",
           "genome_size", "initial_genomes", "make_vec", "max_episode_steps", "register_envs"]
