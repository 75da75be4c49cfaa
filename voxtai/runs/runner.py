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
  checkpoint.npz     population, RNG states and log marks (data only, see checkpoint.py), written
                     atomically at generation 0, every checkpoint_every generations and at the end
  .lock              held by the one process that writes the directory (see lock.py)
  extended/gen{G}/   what a run that ended at generation G held and a longer run does not (its
                     final populations, a last genome off the save_every grid), kept when it is
                     carried to more generations
A run killed at any point and resumed with --resume ends with files identical to an uninterrupted
run. Resume checks the logs against the checkpoint: rows written after it are dropped; a log that is
missing, shorter or different from what the checkpoint recorded is refused, never padded. A run
carried to more generations (`extend`) ends with the logs, genomes and final populations of a run
that asked for them from the start. A run without a checkpoint (a published copy: config.toml,
fitness.csv, genealogy.csv.xz) is rebuilt from its logs (rebuild.py) before it continues.
"""

from __future__ import annotations

import contextlib
import csv
import shutil
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

import numpy as np

from voxtai.runs import checkpoint
from voxtai.sim.backend import use_backend
from voxtai.evolve.config import Extension, History, RunConfig, load_config_history, to_toml
from voxtai.errors import VoxtaiError
from voxtai.evolve.evolution import Evolution, Member, Repetition
from voxtai.files import atomic_write, npz_bytes
from voxtai.runs.lock import LOCK_NAME, DirectoryLock
from voxtai.runs.logs import FITNESS_HEADER, GENEALOGY_HEADER, LOGS, fitness_rows, genealogy_rows, genome_name
from voxtai.runs.machine import ARITHMETIC, ARITHMETICS, note_changes, same_machine, this_machine
from voxtai.runs.rebuild import rebuild

def require_new_run_dir(out: Path) -> None:
    """A new run never writes into a directory that holds something already (a lock file aside)."""
    if out.exists() and not out.is_dir():
        raise VoxtaiError(f"{out}: exists and is not a directory; choose another --out")
    if out.exists() and any(p.name != LOCK_NAME for p in out.iterdir()):
        raise VoxtaiError(f"{out}: directory exists and is not empty; use --resume to continue it "
                          f"or choose another --out")


def check_arithmetic(out: Path, history: History, accept_new: bool) -> None:
    """A run continues in the arithmetic it was computed in, or with `accept_new` (--new-arithmetic)
    in this voxtai's, from its next generation on (runs/machine.py)."""
    last = history.last_machine
    made = last.arithmetic if last else 1
    if made != ARITHMETIC and not accept_new:
        raise VoxtaiError(f"{out}: computed in arithmetic {made} ({ARITHMETICS.get(made, 'unknown')}); this voxtai "
                          f"computes arithmetic {ARITHMETIC}, so the run would go on on other bits than it began: "
                          f"pass --new-arithmetic to continue it so (config.toml records from which generation)")


class Run:
    """One run directory driven by an Evolution."""

    def __init__(self, out: Path, config: RunConfig, history: History | None = None):
        self.out = Path(out)
        self.config = config
        self.history = history or History()
        self.evolution = self._evolution(config)  # loads and checks the fixed bodies
        self.lock = DirectoryLock(self.out)
        self._resume_point: tuple[int, list[Repetition]] | None = None  # set by start()
        self.new_arithmetic = False  # continue a run of another arithmetic in this one's (check_arithmetic)
        self.notes: list[str] = []  # what start() found worth saying (a machine that can change the bits)

    def _evolution(self, config: RunConfig) -> Evolution:
        return Evolution(config, legacy_noise=lambda generation: self.history.arithmetic_at(generation) == 1)

    # ---- opening ----
    @classmethod
    def create(cls, out: Path, config: RunConfig) -> "Run":
        """A new run directory; everything that can be checked is checked before it is made, so a
        refused start leaves nothing behind. The new run holds the directory's lock."""
        out = Path(out)
        require_new_run_dir(out)
        use_backend(config.arch, config.precision)  # e.g. arch = "cuda" on a machine without a GPU
        run = cls(out, config, History(machines=[this_machine(0)]))
        existed = out.exists()
        run.lock.acquire()
        try:
            require_new_run_dir(out)  # again, now that no other writer can come between
            atomic_write(out / "config.toml", to_toml(config, run.history).encode())
            run._header_only()
        except BaseException:
            run._remove_partial_start(existed)
            raise
        return run

    def _remove_partial_start(self, keep_dir: bool) -> None:
        for name in ("config.toml", *LOGS):
            (self.out / name).unlink(missing_ok=True)
        self.lock.release()
        (self.out / LOCK_NAME).unlink(missing_ok=True)
        if not keep_dir:
            self.out.rmdir()

    @classmethod
    def open(cls, out: Path) -> "Run":
        out = Path(out)
        if not (out / "config.toml").exists():
            raise VoxtaiError(f"{out}: not a voxtai run directory (no config.toml)")
        return cls(out, *load_config_history(out / "config.toml"))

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

    def saves(self, generation: int) -> bool:
        """Whether the best genomes of `generation` are saved (every save_every and the last)."""
        return generation % self.config.save_every == 0 or generation == self.config.total_generations

    def _log_generation(self, generation: int, reps: list[Repetition]) -> None:
        self._append("fitness.csv", fitness_rows(generation, reps))
        if self.saves(generation):
            (self.out / "genomes").mkdir(exist_ok=True)
            for rep in reps:
                atomic_write(self.out / "genomes" / genome_name(rep.index, generation),
                             self.champion_bytes(rep, generation))

    def champion_bytes(self, rep: Repetition, generation: int) -> bytes:
        """The saved-genome file of a repetition's best individual after `generation`."""
        m = rep.members[0]
        bodies = np.stack([m.body]) if m.body is not None else np.stack(self.evolution.fixed_bodies)
        return npz_bytes(genome=m.genome.double().numpy(), bodies=bodies, fitness=m.fitness,
                         body_fitness=np.array(m.body_fitness), id=m.id, generation=generation,
                         rep=rep.index, controller=self.config.controller)

    # ---- carrying a run to more generations ----
    def extend(self, generations: int) -> bool:
        """Carry the run (finished or not) to `generations`, recorded in config.toml; the next
        `run` continues from its last checkpoint to the same files as a run that asked for that
        many from the start. Returns False when the run already has that length.

        Everything the continuation needs is checked first, changing nothing when it is refused:
        the arithmetic, and the state the run continues from (its checkpoint and the logs beside
        it, or for a run without one the rebuild from its logs). Only then are the new length,
        its [[extended]] record and the kept end written."""
        cfg = self.config
        if generations < cfg.generations:
            raise VoxtaiError(f"{self.out}: the run has {cfg.generations} generations; it can be continued to "
                              f"more, never cut to {generations}")
        if generations == cfg.generations:
            return False
        longer = cfg.replace(generations=generations)
        with self._disk_errors(), self.lock:
            stored, history = load_config_history(self.out / "config.toml")
            if stored != cfg or history != self.history:
                raise VoxtaiError(f"{self.out}: its config.toml changed while it was opened; run the command again")
            check_arithmetic(self.out, history, self.new_arithmetic)
            if self._resume_point is None:
                self._resume_point = self._restore()  # refused before anything changes
            self._keep_end()
            # FINISHED goes before the new length is written: a kill in between leaves a run that
            # simply ends again where it was
            (self.out / "FINISHED").unlink(missing_ok=True)
            when = datetime.now(timezone.utc).isoformat(timespec="seconds")
            history = History([*history.extensions, Extension(cfg.generations, generations, when)], history.machines)
            atomic_write(self.out / "config.toml", to_toml(longer, history).encode())
        self.config, self.history, self.evolution = longer, history, self._evolution(longer)
        self._tidy(self._resume_point[0])
        return True

    def _keep_end(self) -> None:
        """Copy what the run holds at its end and a longer run would not into extended/gen{G}/."""
        last = self.config.total_generations
        keep = self.out / "extended" / f"gen{last:05d}"
        ends = sorted((self.out / "final").glob("rep*.npz")) if (self.out / "final").is_dir() else []
        if last % self.config.save_every:
            ends += sorted((self.out / "genomes").glob(f"rep*_gen{last:05d}.npz"))
        for path in ends:
            atomic_write(keep / path.parent.name / path.name, path.read_bytes())

    def _tidy(self, generation: int) -> None:
        """Remove what an uninterrupted run would not hold after `generation` (before its end):
        genomes past it or off the save_every grid, final populations."""
        if generation == self.config.total_generations:
            return
        shutil.rmtree(self.out / "final", ignore_errors=True)
        for path in (self.out / "genomes").glob("rep*_gen*.npz") if (self.out / "genomes").is_dir() else []:
            g = int(path.stem.split("_gen")[1])
            if g > generation or g % self.config.save_every:
                path.unlink()

    # ---- checkpoints ----
    def _checkpoint(self, generation: int, reps: list[Repetition]) -> None:
        marks = {name: checkpoint.log_mark(self.out / name) for name in LOGS}
        checkpoint.save(self.out / checkpoint.NAME, generation, self.config, reps, marks)

    def _restore(self) -> tuple[int, list[Repetition]]:
        checkpoint.refuse_legacy(self.out)
        path = self.out / checkpoint.NAME
        if not path.exists():  # a published copy, or killed before the first checkpoint
            generation, reps = rebuild(self)
            if generation < 0:
                self._header_only()
                return -1, []
            self._checkpoint(generation, reps)
            self._tidy(generation)
            return generation, reps
        generation, reps, marks = checkpoint.load(path, self.config)
        self._check_logs(generation, marks)
        for name in LOGS:  # drop rows written after the checkpoint
            with open(self.out / name, "r+b") as f:
                f.truncate(marks[name]["size"])
        self._tidy(generation)
        return generation, reps

    def _check_logs(self, generation: int, marks: dict[str, dict]) -> None:
        """The logs and saved genomes must be those the checkpoint was written beside."""
        why = f"so the run cannot continue exactly from its checkpoint (generation {generation})"
        for name in LOGS:
            path = self.out / name
            if name not in marks:
                raise VoxtaiError(f"{self.out / checkpoint.NAME}: records nothing of {name}")
            want = marks[name]["size"]
            if not path.exists():
                raise VoxtaiError(f"{path}: missing, {why}")
            size = path.stat().st_size
            if size < want:
                raise VoxtaiError(f"{path}: {size} bytes, shorter than the {want} the checkpoint records "
                                  f"(cut, or the checkpoint is newer than the log), {why}")
            if checkpoint.log_mark(path, want) != marks[name]:
                raise VoxtaiError(f"{path}: differs from the log the checkpoint was written beside, {why}")
        with open(self.out / "fitness.csv", "rb") as f:
            rows = f.read(marks["fitness.csv"]["size"]).decode(errors="replace").splitlines()[1:]
        expected = (generation + 1) * self.config.reps
        last = rows[-1].split(",")[1] if rows else None
        if len(rows) != expected or last != str(generation):
            raise VoxtaiError(f"{self.out / 'fitness.csv'}: {len(rows)} rows up to the checkpoint, expected "
                              f"{expected} ending at generation {generation}, {why}")
        cfg = self.config
        for g in range(0, generation + 1, cfg.save_every):
            for k in range(cfg.first_rep, cfg.first_rep + cfg.reps):
                genome = self.out / "genomes" / f"rep{k:03d}_gen{g:05d}.npz"
                if not genome.exists():
                    raise VoxtaiError(f"{genome}: missing, {why}")

    # ---- the loop ----
    def start(self) -> None:
        """Take the directory's lock and load where the run stands (checkpoint and logs checked), so
        that every refusal comes before any progress is shown or any generation runs."""
        try:
            with self._disk_errors():
                self.lock.acquire()
                if not self.finished:
                    if self._resume_point is None:  # (an extension has restored it already)
                        check_arithmetic(self.out, self.history, self.new_arithmetic)
                        self._resume_point = self._restore()
                    self._record_machine(self._resume_point[0] + 1)
        except BaseException:
            self.lock.release()
            raise

    def _record_machine(self, from_generation: int) -> None:
        """Append this machine to config.toml as the one computing from `from_generation` on, unless
        the last record is of this machine (a resume where the run ran before records nothing, so
        its files stay those of an unbroken run), noting what can change the bits."""
        machine, last = this_machine(from_generation), self.history.last_machine
        if last is not None and same_machine(last, machine):
            return
        note = note_changes(self.out, last, machine)
        self.history = History(self.history.extensions, [*self.history.machines, machine])
        atomic_write(self.out / "config.toml", to_toml(self.config, self.history).encode())
        self.notes = [note] if note else []

    def run(self, progress: Callable[[dict], None] | None = None) -> None:
        """Evolve to the last generation, holding the directory's lock throughout."""
        try:
            self.start()
            if not self.finished:
                with self._disk_errors():
                    self._run(progress)
        finally:
            self._resume_point = None
            self.lock.release()

    @contextlib.contextmanager
    def _disk_errors(self):
        """A full or read-only disk, or a vanished directory, as one line saying how to go on."""
        try:
            yield
        except OSError as exc:
            where = exc.filename or self.out
            raise VoxtaiError(f"{where}: cannot write ({exc.strerror or exc}); the run keeps its last "
                              f"checkpoint: make room and continue with --resume --out {self.out}") from None

    def _run(self, progress) -> None:
        (self.out / "RUNNING").touch()
        cfg = self.config
        done, reps = self._resume_point
        if done < 0:
            reps = self.new_repetitions()
        for generation in range(done + 1, cfg.total_generations + 1):
            started = time.perf_counter()
            batches, survived, result = self.evolution.generation(reps, generation)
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

    def new_repetitions(self) -> list[Repetition]:
        cfg = self.config
        return [Repetition.start(k, cfg.seed + k) for k in range(cfg.first_rep, cfg.first_rep + cfg.reps)]

    def _record(self, generation: int, reps: list[Repetition], batches: list[list[Member]],
                survived: list[list[bool]], result, started: float, progress) -> None:
        """Logs, saved genomes and (generation 0, every checkpoint_every and the last) a checkpoint
        for a generation whose survivors are selected."""
        rows = []
        for rep, batch, s in zip(reps, batches, survived):
            rows += genealogy_rows(rep, batch, s)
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
