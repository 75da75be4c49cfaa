"""A whole study in one command: co-optimisation for both controllers, fixed and joint runs,
a transfer study, the figures and the statistics report (`voxtai study --config FILE`).

Study file (TOML): `controllers = [...]`, optionally `tasks = [...]` (every run once per task, in
`<task>/<run>`; a `task` key inside a section sets one task), then sections [coopt], [fixed], [joint] holding run
settings (keys of RunConfig; [fixed] runs one study per body in `bodies`, [joint] one study on
all of them) and [transfer] with distances, neighbours, generations (co-opt generations to sample;
default the last) and seed. A missing section is skipped. Re-running continues unfinished runs
and skips finished ones, so an interrupted study resumes where it stopped; a section whose
generations grew carries its runs on from where they ended.
"""

from __future__ import annotations

import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from voxtai.sim.body import NAMED_BODIES
from voxtai.evolve.config import RunConfig, from_dict, read_toml
from voxtai.control.controllers import KINDS
from voxtai.errors import VoxtaiError
from voxtai.runs.lock import DirectoryLock
from voxtai.sim.worlds import TASK_NAMES

SECTIONS = ("controllers", "tasks", "coopt", "fixed", "joint", "transfer")
TRANSFER_KEYS = {"distances": [1, 2, 3, 4, 5], "neighbours": 20, "generations": [], "seed": 0}


@dataclass
class StudyPlan:
    runs: list[tuple[str, RunConfig]]  # (directory name, config)
    transfer: dict | None = None
    controllers: list[str] = field(default_factory=list)


def load_study(path: Path) -> StudyPlan:
    path = Path(path)
    data = read_toml(path, "study")
    unknown = sorted(set(data) - set(SECTIONS))
    if unknown:
        raise VoxtaiError(f"{path}: unknown key(s) {', '.join(unknown)}; known: {', '.join(SECTIONS)}")
    for section in ("coopt", "fixed", "joint", "transfer"):
        if section in data and not isinstance(data[section], dict):
            raise VoxtaiError(f"{path}: {section} must be a section ([{section}]), not a value")
    controllers = _names(data, "controllers", KINDS, path) if "controllers" in data else list(KINDS)
    tasks = _names(data, "tasks", TASK_NAMES, path) if "tasks" in data else [None]
    runs: list[tuple[str, RunConfig]] = []
    for task, section in ((t, s) for t in tasks for s in ("coopt", "fixed", "joint")):
        if section not in data:
            continue
        settings = dict(data[section], **({"task": task} if task else {}))
        where = f"{task}/" if task else ""
        fixed_bodies = _fixed_bodies(settings.pop("bodies", list(NAMED_BODIES)), path) if section == "fixed" else []
        for c in controllers:
            if section == "coopt":
                runs.append((f"{where}coopt-{c}", from_dict({**settings, "experiment": "coopt", "controller": c},
                                                    f"{path} [coopt]")))
            elif section == "fixed":
                for b in fixed_bodies:
                    runs.append((f"{where}fixed-{b}-{c}", from_dict(
                        {**settings, "experiment": "fixed", "controller": c, "bodies": [b]}, f"{path} [fixed]")))
            else:
                runs.append((f"{where}joint-{c}", from_dict(
                    {"bodies": list(NAMED_BODIES), **settings, "experiment": "fixed", "controller": c},
                    f"{path} [joint]")))
    transfer = _transfer_settings(data["transfer"], path, runs) if "transfer" in data else None
    return StudyPlan(runs, transfer, controllers)


def _names(data: dict, key: str, known, path: Path) -> list[str]:
    """A study file's list of controller or task names: a non-empty list of known names, each once."""
    value = data[key]
    choices = ", ".join(known)
    if not isinstance(value, list) or not value:
        raise VoxtaiError(f"{path}: {key} = {value!r}: give a non-empty list of names from {choices}")
    unknown = [v for v in value if v not in known]
    if unknown:
        raise VoxtaiError(f"{path}: {key} = {value!r}: {unknown[0]!r} is not one of {choices}")
    _once(value, f"{path}: {key} = {value!r}")
    return value


def _fixed_bodies(value, path: Path) -> list[str]:
    """[fixed] bodies: one run per body, so a non-empty list of body names, files or strings, each once."""
    where = f"{path} [fixed]: bodies = {value!r}"
    if not isinstance(value, list) or not value or not all(isinstance(b, str) for b in value):
        raise VoxtaiError(f"{where}: give a non-empty list of body names, files or body strings")
    _once(value, where)
    return value


def _once(value: list, where: str) -> None:
    """Each entry once: two runs of one name would share one directory."""
    twice = [v for i, v in enumerate(value) if v in value[:i]]
    if twice:
        raise VoxtaiError(f"{where}: {twice[0]} is listed twice")


def _transfer_settings(section, path: Path, runs: list[tuple[str, RunConfig]]) -> dict:
    """The [transfer] section, every key checked now rather than after hours of evolution."""
    where = f"{path} [transfer]"
    bad = sorted(set(section) - set(TRANSFER_KEYS))
    if bad:
        raise VoxtaiError(f"{where}: unknown key(s) {', '.join(bad)}; known: {', '.join(TRANSFER_KEYS)}")
    t = {**TRANSFER_KEYS, **section}

    def whole(v, least):
        return isinstance(v, int) and not isinstance(v, bool) and v >= least

    if not isinstance(t["distances"], list) or not t["distances"] or not all(whole(d, 1) for d in t["distances"]):
        raise VoxtaiError(f"{where}: distances = {t['distances']!r}: a list of integers >= 1")
    if not whole(t["neighbours"], 1):
        raise VoxtaiError(f"{where}: neighbours = {t['neighbours']!r}: an integer >= 1")
    if not whole(t["seed"], 0):
        raise VoxtaiError(f"{where}: seed = {t['seed']!r}: an integer >= 0")
    if not isinstance(t["generations"], list) or not all(whole(g, 0) for g in t["generations"]):
        raise VoxtaiError(f"{where}: generations = {t['generations']!r}: a list of integers >= 0")
    for name, c in runs:
        if c.experiment != "coopt":
            continue
        unsaved = [g for g in t["generations"]
                   if g > c.total_generations or (g % c.save_every and g != c.total_generations)]
        if unsaved:
            raise VoxtaiError(f"{where}: generations {unsaved} are not saved by {name} (save_every = "
                              f"{c.save_every}, last generation {c.total_generations})")
    return t


def run_study(plan: StudyPlan, out: Path, options, launch_runs: Callable,
              announce: Callable[[str], None]) -> list[dict]:
    """Every evolution run of the plan as jobs (launch_runs(jobs) runs them, with progress),
    then the transfer study, the figures and the report: one of each for the whole study, or,
    when the study file names `tasks`, one per task in `<task>/` (results of different tasks are
    not comparable). One study process per directory. Returns what plot_results made, per group."""
    with DirectoryLock(Path(out)):
        announce(f"study: {len(plan.runs)} evolution runs{', then transfer' if plan.transfer else ''}, "
                 f"figures and report -> {out}/")
        return _run_study(plan, Path(out), options, launch_runs, announce)


def _run_study(plan: StudyPlan, out: Path, options, launch_runs: Callable, announce: Callable[[str], None]) -> list[dict]:
    from voxtai.experiments.launch import MANIFEST, carry_arithmetic, extend, jobs_of, read_manifest, split, write_manifest

    jobs = []
    for name, config in plan.runs:
        path = out / name
        if path.exists() and any(path.iterdir()):
            stored, existing = jobs_of(path)
            k = read_manifest(path)[1] if (path / MANIFEST).exists() else None
            if config.starts(stored) and stored != config:
                raise VoxtaiError(f"{path}: holds {stored.generations} generations, the study file asks for "
                                  f"{config.generations}; a run is continued to more generations, never cut")
            if not stored.starts(config) or k != options.reps_per_job:
                raise VoxtaiError(f"{path}: holds a run with another configuration or grouping; use another --out")
            existing = carry_arithmetic(existing, options.new_arithmetic)
            if stored != config:
                existing = extend(path, config.generations, options.new_arithmetic)
                announce(f"{name}: carried from {stored.generations} to {config.generations} generations")
        else:
            if options.reps_per_job is not None:
                write_manifest(path, config, options.reps_per_job)
            existing = split(config, path, options.reps_per_job)
        unfinished = [t for t in existing if not (Path(t.out) / "FINISHED").exists()]
        if not unfinished:
            announce(f"{name}: finished earlier, skipped")
        jobs += unfinished
    if jobs:
        launch_runs(jobs)
    groups: dict[str, list[tuple[str, RunConfig]]] = {}
    for name, config in plan.runs:
        groups.setdefault(name.rpartition("/")[0], []).append((name, config))
    made = [_finish(plan.transfer, runs, out, out / prefix, options, announce) for prefix, runs in groups.items()]
    if len(groups) > 1:  # a task panel: the tasks' answers side by side
        from voxtai.analysis.results import find_runs

        runs = find_runs([out / prefix for prefix in groups])[0]
        made.append(plot_panel(runs, [prefix for prefix in groups], out / "figures", out))
    return made


def _finish(transfer: dict | None, runs: list[tuple[str, RunConfig]], out: Path, where: Path, options,
            announce: Callable[[str], None]) -> dict:
    """The transfer study, the figures and the report of one group of runs, in `where`. A table made
    for other sources or settings (a run carried to more generations, other generations sampled,
    another seed) is made again, keeping the rows of every source it already holds with the same
    neighbours (transfer.kept_rows): the table a fresh study gives on the machine that made the
    earlier one, without evaluating those sources twice."""
    from voxtai.experiments.launch import launch, run_transfer_job, split_transfer
    from voxtai.experiments.transfer import merge_parts, write_rows

    table = where / "transfer" / "transfer.csv"
    previous = where / "transfer" / "previous.csv"  # the table being made again, until the new one is whole
    for path in (table, previous):
        _set_aside_if_unreadable(path, announce)
    t = transfer or {}
    coopt = [out / n for n, c in runs if c.experiment == "coopt"]
    fixed = [out / n for n, c in runs if c.experiment == "fixed" and len(c.bodies) == 1]
    groups = [([g for r in group for g in _run_dirs(r)], generations)
              for group, generations in ((coopt, t.get("generations") or None), (fixed, None))]
    if transfer and table.exists():
        held, kept, current = _held_rows(table, groups, t, out)
        if not current:
            announce(f"transfer: {table} was made for other sources or settings (a run carried to more "
                     f"generations, other generations sampled, another seed); making it again, keeping the "
                     f"rows of the {kept} sources it holds with the same neighbours")
            write_rows(previous, [r for rows in held.values() for r in rows])
            for name in ("coopt", "fixed"):
                shutil.rmtree(where / "transfer" / name, ignore_errors=True)
            table.unlink()
    if transfer and not table.exists():
        parts = []
        for (group_dirs, generations), name in zip(groups, ("coopt", "fixed")):
            if group_dirs:
                jobs = split_transfer(group_dirs, generations, t["distances"], t["neighbours"], (0, 1), t["seed"],
                                      where / "transfer" / name, options.reps_per_job, options.workers,
                                      previous if previous.exists() else None)
                announce(f"transfer ({name}): {len(jobs)} job(s) for {len(group_dirs)} run(s)")
                report = slice_announcer(f"transfer ({name})", announce)
                parts += launch(jobs, options, fn=run_transfer_job, monitor=_sources_monitor(report),
                                run_local=lambda job: run_transfer_job(job, progress=report))
        merge_parts([Path(p) for p in parts], table)
        previous.unlink(missing_ok=True)
    return plot_results([where], where / "figures", where)


def _set_aside_if_unreadable(path: Path, announce: Callable[[str], None]) -> None:
    """A transfer table that cannot be read back (damaged, cut, replaced) is moved to
    NAME.unreadable, saying so in one line, and the study makes it afresh."""
    from voxtai.experiments.transfer import rows_by_source

    if not path.exists():
        return
    try:
        rows_by_source(path)
    except VoxtaiError as exc:
        aside = path.with_name(path.name + ".unreadable")
        path.replace(aside)
        announce(f"transfer: {exc}; set aside as {aside}, the table is made afresh")


def _held_rows(table: Path, groups: list[tuple[list[Path], list[int] | None]], t: dict, out: Path):
    """A study's table read back: its rows by source, each run renamed to the path this study's
    jobs write for it (tables name runs by path, published ones relative to the study, and a copied
    study's by where it was: a run is matched by its trailing path; rows of runs no longer in the
    study dropped, kept_rows checks the rest); how many of the study's sources it holds as the study
    computes them now; and whether that is all it holds and all the study has."""
    from voxtai.experiments.transfer import kept_rows, load_sources, rows_by_source

    path_of = {Path(_within(d, out)).parts: str(d) for dirs, _ in groups for d in dirs}
    longest_first = sorted(path_of, key=len, reverse=True)
    written = rows_by_source(table)
    held = {}
    for (run, rep, generation), rows in written.items():
        parts = Path(run).parts  # a run is known by its place in the study, wherever the study was then
        name = next((n for n in longest_first if parts[-len(n):] == n), None)
        if name:
            held[(path_of[name], rep, generation)] = [{**r, "run": path_of[name]} for r in rows]
    planned = kept = 0
    for dirs, generations in groups:
        sources = [s for d in dirs for s in load_sources(d, generations)]
        planned += len(sources)
        kept += sum(kept_rows(held, src, i, t["distances"], t["neighbours"], (0, 1), t["seed"]) is not None
                    for i, src in enumerate(sources))
    return held, kept, kept == planned == len(written)


def _within(run: Path, out: Path) -> str:
    run = run if run.is_absolute() else out / run
    return run.resolve().relative_to(out.resolve()).as_posix() if run.resolve().is_relative_to(out.resolve()) \
        else run.as_posix()


def _sources_monitor(report: Callable[[float, int], None]) -> Callable[[list], None]:
    """A launcher monitor that reports the sources done over all transfer jobs when it changes."""
    from voxtai.experiments.launch import sources_done

    last = [-1]

    def monitor(jobs: list) -> None:
        done = sum(sources_done(j) for j in jobs)
        if done != last[0]:
            last[0] = done
            report(done, sum(j.last - j.first for j in jobs))

    return monitor


def slice_announcer(label: str, announce: Callable[[str], None]) -> Callable[[float, int], None]:
    """A transfer progress callback that announces every finished slice of sources, with the time
    left once one slice has been timed in this process (a long table is silent otherwise). The
    rate is the newer half of the reports': slices kept from an earlier table come at once, first."""
    timed: list[tuple[float, float]] = []

    def report(done: float, total: int) -> None:
        if done != int(done):
            return  # a batch inside a slice
        timed.append((time.monotonic(), done))
        left = ""
        if len(timed) > 1:
            (t0, d0), (t1, d1) = timed[min(len(timed) // 2, len(timed) - 2)], timed[-1]
            left = f", about {(total - done) * (t1 - t0) / max(d1 - d0, 1) / 60:.0f} min left"
        announce(f"{time.strftime('%H:%M:%S')} {label}: {int(done)}/{total} sources{left}")

    return report


def plot_results(paths: list[Path], figure_dir: Path, report_dir: Path) -> dict:
    """The figures and the statistics report from whichever runs and transfer tables `paths` hold;
    runs of several tasks (a task panel) each task's in `<task>/`, then the panel's summary, which
    also reads the runs a folder's references.toml names (publish --reference)."""
    runs, tables, references, tasks = _runs_with_references(paths)
    if len(tasks) <= 1:
        return _plot_group(runs + references, tables, figure_dir, report_dir)
    figures = []
    for task in sorted({r.config.task for r in runs}, key=TASK_NAMES.index):
        mine = [r for r in runs if r.config.task == task]
        homes = {r.path.parent for r in mine}
        figures += _plot_group(mine, [t for t in tables if any(t.is_relative_to(h) for h in homes)],
                               figure_dir / task, report_dir / task)["figures"]
    made = plot_panel(runs + references, tasks, figure_dir, report_dir)
    return {**made, "runs": runs + references, "tables": tables, "figures": figures + made["figures"]}


def _runs_with_references(paths: list[Path]) -> tuple[list, list[Path], list, list[str]]:
    """The runs and transfer tables under `paths`, the runs their references.toml names (in the
    panel only: their own figures are where they lie), and every task among them, EvoGym's order."""
    from voxtai.analysis.results import find_runs, referenced_runs

    runs, tables = find_runs(paths)
    references = referenced_runs(paths, runs)
    return runs, tables, references, sorted({r.config.task for r in runs + references}, key=TASK_NAMES.index)


def replot_published_panel(published: Path) -> list[Path]:
    """A published task panel's table and summary figure made again with the runs its
    references.toml names (publish --reference), so that the copy's panel.md and panel.csv are
    what `voxtai plot` of the copy makes, the referenced Walker-v0 rows included; [] where the
    copy holds one task only (no panel)."""
    runs, _, references, tasks = _runs_with_references([published])
    if len(tasks) <= 1:
        return []
    made = plot_panel(runs + references, tasks, published / "figures", published)
    return [made["report"], made["report_csv"], *made["figures"]]


def plot_panel(runs, tasks: list[str], figure_dir: Path, report_dir: Path) -> dict:
    """The task panel's table (panel.md|csv) and summary figure (panel_effects.png|pdf). Walker-v0,
    when its runs are longer than the panel's (the reproduction study's), is read at the panel's
    length: the same question at the same generation."""
    from voxtai.analysis.panel import body_share_rows, effects_figure, panel, write_panel

    tasks = sorted(tasks, key=TASK_NAMES.index)  # EvoGym's order, whichever order a study file lists them in
    ends = {t: min(r.best.shape[1] for r in runs if r.config.task == t) - 1 for t in tasks}
    others = [e for t, e in ends.items() if t != "Walker-v0"]
    last = {"Walker-v0": min(ends["Walker-v0"], max(others))} if "Walker-v0" in ends and others else {}
    rows = panel(runs, tasks, last)
    md, csv_path = write_panel(rows, body_share_rows(runs, tasks, last), report_dir)
    return {"figures": effects_figure(rows, figure_dir), "report": md, "report_csv": csv_path, "panel": rows}


def _plot_group(runs, tables: list[Path], figure_dir: Path, report_dir: Path) -> dict:
    from voxtai.analysis.claims import claims, write_claims
    from voxtai.analysis.figures import all_figures
    from voxtai.analysis.render import champion_strips
    from voxtai.analysis.results import load_transfer
    from voxtai.analysis.stats import report, write_report

    rows = [r for tab in tables for r in load_transfer(tab)]
    figures = all_figures(runs, rows, figure_dir)
    modular_coopt = [r.path for r in runs if r.group == "coopt" and r.config.controller == "modular"]
    figures += champion_strips(modular_coopt, figure_dir)
    md, csv_path = write_report(report(runs, rows), report_dir)
    claims_md, _ = write_claims(claims(runs, rows), report_dir)
    return {"runs": runs, "tables": tables, "figures": figures, "report": md, "report_csv": csv_path,
            "claims": claims_md}


def _run_dirs(path: Path) -> list[Path]:
    """The run directories of a study entry: itself, or its repetition groups."""
    if (path / "config.toml").exists():
        return [path]
    return sorted(p.parent for p in path.glob("*/config.toml"))
