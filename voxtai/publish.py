"""A finished study as a small, data-only copy that `voxtai plot` reads back: what a repository or a
paper's supplement keeps of it.

Kept per run: config.toml, fitness.csv, genealogy.csv compressed (genealogy.csv.gz, for Fig. 10)
and the final champions' genomes (genomes/rep*_gen<last>.npz, for Fig. 4 and re-evaluation);
of the study: transfer/transfer.csv, figures/, report.md/.csv and claims.md/.csv. Never
checkpoints, logs of unfinished runs, or intermediate genomes.
"""

from __future__ import annotations

import gzip
from pathlib import Path

from voxtai.errors import VoxtaiError
from voxtai.files import atomic_write
from voxtai.experiments.transfer import saved_generations

STUDY_FILES = ("report.md", "report.csv", "claims.md", "claims.csv", "transfer/transfer.csv")


def publish(study: Path, out: Path) -> list[Path]:
    """Copy the kept files of `study` into `out` (a new or empty directory); returns them."""
    study, out = Path(study), Path(out)
    runs = sorted(p.parent for p in study.rglob("config.toml"))
    if not runs:
        raise VoxtaiError(f"{study}: holds no run directories")
    unfinished = [str(r.relative_to(study)) for r in runs if not (r / "FINISHED").exists()]
    if unfinished:
        raise VoxtaiError(f"{study}: run(s) {', '.join(unfinished)} have not finished; publish a complete study only")
    if out.exists() and any(out.iterdir()):
        raise VoxtaiError(f"{out}: exists and is not empty")
    written = []

    def copy(src: Path, rel: Path) -> None:
        atomic_write(out / rel, src.read_bytes())
        written.append(out / rel)

    for run in runs:
        rel = run.relative_to(study)
        for name in ("config.toml", "fitness.csv"):
            copy(run / name, rel / name)
        atomic_write(out / rel / "genealogy.csv.gz", gzip.compress((run / "genealogy.csv").read_bytes(), mtime=0))
        written.append(out / rel / "genealogy.csv.gz")
        last = saved_generations(run)[-1]
        for genome in sorted((run / "genomes").glob(f"rep*_gen{last:05d}.npz")):
            copy(genome, rel / "genomes" / genome.name)
    for name in STUDY_FILES:
        if (study / name).exists():
            copy(study / name, Path(name))
    if (study / "figures").is_dir():
        for figure in sorted((study / "figures").iterdir()):
            copy(figure, Path("figures") / figure.name)
    return written


def size_mb(paths: list[Path]) -> float:
    return sum(p.stat().st_size for p in paths) / 1e6

