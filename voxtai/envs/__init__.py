"""voxtai as a gymnasium environment, a gymnasium vector env, and a batched ES evaluation.

    import gymnasium as gym, voxtai.envs
    env = gym.make("voxtai/Walker-v0", body="biped")          # or gym.make("voxtai.envs:voxtai/Walker-v0", ...)
    vec = voxtai.envs.make_vec("Walker-v0", "biped", num_envs=64)
    fitness = voxtai.envs.evaluate(genomes, "biped", "modular", "Walker-v0")

Importing this module registers "voxtai/<task>" for every task in `tasks.TASKS`: gymnasium 1.x no
longer loads entry-point plugins, so registration happens on import (the "module:id" form of
gym.make imports it for you).
"""

import gymnasium as gym

from voxtai.envs.core import InvalidAction, InvalidBody, ResetNeeded
from voxtai.envs.es import evaluate, genome_size, initial_genomes
from voxtai.envs.single import VoxtaiEnv
from voxtai.envs.tasks import TASKS
from voxtai.envs.vector import VoxtaiVectorEnv, make_vec

NAMESPACE = "voxtai"


def register_envs() -> None:
    for task in TASKS.values():
        env_id = f"{NAMESPACE}/{task.id}"
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="voxtai.envs.single:VoxtaiEnv",
                         vector_entry_point="voxtai.envs.vector:VoxtaiVectorEnv",
                         max_episode_steps=task.max_episode_steps, kwargs={"task": task.id})


register_envs()

__all__ = ["InvalidAction", "InvalidBody", "ResetNeeded", "VoxtaiEnv", "VoxtaiVectorEnv", "evaluate",
           "genome_size", "initial_genomes", "make_vec", "register_envs"]
