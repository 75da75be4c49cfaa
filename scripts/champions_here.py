"""Do a run's saved champions score on this machine what their run logged? Re-evaluates each one
on its own body (a transfer at distance 0) and compares the fitness bit for bit, grouped by the
generation the champion was born in (genealogy.csv), so that a run carried between machines shows
where it changed machine kind: episodes differ in their last bits from one CPU type to another.

    python scripts/champions_here.py results/study-repro/coopt-modular --generation 450 500 750
    python scripts/champions_here.py RUN --born-by 500   # split at the generation the machine changed

Prints, for champions born by --born-by and after it, how many reproduce their logged fitness."""

from __future__ import annotations

import argparse
import collections
import sys
from pathlib import Path

import numpy as np

from voxtai.experiments.transfer import load_sources, saved_generations, transfer_study
from voxtai.analysis.results import _csv_rows  # plain or packed, the header checked
from voxtai.files import packed_log


def birth_generations(run: Path) -> dict[tuple[int, int], int]:
    """(repetition, individual id) -> the generation it was born in."""
    log = run / "genealogy.csv"
    path = log if log.exists() else packed_log(log)  # a published run's is compressed
    born: dict[tuple[int, int], int] = {}
    for _, row in _csv_rows(path, ("rep", "gen", "id"), "genealogy log"):
        born.setdefault((int(row["rep"]), int(row["id"])), int(row["gen"]))
    return born


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--generation", type=int, nargs="+", help="saved generations (default: every one)")
    parser.add_argument("--born-by", type=int, default=None, help="split the champions at this birth generation")
    args = parser.parse_args()
    generations = args.generation or saved_generations(args.run)
    sources = load_sources(args.run, generations)
    rows = transfer_study(sources, [0], count=1, seed=0, shots=(0,))
    born = birth_generations(args.run)
    split = args.born_by if args.born_by is not None else max(generations)
    tally: dict[tuple[bool, bool], int] = collections.Counter()
    for src, row in zip(sources, rows):
        with np.load(src.run / "genomes" / f"rep{src.rep:03d}_gen{src.generation:05d}.npz") as saved:
            birth = born[(src.rep, int(saved["id"]))]
        tally[(birth <= split, row["f_zero"] == src.fitness)] += 1
    for early, label in ((True, f"born by generation {split}"), (False, f"born after generation {split}")):
        same, total = tally[(early, True)], tally[(early, True)] + tally[(early, False)]
        if total:
            print(f"{args.run}: champions {label}: {same} of {total} reproduce their logged fitness bit for bit")
    return 1 if any(n for (_, same), n in tally.items() if not same) else 0


if __name__ == "__main__":
    sys.exit(main())
