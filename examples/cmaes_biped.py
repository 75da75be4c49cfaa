"""Evolve a controller for the fixed biped with CMA-ES (the `cma` package) and with EvoTorch's
ask/tell PGPE, each generation one batched evaluation (voxtai.envs.evaluate), and plot the curves.

    pip install -e ".[rl]"
    python examples/cmaes_biped.py                              # small default, a few minutes on 2 cores
    python examples/cmaes_biped.py --generations 300 --popsize 64 --optimizer cma

The genome is the paper's controller (modular by default: 6,497 weights) and the fitness the
paper's (Eq. 1, 500-step episodes). With that many dimensions CMA-ES runs in its separable
(diagonal covariance) form; both optimisers start from the same PyTorch-initialised genome.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import cma  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from rich.progress import Progress  # noqa: E402

import voxtai.envs as ve  # noqa: E402


def run_cma(x0, fitness, args, step):
    es = cma.CMAEvolutionStrategy(x0, args.sigma, {"popsize": args.popsize, "CMA_diagonal": True,
                                                   "seed": args.seed + 1, "verbose": -9})
    for _ in range(args.generations):
        xs = es.ask()
        f = fitness(np.array(xs))
        es.tell(xs, (-f).tolist())  # cma minimises
        step(f)


def run_evotorch(x0, fitness, args, step):
    from evotorch.algorithms import functional

    torch.manual_seed(args.seed)
    # ClipUp's rule of thumb: top speed 1/15 of the search radius, learning rate half of that.
    radius = args.sigma * np.sqrt(len(x0))
    state = functional.pgpe(center_init=torch.as_tensor(x0), center_learning_rate=radius / 30,
                            stdev_learning_rate=0.1, objective_sense="max", stdev_init=args.sigma)
    for _ in range(args.generations):
        population = functional.pgpe_ask(state, popsize=args.popsize)
        f = fitness(population)
        state = functional.pgpe_tell(state, population, torch.as_tensor(f))
        step(f)


OPTIMISERS = {"cma": ("CMA-ES (cma, diagonal)", run_cma), "evotorch": ("EvoTorch PGPE (ask/tell)", run_evotorch)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--body", default="biped")
    parser.add_argument("--controller", default="modular", choices=["modular", "global"])
    parser.add_argument("--optimizer", nargs="+", default=list(OPTIMISERS), choices=list(OPTIMISERS))
    parser.add_argument("--popsize", type=int, default=16)
    parser.add_argument("--generations", type=int, default=25)
    parser.add_argument("--sigma", type=float, default=0.1)
    parser.add_argument("--steps", type=int, default=500, help="episode length")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("docs/figures/cmaes_biped.png"))
    args = parser.parse_args()
    torch.set_num_threads(1)  # the simulator's threads are Taichi's; small torch ops only wait on 2 cores

    x0 = ve.initial_genomes(args.controller, 1, seed=args.seed)[0]

    def fitness(genomes):
        return ve.evaluate(genomes, args.body, args.controller, "Walker-v0", steps=args.steps)

    start = float(fitness(x0[None])[0])
    curves = {}
    with Progress() as progress:
        for name in args.optimizer:
            label, run = OPTIMISERS[name]
            bar = progress.add_task(label, total=args.generations)
            best, mean = [], []

            def step(f, best=best, mean=mean, bar=bar):
                best.append(max(float(np.max(f)), best[-1] if best else -np.inf))
                mean.append(float(np.mean(f)))
                progress.update(bar, advance=1, description=f"{label}: best {best[-1]:.3f}")

            run(x0, fitness, args, step)
            curves[label] = (best, mean)

    fig, ax = plt.subplots(figsize=(6, 3.6))
    for i, (label, (best, mean)) in enumerate(curves.items()):
        gens = np.arange(1, len(best) + 1)
        ax.plot(gens, best, color=f"C{i}", label=f"{label}: best so far")
        ax.plot(gens, mean, color=f"C{i}", ls=":", label=f"{label}: population mean")
    ax.axhline(start, color="grey", ls="--", label=f"initial genome: {start:.3f}")
    ax.set(xlabel=f"generation ({args.popsize} episodes each, one batch)", ylabel="fitness (paper, Eq. 1)",
           title=f"{args.controller} controller on the fixed {args.body}, Walker-v0")
    ax.legend(fontsize=8)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=120)
    summary = "; ".join(f"{label}: best {b[-1]:.3f}, last mean {m[-1]:.3f}" for label, (b, m) in curves.items())
    print(f"initial genome {start:.3f}; after {args.generations} generations of {args.popsize}: {summary}; "
          f"figure {args.out}")


if __name__ == "__main__":
    main()
