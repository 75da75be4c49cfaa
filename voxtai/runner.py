"""A study on disk: run directory, CSV logs, genomes, atomic checkpoints, bit-exact resume.

DIR/
  config.toml        the resolved configuration
  RUNNING|FINISHED   marker
  fitness.csv        rep, gen, best, mean, median of the population after selection (gen 0 = initial)
  genealogy.csv      every evaluated individual: rep, gen, id, parent, mutation, fitness,
                     parent_fitness, survived, body (rows joined by '/'), body_fitness (';'-joined)
  genomes/rep{R}_gen{G}.npz   best individual of repetition R after generation G (every save_every
                     generations and the last): genome, body(ies), fitness, id, controller
  final/rep{R}.npz   the final population: genomes, bodies (one per member; the run's bodies in
                     fixed runs), fitness, ages, ids
  checkpoint.pkl     population, RNG states and log sizes, written atomically every
                     checkpoint_every generations and at the end
A run killed at any point and resumed with --resume ends with files identical to an uninterrupted run.
"""

from __future__ import annotations

import csv
import pickle
import time
from dataclasses import asdict
from pathlib import Path
from typing import Callable

import numpy as np

from voxtai.body import body_to_string
from voxtai.config import RunConfig, from_dict, load_config, to_toml
from voxtai.errors import VoxtaiError
from voxtai.evolution import Evolution, Member, Repetition
from voxtai.files import atomic_write, npz_bytes

FITNESS_HEADER = ["rep", "gen", "best", "mean", "median"]
GENEALOGY_HEADER = ["rep", "gen", "id", "parent", "mutation", "fitness", "parent_fitness", "survived",
                    "body", "body_fitness"]
LOGS = ("fitness.csv", "genealogy.csv")


def _fmt(x: float) -> str:
    return repr(float(x))


def require_new_run_dir(out: Path) -> None:
    """A new run never writes into a directory that holds something already."""
    if out.exists() and any(out.iterdir()):
        raise VoxtaiError(f"{out}: directory exists and is not empty; use --resume to continue it "
                          f"or choose another --out")


class Run:
    """One run directory driven by an Evolution."""

    def __init__(self, out: Path, config: RunConfig):
        self.out = Path(out)
        self.config = config
        self.evolution = Evolution(config)

    # ---- opening ----
    @classmethod
    def create(cls, out: Path, config: RunConfig) -> "Run":
        out = Path(out)
        require_new_run_dir(out)
        out.mkdir(parents=True, exist_ok=True)
        atomic_write(out / "config.toml", to_toml(config).encode())
        run = cls(out, config)
        run._header_only()
        return run

    @classmethod
    def open(cls, out: Path) -> "Run":
        out = Path(out)
        if not (out / "config.toml").exists():
            raise VoxtaiError(f"{out}: not a voxtai run directory (no config.toml)")
        return cls(out, load_config(out / "config.toml"))

    @property
    def finished(self) -> bool:
        return (self.out / "FINISHED").exists()

    # ---- logging ----
    def _append(self, name: str, rows: list[list]) -> None:
        with open(self.out / name, "a", newline="") as f:
            csv.writer(f).writerows(rows)

    def _header_only(self) -> None:
        for name, header in zip(LOGS, (FITNESS_HEADER, GENEALOGY_HEADER)):
            atomic_write(self.out / name, (",".join(header) + "\n").encode())

    def _genealogy_rows(self, rep: Repetition, members: list[Member], survived: list[bool]) -> list[list]:
        return [[rep.index, m.born, m.id, m.parent, m.kind, _fmt(m.fitness), _fmt(m.parent_fitness), int(s),
                 body_to_string(m.body) if m.body is not None else "",
                 ";".join(_fmt(x) for x in m.body_fitness)] for m, s in zip(members, survived)]

    def _log_generation(self, generation: int, reps: list[Repetition]) -> None:
        rows = []
        for rep in reps:
            f = np.array([m.fitness for m in rep.members])
            rows.append([rep.index, generation, _fmt(f.max()), _fmt(f.mean()), _fmt(np.median(f))])
        self._append("fitness.csv", rows)
        last = generation == self.config.total_generations
        if generation % self.config.save_every == 0 or last:
            (self.out / "genomes").mkdir(exist_ok=True)
            for rep in reps:
                self._save_member(self.out / "genomes" / f"rep{rep.index:03d}_gen{generation:05d}.npz",
                                  rep.members[0], generation, rep.index)

    def _save_member(self, path: Path, m: Member, generation: int, rep: int) -> None:
        bodies = np.stack([m.body]) if m.body is not None else np.stack(self.evolution.fixed_bodies)
        atomic_write(path, npz_bytes(genome=m.genome.double().numpy(), bodies=bodies, fitness=m.fitness,
                                      body_fitness=np.array(m.body_fitness), id=m.id, generation=generation,
                                      rep=rep, controller=self.config.controller))

    # ---- checkpoints ----
    def _checkpoint(self, generation: int, reps: list[Repetition]) -> None:
        sizes = {name: (self.out / name).stat().st_size for name in LOGS}
        state = {"generation": generation, "config": asdict(self.config), "reps": [r.state() for r in reps],
                 "log_sizes": sizes}
        atomic_write(self.out / "checkpoint.pkl", pickle.dumps(state))

    def _restore(self) -> tuple[int, list[Repetition]]:
        path = self.out / "checkpoint.pkl"
        if not path.exists():  # killed before the first checkpoint: start the logs afresh
            self._header_only()
            return -1, []
        state = pickle.loads(path.read_bytes())
        if from_dict(state["config"], "checkpoint") != self.config:
            raise VoxtaiError(f"{self.out}: checkpoint was written under another configuration")
        for name, size in state["log_sizes"].items():  # drop rows written after the checkpoint
            with open(self.out / name, "r+b") as f:
                f.truncate(size)
        return state["generation"], [Repetition.from_state(s) for s in state["reps"]]

    # ---- the loop ----
    def run(self, progress: Callable[[dict], None] | None = None) -> None:
        if self.finished:
            return
        (self.out / "RUNNING").touch()
        cfg = self.config
        done, reps = self._restore()
        if done < 0:  # generation 0: random individuals
            indices = range(cfg.first_rep, cfg.first_rep + cfg.reps)
            reps = [Repetition.start(k, cfg.seed + k) for k in indices]
            batches = [self.evolution.initial(rep) for rep in reps]
            started = time.perf_counter()
            result = self.evolution.evaluate(batches)
            for rep, batch in zip(reps, batches):
                rep.members = sorted(batch, key=lambda m: -m.fitness)
            done = 0
            self._record(0, reps, batches, [[True] * len(b) for b in batches], result, started, progress)
        for generation in range(done + 1, cfg.total_generations + 1):
            started = time.perf_counter()
            batches = [self.evolution.ask(rep, generation) for rep in reps]
            result = self.evolution.evaluate(batches)
            survived = [self.evolution.tell(rep, batch) for rep, batch in zip(reps, batches)]
            self._record(generation, reps, batches, survived, result, started, progress)
        (self.out / "final").mkdir(exist_ok=True)
        for rep in reps:
            m = rep.members
            bodies = ([x.body for x in m] if self.evolution.evolves_bodies else self.evolution.fixed_bodies)
            atomic_write(self.out / "final" / f"rep{rep.index:03d}.npz", npz_bytes(
                genomes=np.stack([x.genome.double().numpy() for x in m]), bodies=np.stack(bodies),
                fitness=np.array([x.fitness for x in m]), ages=np.array([x.age for x in m]),
                ids=np.array([x.id for x in m]), controller=cfg.controller))
        (self.out / "FINISHED").touch()
        (self.out / "RUNNING").unlink(missing_ok=True)

    def _record(self, generation: int, reps: list[Repetition], batches: list[list[Member]],
                survived: list[list[bool]], result, started: float, progress) -> None:
        """Logs, saved genomes and (generation 0, every checkpoint_every and the last) a checkpoint
        for a generation whose survivors are selected."""
        rows = []
        for rep, batch, s in zip(reps, batches, survived):
            rows += self._genealogy_rows(rep, batch, s)
        self._append("genealogy.csv", rows)
        self._log_generation(generation, reps)
        cfg = self.config
        if generation % cfg.checkpoint_every == 0 or generation == cfg.total_generations:
            self._checkpoint(generation, reps)
        self._report(progress, generation, reps, result, time.perf_counter() - started)

    def _report(self, progress, generation, reps, result, seconds) -> None:
        if progress is None:
            return
        best = np.array([r.members[0].fitness for r in reps])
        progress({"generation": generation, "total": self.config.total_generations,
                  "best_mean": float(best.mean()), "best_max": float(best.max()),
                  "robot_steps_per_s": float(result.steps.clip(min=0).sum()) / max(seconds, 1e-9),
                  "seconds": seconds})
