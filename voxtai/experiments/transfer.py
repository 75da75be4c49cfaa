"""Transfer studies (paper 4.4, method spec §7.4): how a controller survives body mutations.

For every source (a run's best individual of a repetition at a saved generation), neighbours at
distance d are d successive body mutations of its body (the evolution operator, constraints
included), distinct from each other and from the source. Zero-shot: the unchanged controller on
the neighbour (F0). One-shot: one generation of controller-only evolution started from 16 copies
of the transferred controller; its best is F1 = max(F0, max_k F(theta + eps_k)) over the 16
mutants (the copies and the unmutated newcomer all score F0). Relative change (F - F_orig) / F_orig,
F_orig the controller's stored fitness on its own body; sources with F_orig <= 0 get no ratio.

All evaluations of a study go through as few simulator batches as memory allows.
"""

from __future__ import annotations

import csv
import io
import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from voxtai.sim.body import body_to_string
from voxtai.evolve.config import RunConfig, load_config
from voxtai.evolve.episodes import EpisodeConfig, Individual, evaluate
from voxtai.errors import VoxtaiError
from voxtai.files import atomic_write
from voxtai.evolve.mutation import mutate_body, mutate_controllers
from voxtai.runs.machine import ARITHMETIC

ONE_SHOT_CHILDREN = 16
MAX_BATCH = 4096  # robots per simulator batch (controller weights dominate memory)
MAX_TRIES = 200  # attempts per wanted neighbour before giving up on distinctness
MAX_DISTANCE = 1000  # body mutations per neighbour
MAX_NEIGHBOURS = 10_000  # per source and distance

CSV_HEADER = ["run", "rep", "generation", "controller", "source_body", "distance", "neighbour",
              "neighbour_body", "f_original", "f_zero", "f_one", "rel_zero", "rel_one", "arithmetic"]
SourceRows = dict[tuple[str, int, int], list[dict]]  # a table's rows by (run, repetition, generation)


@dataclass
class Source:
    run: Path
    config: RunConfig
    rep: int
    generation: int
    genome: torch.Tensor
    body: np.ndarray
    fitness: float


def saved_generations(run: Path) -> list[int]:
    return sorted({int(p.stem.split("_gen")[1]) for p in (run / "genomes").glob("rep*_gen*.npz")})


def load_sources(run: Path, generations: list[int] | None = None) -> list[Source]:
    """Best individuals of every repetition of `run` at `generations` (default: the last saved)."""
    run = Path(run)
    if not (run / "config.toml").exists() or not (run / "genomes").is_dir():
        raise VoxtaiError(f"{run}: not a voxtai run directory (no config.toml and genomes/)")
    config = load_config(run / "config.toml")
    if len(config.bodies) > 1:
        raise VoxtaiError(f"{run}: a joint (multi-body) run has no single source body to mutate")
    saved = saved_generations(run)
    if not saved:
        raise VoxtaiError(f"{run}: no saved genomes yet")
    wanted = generations or [saved[-1]]
    missing = [g for g in wanted if g not in saved]
    if missing:
        raise VoxtaiError(f"{run}: generation(s) {missing} were not saved; saved: {saved}")
    sources = []
    for g in wanted:
        for path in sorted((run / "genomes").glob(f"rep*_gen{g:05d}.npz")):
            with np.load(path) as d:
                sources.append(Source(run, config, int(d["rep"]), g, torch.from_numpy(d["genome"]),
                                      d["bodies"][0].astype(np.int64), float(d["fitness"])))
    return sources


def neighbours(body: np.ndarray, distance: int, count: int, rng: np.random.Generator,
               variant: str = "code") -> list[np.ndarray]:
    """`count` distinct bodies, each `distance` successive mutations away from `body`."""
    if distance == 0:
        return [body.copy()]
    found: list[np.ndarray] = []
    seen = {body.tobytes()}
    tries = 0
    while len(found) < count and tries < MAX_TRIES * count:
        tries += 1
        b = body
        for _ in range(distance):
            b = mutate_body(b, rng, variant)
        if b.tobytes() not in seen:
            seen.add(b.tobytes())
            found.append(b)
    return found


@dataclass
class Trial:
    """One neighbour evaluation of a transfer study: source `source`'s controller on one neighbour."""

    source: int
    distance: int
    index: int
    body: np.ndarray
    mutants: torch.Generator | None  # draws the one-shot mutants; shared by one (source, distance)

    def genomes(self, src: Source) -> torch.Tensor:
        """(17, P): the transferred controller, then its 16 mutants. Drawn only when the trial's batch
        is built, so memory holds one batch of genomes, not the whole study's (8,000 trials of a
        20-repetition study were 7 GB). The trials sharing a generator are expanded in neighbour
        order, as the batches walk them, so each draws what it drew when all were made up front."""
        genome = src.genome.unsqueeze(0)
        if self.mutants is None:
            return genome
        return torch.cat([genome, mutate_controllers(genome.expand(ONE_SHOT_CHILDREN, -1), self.mutants,
                                                     src.config.controller_sigma)])


def _relative(f: float, f_orig: float) -> float:
    return (f - f_orig) / f_orig if f_orig > 0 else float("nan")


def _draw(src: Source, seed: int, index: int, distance: int, count: int, one_shot: bool):
    """The neighbours of source number `index` at `distance`, and the generator of their one-shot
    mutants (None without one-shot): everything random about a source is drawn from its index."""
    seq = np.random.SeedSequence([seed, index, distance])
    rng = np.random.default_rng(seq)
    trng = torch.Generator().manual_seed(int(seq.generate_state(1)[0])) if one_shot else None
    return neighbours(src.body, distance, count, rng, src.config.body_mutation), trng


def transfer_study(sources: list[Source], distances: list[int], count: int = 20, shots=(0, 1),
                   seed: int = 0, max_batch: int = MAX_BATCH, arch: str | None = None,
                   progress: Callable[[int, int], None] | None = None, first_index: int = 0) -> list[dict]:
    """Rows of the study (one per source, distance and neighbour). Source s draws its neighbours
    and mutants from seed (seed, first_index + s, d), so a slice of a study reproduces its rows."""
    if any(d < 0 for d in distances):
        raise VoxtaiError("distances must be 0 or more")
    one_shot = 1 in shots
    trials: list[Trial] = []
    for s, src in enumerate(sources):
        for d in distances:
            found, trng = _draw(src, seed, first_index + s, d, count, one_shot)
            trials += [Trial(s, d, k, nb, trng) for k, nb in enumerate(found)]
    # Group by the episode settings that must be shared inside one batch.
    def key(trial: Trial):
        c = sources[trial.source].config
        return (c.controller, c.fitness, c.episode_steps, c.int_volume_bug, c.precision, arch or c.arch, c.task)

    scores: dict[int, np.ndarray] = {}
    per_trial = (1 + ONE_SHOT_CHILDREN) if one_shot else 1
    groups: dict[tuple, list[int]] = {}
    for j, trial in enumerate(trials):
        groups.setdefault(key(trial), []).append(j)
    done = 0
    for (controller, fitness, steps, bug, precision, device, task), members in groups.items():
        config = EpisodeConfig(controller=controller, steps=steps, fitness=fitness, volume_bug=bug,
                               arch=device, precision=precision, task=task)  # each run's own task
        step = max(1, max_batch // per_trial)
        for start in range(0, len(members), step):
            chunk = members[start:start + step]
            individuals = [Individual([trials[j].body], g, f"neighbour {trials[j].index}")
                           for j in chunk for g in trials[j].genomes(sources[trials[j].source])]
            result = evaluate(individuals, config)
            for n, j in enumerate(chunk):
                scores[j] = result.fitness[n * per_trial:(n + 1) * per_trial]
            done += len(chunk)
            if progress:
                progress(done, len(trials))
    rows = []
    for j, trial in enumerate(trials):
        src = sources[trial.source]
        f = scores[j]
        f_zero = float(f[0])
        f_one = float(max(f_zero, f[1:].max())) if one_shot else float("nan")
        rows.append({
            "run": str(src.run), "rep": src.rep, "generation": src.generation,
            "controller": src.config.controller, "source_body": body_to_string(src.body),
            "distance": trial.distance, "neighbour": trial.index, "neighbour_body": body_to_string(trial.body),
            "f_original": src.fitness, "f_zero": f_zero if 0 in shots else float("nan"), "f_one": f_one,
            "rel_zero": _relative(f_zero, src.fitness) if 0 in shots else float("nan"),
            "rel_one": _relative(f_one, src.fitness) if one_shot else float("nan"),
            "arithmetic": ARITHMETIC,  # the evaluation's (runs/machine.py): tables of arithmetic 1 have no column
        })
    return rows


SLICE_SOURCES = 8  # sources per resumable slice of a table: a killed study loses minutes, not the table


def slice_dir(path: Path) -> Path:
    """Where the finished slices of the table `path` wait until it is complete."""
    return path.with_name(path.name + ".slices")


def transfer_table(sources: list[Source], distances: list[int], count: int, shots, seed: int, path: Path,
                   first_index: int = 0, arch: str | None = None,
                   progress: Callable[[float, int], None] | None = None, previous: SourceRows | None = None) -> None:
    """transfer_study's rows of `sources` written to `path`, resumably. Every SLICE_SOURCES sources
    go to their own file in `path`.slices/ as they finish, a rerun keeps the finished ones, and
    `path` is their concatenation: rows do not depend on the slicing (each source draws from its
    own index). A source whose rows `previous` (an earlier table's, rows_by_source) holds as
    kept_rows checks them is not evaluated again. `progress(sources done, sources)` as the slices'
    batches finish."""
    path = Path(path)
    if not sources:
        write_rows(path, [])
        return
    slices = slice_dir(path)
    settings = json.dumps({"sources": [[str(x.run), x.rep, x.generation] for x in sources], "first": first_index,
                           "distances": list(distances), "neighbours": count, "shots": list(shots), "seed": seed,
                           "arch": arch})
    marker = slices / "settings.json"
    if marker.exists() and marker.read_text() != settings:
        raise VoxtaiError(f"{slices}: slices of a transfer with other sources or settings; remove it or "
                          f"write elsewhere")
    atomic_write(marker, settings.encode())
    parts = []
    for a in range(0, len(sources), SLICE_SOURCES):
        b = min(a + SLICE_SOURCES, len(sources))
        part = slices / f"sources{first_index + a:05d}-{first_index + b:05d}.csv"
        if not part.exists():
            report = (lambda done, a=a: progress(a + done, len(sources))) if progress else None
            write_rows(part, _kept_or_computed(sources[a:b], first_index + a, distances, count, shots, seed, arch,
                                               previous or {}, report))
        parts.append(part)
    merge_parts(parts, path)
    shutil.rmtree(slices)


def _kept_or_computed(sources: list[Source], first_index: int, distances, count: int, shots, seed: int, arch,
                      previous: SourceRows, progress: Callable[[float], None] | None) -> list[dict]:
    """transfer_study's rows of `sources`: the kept rows of each source that has them, the others
    evaluated a run of consecutive sources at a time. `progress(sources done)`."""
    kept = [kept_rows(previous, src, first_index + i, distances, count, shots, seed) for i, src in enumerate(sources)]
    rows: list[dict] = []
    a = 0
    while a < len(sources):
        b = a + 1
        while b < len(sources) and (kept[b] is None) == (kept[a] is None):
            b += 1
        if kept[a] is not None:
            rows += [r for held in kept[a:b] for r in held]
        else:
            report = (lambda done, total, a=a, b=b: progress(a + (b - a) * done / total)) if progress else None
            rows += transfer_study(sources[a:b], distances, count, shots, seed, arch=arch, progress=report,
                                   first_index=first_index + a)
        a = b
    return rows


def rows_by_source(path: Path) -> SourceRows:
    """The rows of a transfer table by source, in table order, every value the text it was written
    as; one line naming the file when it is not a readable table (damaged, cut, another file)."""
    rows: SourceRows = {}
    try:
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            missing = [c for c in CSV_HEADER[:-1] if c not in (reader.fieldnames or [])]
            if missing:
                raise VoxtaiError(f"{path}: not a transfer table (no column(s) {', '.join(missing)})")
            for r in reader:
                rows.setdefault((r["run"], int(r["rep"]), int(r["generation"])), []).append(r)
    except (UnicodeDecodeError, csv.Error, ValueError, TypeError) as exc:
        raise VoxtaiError(f"{path}: not a readable transfer table ({type(exc).__name__}: {exc})") from None
    return rows


def kept_rows(previous: SourceRows, src: Source, index: int, distances, count: int, shots, seed: int) -> list[dict] | None:
    """`previous`'s rows of `src` when they are the rows transfer_study computes for it as source
    number `index` (a study that grew keeps the sources it had): the same source and stored
    fitness, the neighbours this seed and index draw at every distance, in order, and the same
    shots evaluated. None otherwise: another seed, index, distance list or neighbour count draws
    other neighbours. The fitness values are the earlier table's: the same bits as an evaluation
    now, in the same arithmetic (docs/guarantees.md); rows evaluated in another arithmetic than
    this voxtai's (a table without an `arithmetic` column: arithmetic 1) are never kept."""
    rows = previous.get((str(src.run), src.rep, src.generation))
    if rows is None or any(r.get("arithmetic") != str(ARITHMETIC) for r in rows):
        return None
    drawn = [(str(d), str(k), body_to_string(b)) for d in distances
             for k, b in enumerate(_draw(src, seed, index, d, count, one_shot=False)[0])]
    if [(r["distance"], r["neighbour"], r["neighbour_body"]) for r in rows] != drawn:
        return None
    if any(float(r["f_original"]) != src.fitness or (r["f_zero"] == "nan") != (0 not in shots)
           or (r["f_one"] == "nan") != (1 not in shots) for r in rows):
        return None
    return rows


def merge_parts(parts: list[Path], path: Path) -> None:
    """Concatenate part files (in order) into one table, atomically."""
    lines: list[str] = []
    for i, part in enumerate(parts):
        rows = Path(part).read_text().splitlines(keepends=True)
        lines += rows if i == 0 else rows[1:]
    atomic_write(path, "".join(lines).encode())


def write_rows(path: Path, rows: list[dict]) -> None:
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=CSV_HEADER)
    w.writeheader()
    for r in rows:
        w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    atomic_write(path, buf.getvalue().encode())


def summary(rows: list[dict]) -> dict[tuple[str, int], tuple[float, float, int]]:
    """Mean relative change (zero-shot, one-shot) and sample count per (controller, distance)."""
    out = {}
    for key in sorted({(r["controller"], r["distance"]) for r in rows}):
        sel = [r for r in rows if (r["controller"], r["distance"]) == key]
        z = np.array([r["rel_zero"] for r in sel], dtype=float)
        o = np.array([r["rel_one"] for r in sel], dtype=float)
        out[key] = (float(np.nanmean(z)) if np.isfinite(z).any() else float("nan"),
                    float(np.nanmean(o)) if np.isfinite(o).any() else float("nan"), len(sel))
    return out
