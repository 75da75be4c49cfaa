"""Reading finished (or running) studies back: run directories and transfer tables, grouped as
the paper's figures need them."""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from voxtai.config import RunConfig, load_config
from voxtai.errors import VoxtaiError


@dataclass
class RunData:
    path: Path
    config: RunConfig
    best: np.ndarray  # (R, G+1) best fitness per repetition and generation
    genealogy: list[dict]  # rows of genealogy.csv

    @property
    def group(self) -> str:
        """coopt | fixed:<body> | joint"""
        c = self.config
        if c.experiment == "coopt":
            return "coopt"
        return f"fixed:{c.bodies[0]}" if len(c.bodies) == 1 else "joint"


def load_run(path: Path) -> RunData:
    path = Path(path)
    if not (path / "config.toml").exists() or not (path / "fitness.csv").exists():
        raise VoxtaiError(f"{path}: not a voxtai run directory (no config.toml and fitness.csv)")
    config = load_config(path / "config.toml")
    with open(path / "fitness.csv") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise VoxtaiError(f"{path}: fitness.csv has no generations yet")
    reps = sorted({int(r["rep"]) for r in rows})
    gens = max(int(r["gen"]) for r in rows) + 1
    best = np.full((len(reps), gens), np.nan)
    index = {rep: i for i, rep in enumerate(reps)}
    for r in rows:
        best[index[int(r["rep"])], int(r["gen"])] = float(r["best"])
    complete = ~np.isnan(best).any(axis=0)  # a running study: keep the generations every rep has
    best = best[:, : int(np.argmin(complete)) if not complete.all() else gens]
    genealogy = []
    if (path / "genealogy.csv").exists():
        with open(path / "genealogy.csv") as f:
            genealogy = list(csv.DictReader(f))
    return RunData(path, config, best, genealogy)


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


def load_transfer(path: Path) -> list[dict]:
    with open(path) as f:
        rows = list(csv.DictReader(f))
    numeric = ("rep", "generation", "distance", "neighbour")
    for r in rows:
        for k in numeric:
            r[k] = int(r[k])
        for k in ("f_original", "f_zero", "f_one", "rel_zero", "rel_one"):
            r[k] = float(r[k])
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
