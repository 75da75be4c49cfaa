"""A finished study as a small, data-only copy that `voxtai plot` reads back: what a repository or a
paper's supplement keeps of it.

Kept per run: config.toml, fitness.csv, genealogy.csv packed (genealogy.csv.xz, for Fig. 10)
and the final champions' genomes (genomes/rep*_gen<last>.npz, for Fig. 4 and re-evaluation);
of the study: transfer/transfer.csv, its figures/ folders, report.md/.csv and claims.md/.csv (a
task panel's per task, in <task>/) and a panel's panel.md/.csv; references.toml naming runs that
the figures read from where they are committed (--reference). Never checkpoints, logs of
unfinished runs, or intermediate genomes.
"""

from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path

from voxtai.analysis.results import REFERENCES
from voxtai.errors import VoxtaiError
from voxtai.files import atomic_write, check_output_dir, pack_log, packed_log
from voxtai.experiments.transfer import saved_generations

REPORT_FILES = ("report.md", "report.csv", "claims.md", "claims.csv", "panel.md", "panel.csv")


def publish(study: Path, out: Path, unfinished: bool = False, generations: tuple[int, ...] = (),
            references: tuple[Path, ...] = ()) -> list[Path]:
    """Copy the kept files of `study` into `out` (a new or empty directory); returns them.

    `references`: runs committed elsewhere that the study's figures include (a task
    panel's Walker-v0, from the reproduction study), named in out/references.toml by their paths
    relative to `out`, so that `voxtai plot out` reads them where they lie.

    `unfinished`: a study still under way gives what it has done so far, in the form `voxtai
    study` continues from once copied back to the study's own path (its transfer slices name
    their runs by that path): the finished runs with their FINISHED marker, the logs of the
    unfinished ones (the study rebuilds their state from them and goes on from their last whole
    generation), their genomes at `generations` too (the transfer's sampled generations), and
    every finished transfer slice. This carries a study that outlives one machine's session, and
    never stands for its result."""
    study, out = Path(study), check_output_dir(out)
    runs = sorted(p.parent for p in study.rglob("config.toml"))
    if not runs:
        raise VoxtaiError(f"{study}: holds no run directories")
    done = [r for r in runs if (r / "FINISHED").exists()]
    if len(done) < len(runs) and not unfinished:
        pending = ", ".join(str(r.relative_to(study)) for r in runs if r not in done)
        raise VoxtaiError(f"{study}: run(s) {pending} have not finished; publish a complete study only "
                          f"(or --unfinished to carry what has finished)")
    if unfinished:  # every run that has logged a generation
        done = [r for r in runs if saved_generations(r)]
    if not done:
        raise VoxtaiError(f"{study}: no run has {'saved a generation' if unfinished else 'finished'} yet; "
                          f"nothing to carry")
    if out.exists() and any(out.iterdir()):
        raise VoxtaiError(f"{out}: exists and is not empty")
    for ref in map(Path, references):
        if not (ref / "config.toml").is_file() or not (ref / "fitness.csv").is_file():
            raise VoxtaiError(f"--reference {ref}: not a run directory (no config.toml and fitness.csv)")
    written = []

    def copy(src: Path, rel: Path) -> None:
        atomic_write(out / rel, src.read_bytes())
        written.append(out / rel)

    for run in done:
        rel = run.relative_to(study)
        finished = (run / "FINISHED").exists()
        # the fitness log before the genealogy: a run still writing then has every generation of one in the other
        for name in ("config.toml", "fitness.csv") + (("FINISHED",) if unfinished and finished else ()):
            copy(run / name, rel / name)
        if (run / "genealogy.csv").exists():
            packed = out / rel / "genealogy.csv.xz"
            atomic_write(packed, pack_log((run / "genealogy.csv").read_bytes()))
            written.append(packed)
        else:  # a study continued from a carried copy
            carried = packed_log(run / "genealogy.csv")
            copy(carried, rel / carried.name)
        saved = saved_generations(run)
        for g in sorted({saved[-1]} | (set(generations) & set(saved) if unfinished else set())):
            for genome in sorted((run / "genomes").glob(f"rep*_gen{g:05d}.npz")):
                copy(genome, rel / "genomes" / genome.name)
    for name in REPORT_FILES:
        for report in sorted(study.rglob(name)):
            copy(report, report.relative_to(study))
    table = study / "transfer" / "transfer.csv"
    if table.exists():
        atomic_write(out / "transfer" / "transfer.csv", _runs_named_within(table.read_bytes(), study))
        written.append(out / "transfer" / "transfer.csv")
    if unfinished:  # finished parts and slices of transfer tables (settings.json says what they hold)
        for f in sorted((study / "transfer").rglob("*")) if (study / "transfer").is_dir() else []:
            slices_done = f.name == "settings.json" and any(f.parent.glob("*.csv"))  # else it carries nothing
            if f.is_file() and (f.suffix == ".csv" or slices_done):
                copy(f, f.relative_to(study))
    for folder in sorted(f for f in study.rglob("figures") if f.is_dir()):
        for figure in sorted(f for f in folder.iterdir() if f.is_file()):
            copy(figure, figure.relative_to(study))
    if references:
        named = ", ".join(json.dumps(Path(os.path.relpath(Path(r).resolve(), out.resolve())).as_posix())
                          for r in references)
        listing = ("# Runs this study's figures read from where they are committed (paths relative to this "
                   f"folder)\nruns = [{named}]\n")
        atomic_write(out / REFERENCES, listing.encode())
        written.append(out / REFERENCES)
    return written


def _runs_named_within(table: bytes, study: Path) -> bytes:
    """A transfer table whose `run` column names each run by its place in the study (coopt-modular),
    not by the machine's path to it; the analyses match runs by trailing path components."""
    rows = list(csv.reader(io.StringIO(table.decode(), newline="")))
    column = rows[0].index("run")
    root = study.resolve()
    for row in rows[1:]:
        run = Path(row[column]).resolve()
        if run.is_relative_to(root):
            row[column] = run.relative_to(root).as_posix()
    buf = io.StringIO(newline="")
    csv.writer(buf).writerows(rows)
    return buf.getvalue().encode()


def size_mb(paths: list[Path]) -> float:
    return sum(p.stat().st_size for p in paths) / 1e6

