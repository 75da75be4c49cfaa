"""Reading finished (or running) studies back: run directories and transfer tables, grouped as
the paper's figures need them."""

from __future__ import annotations

import csv
import lzma
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from voxtai.evolve.config import RunConfig, load_config, read_toml
from voxtai.errors import VoxtaiError
from voxtai.files import PACKED_SUFFIXES, packed_log


@dataclass
class Genealogy:
    """The columns of genealogy.csv that the analyses read, one array each (row order kept)."""

    rep: np.ndarray  # int64
    gen: np.ndarray  # int64, the generation an individual was born in
    id: np.ndarray  # int64
    parent: np.ndarray  # int64, -1 for a random individual
    mutation: np.ndarray  # str: random | body | controller
    fitness: np.ndarray  # float64
    parent_fitness: np.ndarray  # float64

    def __len__(self) -> int:
        return len(self.id)


GENEALOGY_COLUMNS = {"rep": int, "gen": int, "id": int, "parent": int, "mutation": str, "fitness": float,
                     "parent_fitness": float}
FITNESS_COLUMNS = ("rep", "gen", "best")


@dataclass
class RunData:
    path: Path
    config: RunConfig
    best: np.ndarray  # (R, G+1) best fitness per repetition and generation
    genealogy: Genealogy | None  # None when the run has no genealogy file

    @property
    def group(self) -> str:
        """coopt | fixed:<body> | joint"""
        c = self.config
        if c.experiment == "coopt":
            return "coopt"
        return f"fixed:{c.bodies[0]}" if len(c.bodies) == 1 else "joint"


def _csv_rows(path: Path, required, what: str):
    """Rows of a CSV file (plain or .gz) as dicts, the header checked; one-line errors for bad files."""
    try:
        packer = PACKED_SUFFIXES.get(path.suffix)
        f = packer.open(path, "rt", newline="") if packer else open(path, newline="")
        with f:
            reader = csv.DictReader(f)
            missing = [c for c in required if c not in (reader.fieldnames or [])]
            if missing:
                raise VoxtaiError(f"{path}: not a {what} (no column(s) {', '.join(missing)})")
            for line, row in enumerate(reader, start=2):
                if None in row or None in row.values():
                    raise VoxtaiError(f"{path}: line {line} has {'more' if None in row else 'fewer'} fields "
                                      f"than the header (a cut or damaged file)")
                yield line, row
    except (OSError, EOFError, UnicodeDecodeError, csv.Error, lzma.LZMAError) as exc:
        raise VoxtaiError(f"{path}: cannot read the {what} ({type(exc).__name__}: {exc})") from None


def _parse(path: Path, line: int, key: str, value: str, kind):
    try:
        return kind(value)
    except ValueError:
        raise VoxtaiError(f"{path}: line {line}, {key} = {value!r} is not {'a number' if kind is float else 'an integer'}") from None


def load_genealogy(path: Path) -> Genealogy:
    columns: dict[str, list] = {k: [] for k in GENEALOGY_COLUMNS}
    for line, row in _csv_rows(path, GENEALOGY_COLUMNS, "genealogy log"):
        for key, kind in GENEALOGY_COLUMNS.items():
            columns[key].append(row[key] if kind is str else _parse(path, line, key, row[key], kind))
    return Genealogy(**{k: np.array(v, dtype=GENEALOGY_COLUMNS[k]) for k, v in columns.items()})


def load_run(path: Path) -> RunData:
    path = Path(path)
    if not (path / "config.toml").exists() or not (path / "fitness.csv").exists():
        raise VoxtaiError(f"{path}: not a voxtai run directory (no config.toml and fitness.csv)")
    config = load_config(path / "config.toml")
    table = path / "fitness.csv"
    rows = [(_parse(table, n, "rep", r["rep"], int), _parse(table, n, "gen", r["gen"], int),
             _parse(table, n, "best", r["best"], float)) for n, r in _csv_rows(table, FITNESS_COLUMNS, "fitness log")]
    if not rows:
        raise VoxtaiError(f"{path}: fitness.csv has no generations yet")
    reps = sorted({rep for rep, _, _ in rows})
    gens = max(g for _, g, _ in rows) + 1
    if min(g for _, g, _ in rows) < 0 or gens > config.total_generations + 1:
        raise VoxtaiError(f"{table}: generations outside 0..{config.total_generations}")
    best = np.full((len(reps), gens), np.nan)
    index = {rep: i for i, rep in enumerate(reps)}
    for rep, g, b in rows:
        best[index[rep], g] = b
    complete = ~np.isnan(best).any(axis=0)  # a running study: keep the generations every rep has
    best = best[:, : int(np.argmin(complete)) if not complete.all() else gens]
    logs = [p for p in (path / "genealogy.csv", packed_log(path / "genealogy.csv")) if p.exists()]
    return RunData(path, config, best, load_genealogy(logs[0]) if logs else None)


def find_runs(paths: list[Path]) -> tuple[list[RunData], list[Path]]:
    """Run directories and transfer CSVs under `paths` (a path may be a run, a CSV or a folder)."""
    runs, tables = [], []
    for p in map(Path, paths):
        if not p.exists():
            raise VoxtaiError(f"{p}: no such file or directory")
        if p.is_file() and p.suffix == ".csv":
            tables.append(p)
        elif (p / "config.toml").exists():
            runs.append(load_run(p))
        elif p.is_dir():
            for config in sorted(p.rglob("config.toml")):
                runs.append(load_run(config.parent))
            tables += sorted(p.rglob("transfer.csv"))
        else:
            raise VoxtaiError(f"{p}: neither a run directory, a transfer.csv nor a folder holding them")
    if not runs and not tables:
        raise VoxtaiError(f"no runs or transfer tables found under {', '.join(map(str, paths))}")
    return runs, tables


REFERENCES = "references.toml"  # a published study's runs that are committed elsewhere (voxtai publish --reference)


def referenced_runs(paths: list[Path], skip: list[RunData] = ()) -> list[RunData]:
    """The runs that the folders in `paths` name in their references.toml (paths relative to the
    folder), those in `skip` left out: a task panel's Walker-v0 rows from the reproduction study,
    read where that study is committed rather than copied."""
    seen = {r.path.resolve() for r in skip}
    found = []
    for folder in (Path(p) for p in paths):
        listing = folder / REFERENCES
        if not listing.is_file():
            continue
        named = read_toml(listing, "references").get("runs")
        if not isinstance(named, list) or not all(isinstance(n, str) for n in named):
            raise VoxtaiError(f"{listing}: runs must be a list of run directories (paths relative to {folder})")
        for name in named:
            run = (folder / name).resolve()
            if not (run / "config.toml").is_file():
                raise VoxtaiError(f"{listing}: {name}: no run directory there ({run})")
            if run not in seen:
                seen.add(run)
                found.append(load_run(run))
    return found


TRANSFER_INTS = ("rep", "generation", "distance", "neighbour")
TRANSFER_FLOATS = ("f_original", "f_zero", "f_one", "rel_zero", "rel_one")


def load_transfer(path: Path) -> list[dict]:
    """The rows of a transfer table, numbers parsed; an empty, cut or foreign file is refused."""
    path = Path(path)
    rows = []
    for line, r in _csv_rows(path, ("run", "controller", *TRANSFER_INTS, *TRANSFER_FLOATS), "transfer table"):
        for k in TRANSFER_INTS:
            r[k] = _parse(path, line, k, r[k], int)
        for k in TRANSFER_FLOATS:
            r[k] = _parse(path, line, k, r[k], float)
        rows.append(r)
    return rows


def by_controller(runs: list[RunData], group: str) -> dict[str, np.ndarray]:
    """Best-fitness curves of every repetition of `group`, pooled per controller (same length)."""
    out: dict[str, list[np.ndarray]] = {}
    for run in runs:
        if run.group == group:
            out.setdefault(run.config.controller, []).append(run.best)
    pooled = {}
    for controller, curves in out.items():
        length = min(c.shape[1] for c in curves)
        pooled[controller] = np.concatenate([c[:, :length] for c in curves])
    return pooled
