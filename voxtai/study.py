"""A whole study in one command: co-optimisation for both controllers, fixed and joint runs,
a transfer study, the figures and the statistics report (`voxtai study --config FILE`).

Study file (TOML): `controllers = [...]`, then sections [coopt], [fixed], [joint] holding run
settings (keys of RunConfig; [fixed] runs one study per body in `bodies`, [joint] one study on
all of them) and [transfer] with distances, neighbours, generations (co-opt generations to sample;
default the last) and seed. A missing section is skipped. Re-running continues unfinished runs
and skips finished ones, so an interrupted study resumes where it stopped.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from voxtai.config import RunConfig, from_dict
from voxtai.errors import VoxtaiError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

SECTIONS = ("controllers", "coopt", "fixed", "joint", "transfer")
TRANSFER_KEYS = {"distances": [1, 2, 3, 4, 5], "neighbours": 20, "generations": [], "seed": 0}


@dataclass
class StudyPlan:
    runs: list[tuple[str, RunConfig]]  # (directory name, config)
    transfer: dict | None = None
    controllers: list[str] = field(default_factory=list)


def load_study(path: Path) -> StudyPlan:
    path = Path(path)
    if not path.exists():
        raise VoxtaiError(f"{path}: no such study file")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise VoxtaiError(f"{path}: not valid TOML ({exc})") from None
    unknown = sorted(set(data) - set(SECTIONS))
    if unknown:
        raise VoxtaiError(f"{path}: unknown key(s) {', '.join(unknown)}; known: {', '.join(SECTIONS)}")
    controllers = data.get("controllers", ["modular", "global"])
    if not controllers or any(c not in ("modular", "global") for c in controllers):
        raise VoxtaiError(f"{path}: controllers = {controllers!r}: choose from modular, global")
    runs: list[tuple[str, RunConfig]] = []
    for section in ("coopt", "fixed", "joint"):
        if section not in data:
            continue
        settings = dict(data[section])
        for c in controllers:
            if section == "coopt":
                runs.append((f"coopt-{c}", from_dict({**settings, "experiment": "coopt", "controller": c},
                                                    f"{path} [coopt]")))
            elif section == "fixed":
                bodies = settings.pop("bodies", ["biped", "worm", "triped", "block"])
                for b in bodies:
                    runs.append((f"fixed-{b}-{c}", from_dict(
                        {**settings, "experiment": "fixed", "controller": c, "bodies": [b]}, f"{path} [fixed]")))
                settings["bodies"] = bodies
            else:
                runs.append((f"joint-{c}", from_dict(
                    {"bodies": ["biped", "worm", "triped", "block"], **settings, "experiment": "fixed",
                     "controller": c}, f"{path} [joint]")))
    transfer = None
    if "transfer" in data:
        bad = sorted(set(data["transfer"]) - set(TRANSFER_KEYS))
        if bad:
            raise VoxtaiError(f"{path} [transfer]: unknown key(s) {', '.join(bad)}; known: {', '.join(TRANSFER_KEYS)}")
        transfer = {**TRANSFER_KEYS, **data["transfer"]}
        if any(not isinstance(d, int) or d < 1 for d in transfer["distances"]):
            raise VoxtaiError(f"{path} [transfer]: distances must be integers >= 1")
    return StudyPlan(runs, transfer, controllers)


def run_study(plan: StudyPlan, out: Path, evolve: Callable, announce: Callable[[str], None]) -> dict:
    """Run every study of the plan (evolve(Run) shows progress), then transfer, figures, report."""
    from voxtai.figures import all_figures
    from voxtai.results import find_runs, load_transfer
    from voxtai.runner import Run
    from voxtai.stats import report, write_report
    from voxtai.transfer import load_sources, transfer_study, write_rows

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for name, config in plan.runs:
        path = out / name
        if path.exists() and any(path.iterdir()):
            run = Run.open(path)
            if run.config != config:
                raise VoxtaiError(f"{path}: holds a run with another configuration; use another --out")
            if run.finished:
                announce(f"{name}: finished earlier, skipped")
                continue
        else:
            run = Run.create(path, config)
        evolve(run)
    table = out / "transfer" / "transfer.csv"
    if plan.transfer and not table.exists():
        t = plan.transfer
        sources = []
        for name, config in plan.runs:
            if config.experiment == "coopt":
                sources += load_sources(out / name, t["generations"] or None)
            elif len(config.bodies) == 1:
                sources += load_sources(out / name)
        announce(f"transfer: {len(sources)} sources x distances {t['distances']} x {t['neighbours']} neighbours")
        write_rows(table, transfer_study(sources, t["distances"], t["neighbours"], seed=t["seed"]))
    runs, tables = find_runs([out])
    rows = [r for tab in tables for r in load_transfer(tab)]
    figures = all_figures(runs, rows, out / "figures")
    md, csv_path = write_report(report(runs, rows), out)
    return {"figures": figures, "report": md, "report_csv": csv_path}
