"""Train stable-baselines3 PPO on voxtai's Walker-v0 vector env and plot the learning curve.

    pip install -e ".[rl]"
    python examples/ppo_walker.py                               # small default, a few minutes on 2 cores
    python examples/ppo_walker.py --timesteps 1000000 --num-envs 64

All copies of the body step in one simulator batch (voxtai.envs.make_vec); SB3 sees them through
voxtai.envs.sb3.SB3VecEnv. The figure compares PPO's mean episode return during training with a
uniformly random policy on the same env, and one episode per copy of the trained policy, with
sampled and with mean (deterministic) actions.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from rich.progress import Progress  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402
from stable_baselines3.common.vec_env import VecMonitor  # noqa: E402

import voxtai.envs as ve  # noqa: E402
from voxtai.envs.sb3 import SB3VecEnv  # noqa: E402


class Curve(BaseCallback):
    """Mean return of the episodes finished so far (SB3's last 100) after each rollout, with a bar."""

    def __init__(self, progress: Progress, bar):
        super().__init__()
        self.progress, self.bar, self.points = progress, bar, []

    def _on_step(self) -> bool:
        self.progress.update(self.bar, completed=self.num_timesteps)
        return True

    def _on_rollout_end(self) -> None:
        if self.model.ep_info_buffer:
            self.points.append((self.num_timesteps, float(np.mean([e["r"] for e in self.model.ep_info_buffer]))))


def episode_returns(vec: ve.VoxtaiVectorEnv, act) -> np.ndarray:
    """Return of one full episode on every copy, actions from `act(obs)`."""
    obs, _ = vec.reset(seed=0)
    total = np.zeros(vec.num_envs)
    running = np.ones(vec.num_envs, dtype=bool)
    while running.any():
        obs, reward, terminated, truncated, _ = vec.step(act(obs))
        total += reward * running
        running &= ~(terminated | truncated)
    return total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--body", default="biped")
    parser.add_argument("--num-envs", type=int, default=16)
    parser.add_argument("--timesteps", type=int, default=100_000)
    parser.add_argument("--n-steps", type=int, default=256, help="PPO rollout length per env")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("docs/figures/ppo_walker.png"))
    args = parser.parse_args()
    torch.set_num_threads(1)  # small MLP and env tensors: intra-op threads only add waiting on 2 cores

    def vec_env(**kw):
        return ve.make_vec("Walker-v0", args.body, args.num_envs, **kw)

    rng = np.random.default_rng(args.seed)
    random_vec = vec_env()
    random_returns = episode_returns(random_vec, lambda obs: rng.uniform(0.6, 1.6, random_vec.action_space.shape))
    model = PPO("MlpPolicy", VecMonitor(SB3VecEnv(vec_env(autoreset_mode="SameStep"))), n_steps=args.n_steps,
                batch_size=256, n_epochs=5, learning_rate=3e-4, seed=args.seed, device="cpu")
    with Progress() as progress:
        curve = Curve(progress, progress.add_task("PPO on Walker-v0", total=args.timesteps))
        model.learn(args.timesteps, callback=curve)
    sampled = episode_returns(vec_env(), lambda obs: model.predict(obs, deterministic=False)[0])
    trained = episode_returns(vec_env(), lambda obs: model.predict(obs, deterministic=True)[0])

    steps, returns = np.array(curve.points).T if curve.points else (np.array([]), np.array([]))
    fig, ax = plt.subplots(figsize=(6, 3.6))
    ax.plot(steps, returns, label="PPO, mean return of the last 100 training episodes")
    ax.axhline(random_returns.mean(), color="grey", ls="--",
               label=f"random policy: {random_returns.mean():.3f} ± {random_returns.std():.3f}")
    ax.scatter([model.num_timesteps], [sampled.mean()], color="C2", zorder=3,
               label=f"PPO after {model.num_timesteps:,} steps, sampled actions: {sampled.mean():.3f}")
    ax.scatter([model.num_timesteps], [trained.mean()], color="C3", zorder=3,
               label=f"the same, mean actions (deterministic): {trained.mean():.3f}")
    ax.set(xlabel="environment steps", ylabel="episode return (Walker-v0)",
           title=f"PPO on voxtai Walker-v0, {args.body}, {args.num_envs} envs in one batch")
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=120)
    print(f"random policy {random_returns.mean():.3f} ± {random_returns.std():.3f} over {args.num_envs} episodes; "
          f"PPO after {model.num_timesteps} steps: sampled {sampled.mean():.3f} ± {sampled.std():.3f}, "
          f"deterministic {trained.mean():.3f}, "
          f"{f'last training mean {returns[-1]:.3f}' if len(returns) else 'no training episode finished'}; "
          f"figure {args.out}")


if __name__ == "__main__":
    main()
