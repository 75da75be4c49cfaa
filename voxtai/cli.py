"""The `voxtai` command line (Typer).

Bad input ends in one line on stderr and exit code 1 (usage errors: Click's exit code 2); an
unexpected exception too, with a hint to rerun with --debug for its traceback; Ctrl-C says how to
continue and exits 130, and SIGTERM (kill, a batch system's time limit) the same with exit code 143.
"""

from __future__ import annotations

import functools
from collections import deque
import signal
import sys
import time
from pathlib import Path
from typing import List, Optional

import typer
from rich.console import Console
from rich.progress import Progress, TextColumn
from rich.table import Table
from rich.text import Text

from voxtai.errors import VoxtaiError
from voxtai.files import check_output_dir

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="Batched EvoGym simulation (all 32 EvoGym tasks: Walker-v0, fixed terrain, packages, beams, soft bridges, loose blocks) for co-optimising "
                       "soft-robot bodies and controllers. Start with `voxtai study --config configs/smoke.toml`.")
console = Console()
_debug = False  # --debug: let unexpected exceptions through with their traceback


@app.callback()
def _root(debug: bool = typer.Option(False, "--debug", help="show the traceback of an unexpected error")):
    global _debug
    _debug = debug


def _say_error(message: str) -> None:
    """One line on stderr, printed as plain text (no rich markup: brackets in it stay as they are)."""
    Console(stderr=True, soft_wrap=True).print(Text.assemble(("error: ", "bold red"), message), highlight=False)


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is so that it stops the way Ctrl-C does."""


def _terminate(signum, frame):
    raise Terminated


def one_line_errors(fn):
    """Every failure of a command as one line and exit code 1 instead of a traceback."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except (typer.Exit, typer.Abort):
            raise
        except VoxtaiError as exc:
            _say_error(str(exc))
        except KeyboardInterrupt as exc:
            terminated = isinstance(exc, Terminated)
            _say_error(f"{'terminated' if terminated else 'interrupted'}. A run keeps its last checkpoint: continue "
                       "it with the same command and --resume --out DIR (voxtai study: the same command again)")
            raise typer.Exit(143 if terminated else 130)
        except OSError as exc:
            where = f"{exc.filename}: " if exc.filename else ""
            _say_error(f"{where}{exc.strerror or exc}")
        except Exception as exc:
            if _debug:
                raise
            _say_error(f"unexpected {type(exc).__name__}: {exc} (rerun with voxtai --debug ... for the traceback)")
        raise typer.Exit(1)

    return wrapper


PrecisionOpt = typer.Option("f64", "--precision", help="f64 (faithful, default) or f32 (faster, drifts)")
ArchOpt = typer.Option("cpu", "--arch", help="cpu, cuda or vulkan (any Vulkan GPU, or Mesa's lavapipe on the CPU)")


@app.command()
@one_line_errors
def replay(
    cases: List[Path] = typer.Argument(..., help="case .npz files with 'body' and 'actions'"),
    out: Path = typer.Option(..., "--out", help="directory for <case name>.npz trajectories"),
    precision: str = PrecisionOpt,
    arch: str = ArchOpt,
    task: Optional[str] = typer.Option(None, "--task", help="task of cases without a 'task' field (default Walker-v0)"),
):
    """Replay recorded actions (one batch per task) and compare with EvoGym's recordings."""
    from voxtai.sim.replay import load_case, parity, replay as run_replay, save_trajectory

    check_output_dir(out)
    loaded = [load_case(c, task) for c in cases]
    names = [c.name for c in loaded]
    if len(set(names)) != len(names):
        raise VoxtaiError("two cases share a file name; their outputs would overwrite each other")
    with console.status(f"replaying {len(loaded)} case(s) on {arch}/{precision}"):
        trajectories = run_replay(loaded, arch=arch, precision=precision)
    table = Table(title=f"replay ({arch}, {precision})")
    for col in ("case", "task", "steps", "EvoGym steps", "short-horizon max err", "obs err", "horizon",
                "final COM x", "EvoGym range", "verdict"):
        table.add_column(col)
    for case, traj in zip(loaded, trajectories):
        save_trajectory(out / f"{case.name}.npz", traj)
        p = parity(case, traj)
        if p is None:
            table.add_row(case.name, case.task, str(traj.steps), "-", "-", "-", "-", f"{traj.final_com_x:.4f}",
                          "-", "-")
            continue
        verdict = ("short " + ("ok" if p.short_ok else "FAIL") + ", long " + ("ok" if p.long_ok else "miss"))
        table.add_row(case.name, case.task, str(p.steps), f"{p.reference_steps[0]}-{p.reference_steps[1]}",
                      f"{p.short_error:.2e}", f"{p.obs_error:.2e}", str(p.horizon), f"{p.final_com_x:.4f}",
                      f"[{p.com_range[0]:.3f}, {p.com_range[1]:.3f}]", verdict)
    console.print(table)
    console.print(f"trajectories written to {out}/")


@app.command()
@one_line_errors
def tasks(
    references: Optional[Path] = typer.Option(None, "--references", metavar="DIR",
                                              help="replay the EvoGym recordings in DIR (e.g. tests/data/tasks)"),
):
    """Every task: episode length, the bodies its world holds besides the robot, observation layout
    and size (n = robot points), and with --references the parity of its EvoGym recordings (cases
    passing short / long criterion)."""
    from voxtai.sim.tasks import TASKS
    from voxtai.sim.worlds import load_world

    passed: dict[str, list[tuple[bool, bool]]] = {}
    if references is not None:
        from voxtai.sim.replay import load_case, parity, replay as run_replay

        cases = [load_case(p) for p in sorted(references.glob("*.npz"))]
        if not cases:
            raise VoxtaiError(f"{references}: no .npz case files")
        with console.status(f"replaying {len(cases)} reference(s)"):
            for case, traj in zip(cases, run_replay(cases)):
                p = parity(case, traj)
                passed.setdefault(case.task, []).append((p.short_ok, p.long_ok))
    caption = None if references else "parity: add --references tests/data/tasks to replay the EvoGym recordings"
    table = Table(title="voxtai tasks (EvoGym 2.0.0)", caption=caption)
    for col in ("task", "steps", "bodies", "observation", "size", "parity short / long"):
        table.add_column(col)
    for name, task in TASKS.items():
        world = load_world(name)
        fixed = sum(task.term_widths(0, world.sight_dist).values())
        verdict = "-"
        if name in passed:
            v = passed[name]
            verdict = f"{sum(a for a, _ in v)}/{len(v)} / {sum(b for _, b in v)}/{len(v)}"
        bodies = ", ".join(b.name + (" (drawn)" if b.name in world.drawn else "") for b in world.bodies) or "-"
        table.add_row(name, str(world.max_episode_steps), bodies, " ".join(task.terms), f"{fixed} + 2n", verdict)
    console.print(table)


MAX_EVOGYM_BODIES = 1024  # bodies one EvoGym process steps one after another for its rate


@app.command()
@one_line_errors
def bench(
    batch: List[int] = typer.Option([64, 256, 1024, 4096], "--batch", help="batch sizes"),
    precision: List[str] = typer.Option(["f64", "f32"], "--precision"),
    arch: str = ArchOpt,
    steps: int = typer.Option(20, "--steps", help="env steps timed per measurement"),
    rounds: int = typer.Option(3, "--rounds", help="timing rounds; the table shows medians over rounds"),
    vs_evogym: Optional[str] = typer.Option(None, "--vs-evogym", metavar="PYTHON",
                                            help="a Python with evogym==2.0.0, run on the same bodies"),
    evogym_bodies: int = typer.Option(8, "--evogym-bodies", help="bodies EvoGym runs (same mix)"),
    evogym_steps: int = typer.Option(200, "--evogym-steps", help="EvoGym steps per body"),
    episodes: bool = typer.Option(False, "--episodes",
                                  help="full episodes with controllers, on --task (default batch 17 170 1700)"),
    controller: List[str] = typer.Option(["modular", "global"], "--controller", help="with --episodes"),
    task: str = typer.Option("Walker-v0", "--task", help="any task of `voxtai tasks`"),
):
    """Robot-steps/s (1 step = 30 substeps) on a mix of paper and random bodies.

    With --vs-evogym every round times EvoGym first and then each batch, and the ratio is the
    median of the rounds' ratios, so machine speed drifting between rounds does not enter it."""
    from statistics import median

    from voxtai.sim.backend import use_backend
    from voxtai.bench import run_bench

    if any(b < 1 for b in batch) or steps < 1 or rounds < 1:
        raise VoxtaiError("--batch, --steps and --rounds must be positive")
    from voxtai.sim.simulator import MAX_BATCH

    if max(batch) > MAX_BATCH:  # before a body is made
        raise VoxtaiError(f"--batch {max(batch):,} is over the simulator's limit of {MAX_BATCH:,} robots per batch")
    if not 1 <= evogym_bodies <= MAX_EVOGYM_BODIES or evogym_steps < 1:
        raise VoxtaiError(f"--evogym-bodies must be 1 to {MAX_EVOGYM_BODIES:,} and --evogym-steps positive")
    for p in precision:
        use_backend(arch, p)  # validates names and the device before any long run
    from voxtai.sim.worlds import check_task

    check_task(task)
    if episodes:
        given = [b for b in batch] if batch != [64, 256, 1024, 4096] else [17, 170, 1700]
        return _bench_episodes(given, controller, precision, arch, task)
    with Progress(console=console, transient=True) as progress:
        what = "rounds (EvoGym, then each batch)" if vs_evogym else "rounds"
        bar = progress.add_task(what, total=rounds * len(precision))
        results, evogym_rates = run_bench(batch, precision, arch, steps, rounds, vs_evogym, evogym_bodies,
                                          evogym_steps, on_round=lambda: progress.advance(bar), task=task)
    if evogym_rates:
        console.print(f"EvoGym 2.0.0, one process: median {median(evogym_rates):,.0f} robot-steps/s "
                      f"over {len(evogym_rates)} timings ({min(evogym_rates):,.0f}-{max(evogym_rates):,.0f})")
    table = Table(title=f"voxtai bench {task} ({arch}; medians of {rounds} rounds)")
    columns = ["batch", "precision", "robot-steps/s", "x EvoGym", "lowest x", "first call s", "peak MB"]
    for col in columns:
        table.add_column(col, justify="right")
    for r in results:
        ratio = f"{r.evogym_ratio:.1f}" if r.evogym_ratio is not None else "-"
        lowest = f"{r.evogym_ratio_min:.1f}" if r.evogym_ratio_min is not None else "-"
        table.add_row(str(r.batch), r.precision, f"{r.robot_steps_per_s:,.0f}", ratio, lowest,
                      f"{r.first_call_s:.2f}", f"{r.peak_memory_mb:,.0f}")
    console.print(table)


def _bench_episodes(batches: List[int], controllers: List[str], precisions: List[str], arch: str, task: str):
    from voxtai.bench import run_episodes_bench
    from voxtai.sim.worlds import load_world

    steps = 500 if task == "Walker-v0" else load_world(task).max_episode_steps
    table = Table(title=f"voxtai bench --episodes {task} ({arch}; {steps} steps, controller every 4th)")
    for col in ("batch", "controller", "precision", "robot-steps/s", "episode s", "bridge share"):
        table.add_column(col, justify="right")
    with Progress(console=console, transient=True) as progress:
        row = progress.add_task("episodes", total=len(batches) * len(controllers) * len(precisions))
        for p in precisions:
            for c in controllers:
                for b in batches:
                    r = run_episodes_bench(b, c, p, arch, task=task)
                    table.add_row(str(b), c, p, f"{r.robot_steps_per_s:,.0f}", f"{r.seconds:.1f}",
                                  f"{100 * r.bridge_share:.1f} %")
                    progress.advance(row)
    console.print(table)


@app.command()
@one_line_errors
def evaluate(
    body: List[str] = typer.Option(..., "--body", help="biped|worm|triped|block, a body string or file; repeat for joint"),
    controller: str = typer.Option(..., "--controller", help="modular or global"),
    genome: Optional[Path] = typer.Option(None, "--genome", help=".npy vector or .npz with 'genome'"),
    seed: int = typer.Option(0, "--seed", help="seed of a fresh controller when no genome is given"),
    fitness: str = typer.Option("paper", "--fitness", help="paper (Eq. 1) or code (Walker-v0 return)"),
    steps: Optional[int] = typer.Option(None, "--steps", help="Walker-v0's episode (default 500); other tasks run their own length"),
    task: str = typer.Option("Walker-v0", "--task", help="any of `voxtai tasks`"),
    precision: str = PrecisionOpt,
    arch: str = ArchOpt,
):
    """Evaluate one controller on one or more bodies (fitness = min over bodies; on tasks other
    than Walker-v0 the summed task reward)."""
    import torch

    from voxtai.sim.body import load_body
    from voxtai.control.controllers import init_genomes
    from voxtai.evolve.episodes import EpisodeConfig, Individual, evaluate as run_evaluate, task_architecture
    from voxtai.control.genomes import load_genome
    from voxtai.sim.mesh import VOXEL_SIZE
    from voxtai.sim.worlds import check_start, load_world

    _check_seed(seed)
    if task != "Walker-v0" and steps is not None:
        raise VoxtaiError(f"--steps is Walker-v0's episode length; {task} runs its own episodes")
    config = EpisodeConfig(controller=controller, steps=steps or 500, fitness=fitness, arch=arch,
                           precision=precision, task=task)
    bodies = [load_body(b) for b in body]
    world = load_world(task)
    for b, name in zip(bodies, body):
        check_start(world, b, f"--body {name}")
    network = task_architecture(controller, task)
    if genome is not None:
        vector = load_genome(genome, network)
    else:
        vector = init_genomes(network, 1, torch.Generator().manual_seed(seed))[0]
    result = run_evaluate([Individual(bodies, vector, "controller")], config)
    kind = fitness if task == "Walker-v0" else "summed reward"
    table = Table(title=f"{task}: {controller} controller, fitness ({kind}) = {result.fitness[0]:.4f}")
    for col in ("body", "fitness", "distance (voxels)", "steps", "ended by"):
        table.add_column(col)
    for k, name in enumerate(body):
        table.add_row(name, f"{result.body_fitness[0, k]:.4f}", f"{result.distance[0, k] / VOXEL_SIZE:.3f}",
                      str(result.steps[0, k]), str(result.reason[0, k]))
    console.print(table)


def _check_seed(seed: int) -> None:
    from voxtai.evolve.config import MAX_SEED

    if not 0 <= seed <= MAX_SEED:
        raise VoxtaiError(f"--seed {seed}: a seed is an integer from 0 to 2**63 - 1")


FLAG_OF_KEY = {"bodies": "--body"}  # run configuration keys whose option is named otherwise


def _study(experiment: str, default_name: str, config_file: Optional[Path], out: Optional[Path],
           resume: bool, overrides: dict, options) -> None:
    """Create (or resume) a run, or a run cut into repetition groups, and evolve it."""
    from dataclasses import asdict

    from voxtai.sim.backend import use_backend
    from voxtai.evolve.config import RunConfig, load_config
    from voxtai.experiments.launch import carry_arithmetic, extend, finished, jobs_of, split, write_manifest
    from voxtai.runs.lock import DirectoryLock
    from voxtai.runs.runner import require_new_run_dir

    overrides = {k: v for k, v in overrides.items() if v is not None}
    if resume:
        if out is None:
            raise VoxtaiError("--resume needs --out DIR, the run to continue")
        config, jobs = jobs_of(out)
        if config.experiment != experiment:
            raise VoxtaiError(f"{out}: holds a {config.experiment} run; continue it with voxtai "
                              f"{config.experiment} --resume --out {out}")
        changed = [k for k, v in overrides.items() if asdict(config).get(k) != v and k != "generations"]
        if changed or config_file:
            flags = [FLAG_OF_KEY.get(k, "--" + k.replace("_", "-")) for k in changed]
            raise VoxtaiError(f"{out}: a resumed run keeps its stored configuration (only --generations may "
                              f"grow); drop {', '.join(flags) or '--config'}")
        jobs = carry_arithmetic(jobs, options.new_arithmetic)
        if overrides.get("generations", config.generations) != config.generations:
            jobs = extend(out, overrides["generations"], options.new_arithmetic)
            console.print(f"{out}: carried from {config.generations} to {overrides['generations']} generations")
        if finished(jobs):
            console.print(f"{out}: this run has already finished; nothing to do")
            return
    else:
        base = load_config(config_file) if config_file else RunConfig(experiment=experiment, **(
            {"bodies": overrides["bodies"]} if "bodies" in overrides else {}))
        if base.experiment != experiment:
            raise VoxtaiError(f"{config_file}: experiment = {base.experiment!r}, but this command runs {experiment!r}")
        config = base.replace(**overrides)
        out = out or Path("results") / f"{default_name}-{config.controller}"
        require_new_run_dir(out)
        use_backend(config.arch, config.precision)  # refused before anything is written
        if options.reps_per_job is not None:
            with DirectoryLock(out):
                require_new_run_dir(out)
                write_manifest(out, config, options.reps_per_job)
        jobs = split(config, out, options.reps_per_job)
    _launch(jobs, options)
    console.print(f"finished: {out}/ (fitness.csv, genealogy.csv, genomes/, final/"
                  f"{'; one run directory per repetition group' if options.reps_per_job else ''})")


def _launch(jobs, options) -> None:
    """Run evolution jobs: in this process with a detailed bar, or in worker processes or on
    Ray/SLURM with one bar per job (without a terminal: a line per advancing job a minute)."""
    from voxtai.experiments.launch import generations_done, launch, open_job

    if options.in_process:
        launch(jobs, options, run_local=lambda t: _evolve(open_job(t)) or t.out)
        return
    if not console.is_terminal:
        launch(jobs, options, _job_log_lines(jobs))
        return
    with Progress(*Progress.get_default_columns(), console=console) as bar:
        ids = [bar.add_task(_job_name(t), total=t.config["generations"] + 1) for t in jobs]

        def monitor(ts):
            for i, t in zip(ids, ts):
                bar.update(i, completed=generations_done(t))

        launch(jobs, options, monitor)


def _job_name(job) -> str:
    """A job's run directory as its study names it (coopt-modular, coopt-modular/reps000-009,
    UpStepper-v0/coopt-modular)."""
    from voxtai.sim.worlds import TASK_NAMES

    out = Path(job.out)
    return f"{out.parent.name}/{out.name}" if out.name.startswith("reps") or out.parent.name in TASK_NAMES else out.name


class RecentRate:
    """Seconds per generation over about the last RATE_WINDOW_S: a long run's rate since its start
    would carry an hour of a busy machine into the time left on a quiet one."""

    def __init__(self, now: float, generation: int):
        self.samples = deque([(now, generation)])

    def add(self, now: float, generation: int) -> float | None:
        """Record a sample; the rate from the newest sample at least RATE_WINDOW_S old (or the
        oldest) to this one, None before a generation has passed."""
        self.samples.append((now, generation))
        while len(self.samples) > 2 and now - self.samples[1][0] >= RATE_WINDOW_S:
            self.samples.popleft()
        t0, g0 = self.samples[0]
        return (now - t0) / (generation - g0) if generation > g0 else None


def _job_log_lines(jobs):
    """A launcher monitor for a background log: every LOG_EVERY_S seconds a line per running job
    (generation, seconds per generation over the last RATE_WINDOW_S), and one when it ends."""
    from voxtai.experiments.launch import generations_done

    first: dict[str, tuple[float, int]] = {}  # job -> (when, generations) first seen moving
    rates: dict[str, RecentRate] = {}
    ended: set[str] = set()
    last = [time.monotonic()]

    def monitor(ts):
        now = time.monotonic()
        done = {t.out: generations_done(t) for t in ts}  # generation 0 counts: a finished run has G + 1
        for t in ts:
            if done[t.out] and t.out not in first:
                first[t.out] = (now, done[t.out])
                rates[t.out] = RecentRate(now, done[t.out])

        def followed(t) -> bool:  # seen moving here (not only holding generations from before), no end line yet
            return (t.out in first and t.out not in ended and first[t.out][1] <= t.config["generations"]
                    and done[t.out] > first[t.out][1])

        def just_ended(t) -> bool:
            return followed(t) and done[t.out] > t.config["generations"]

        if now - last[0] < LOG_EVERY_S and not any(just_ended(t) for t in ts):
            return
        last[0] = now
        for t in ts:
            if not followed(t):
                continue
            total = t.config["generations"]
            g = done[t.out]
            per_gen, rate = rates[t.out].add(now, g), ""
            if per_gen is not None:
                rate = f", {per_gen:.1f} s/gen, about {(total + 1 - g) * per_gen / 60:.0f} min left"
            if g > total:
                ended.add(t.out)
            console.print(f"{time.strftime('%H:%M:%S')} {_job_name(t)}: gen {g - 1}/{total}{rate}", soft_wrap=True)

    return monitor


LOG_EVERY_S = 60.0  # without a terminal (a background run's log): one progress line a minute
RATE_WINDOW_S = 900.0  # the rate those lines give: over about the last 15 minutes (RecentRate)


def _evolve(run) -> None:
    """Run an evolution with a rich progress bar (generation, best per repetition, speed, ETA), or
    without a terminal with a plain progress line every LOG_EVERY_S seconds and at the end."""
    cfg = run.config
    total = cfg.total_generations
    run.start()  # a refusal (lock held, logs that do not match the checkpoint) before any progress bar
    for note in run.notes:
        console.print(note, highlight=False, markup=False, soft_wrap=True)
    name = f"{run.out.name}: {cfg.experiment} {cfg.controller} x{cfg.reps}"

    def info(p) -> str:
        return (f"gen {p['generation']}/{total}  best mean {p['best_mean']:.3f} max {p['best_max']:.3f}  "
                f"{p['robot_steps_per_s']:,.0f} robot-steps/s")

    if not console.is_terminal:
        rates, last = [], [0.0]

        def log_line(p):
            now = time.monotonic()
            if not rates:
                rates.append(RecentRate(now, p["generation"]))
            if now - last[0] < LOG_EVERY_S and p["generation"] != total:
                return
            last[0] = now
            per_gen = rates[0].add(now, p["generation"])
            rate = ""  # nothing timed yet on the first line (a fresh start or a resume)
            if per_gen is not None:
                rate = f", {per_gen:.1f} s/gen, about {(total - p['generation']) * per_gen / 60:.0f} min left"
            console.print(f"{time.strftime('%H:%M:%S')} {name}: {info(p)}{rate}", soft_wrap=True)

        run.run(log_line)
        return
    with Progress(*Progress.get_default_columns(), TextColumn("{task.fields[info]}"), console=console) as bar:
        row = bar.add_task(name, total=total + 1, info="")
        run.run(lambda p: bar.update(row, completed=p["generation"] + 1, info=info(p)))


_CONFIG = typer.Option(None, "--config", help="TOML file (configs/*.toml); options override it")
_TASK = typer.Option(None, "--task", help="any of `voxtai tasks` (default Walker-v0)")
_LAUNCHER = typer.Option("local", "--launcher", help="local, ray or slurm (submitit)")
_REPS_PER_JOB = typer.Option(None, "--reps-per-job", help="cut the repetitions into groups of K, one job each")
_REPS_PER_TASK = typer.Option(None, "--reps-per-task", hidden=True)  # the old name of --reps-per-job
_WORKERS = typer.Option(1, "--workers", help="local launcher: run jobs in N processes of this machine at once")
_RAY_ADDRESS = typer.Option(None, "--ray-address", help="Ray cluster (default $RAY_ADDRESS, else a local one)")
_PARTITION = typer.Option(None, "--slurm-partition")
_SLURM_TIME = typer.Option(24 * 60, "--slurm-time", help="minutes per job")
_SLURM_GPUS = typer.Option(0, "--slurm-gpus", help="GPUs per job")
_NEW_ARITHMETIC = typer.Option(False, "--new-arithmetic", help="continue runs computed in another voxtai "
                                                               "arithmetic in this one's (config.toml records from which generation)")


# Options renamed, still taken for now under their old name (hidden from --help): old flag -> new flag.
RENAMED = {"--reps-per-task": "--reps-per-job"}


def _renamed(old: str, old_value, new_value):
    """The value of an option given under its new name, or under its old one (with a note on stderr)."""
    if old_value is None:
        return new_value
    if new_value is not None:  # main() refuses this before; here for app() called directly
        _say_error(f"{RENAMED[old]} takes one value; it was given more than once ({old} is its old name)")
        raise typer.Exit(2)
    Console(stderr=True, soft_wrap=True).print(f"note: {old} is renamed {RENAMED[old]}; it still works for now",
                                               highlight=False, markup=False)
    return old_value


def _options(launcher, reps_per_job, workers, ray_address, partition, slurm_time, slurm_gpus, reps_per_task=None,
             new_arithmetic=False):
    from voxtai.experiments.launch import LaunchOptions

    reps_per_job = _renamed("--reps-per-task", reps_per_task, reps_per_job)
    return LaunchOptions(launcher=launcher, reps_per_job=reps_per_job, workers=workers, ray_address=ray_address,
                         slurm_partition=partition, slurm_time_min=slurm_time, slurm_gpus=slurm_gpus,
                         new_arithmetic=new_arithmetic)
_OUT = typer.Option(None, "--out", help="run directory (default results/<experiment>-<controller>)")
_RESUME = typer.Option(False, "--resume", help="continue the run in --out from its last checkpoint (with a larger "
                                               "--generations: carry it to that many)")


@app.command()
@one_line_errors
def coopt(
    controller: Optional[str] = typer.Option(None, "--controller", help="modular or global"),
    reps: Optional[int] = typer.Option(None, "--reps"),
    generations: Optional[int] = typer.Option(None, "--generations"),
    seed: Optional[int] = typer.Option(None, "--seed", help="repetition k uses seed + k"),
    task: Optional[str] = _TASK,
    config: Optional[Path] = _CONFIG,
    out: Optional[Path] = _OUT,
    resume: bool = _RESUME,
    launcher: str = _LAUNCHER,
    reps_per_job: Optional[int] = _REPS_PER_JOB,
    workers: int = _WORKERS,
    ray_address: Optional[str] = _RAY_ADDRESS,
    slurm_partition: Optional[str] = _PARTITION,
    slurm_time: int = _SLURM_TIME,
    slurm_gpus: int = _SLURM_GPUS,
    reps_per_task: Optional[int] = _REPS_PER_TASK,
    new_arithmetic: bool = _NEW_ARITHMETIC,
):
    """Co-optimise body and controller (paper 4.1); all repetitions in one batch."""
    _study("coopt", "coopt", config, out, resume,
           dict(controller=controller, reps=reps, generations=generations, seed=seed, task=task),
           _options(launcher, reps_per_job, workers, ray_address, slurm_partition, slurm_time, slurm_gpus,
                    reps_per_task, new_arithmetic))


@app.command()
@one_line_errors
def fixed(
    body: Optional[List[str]] = typer.Option(None, "--body", help="fixed body; repeat for joint training"),
    controller: Optional[str] = typer.Option(None, "--controller", help="modular or global"),
    reps: Optional[int] = typer.Option(None, "--reps"),
    generations: Optional[int] = typer.Option(None, "--generations"),
    seed: Optional[int] = typer.Option(None, "--seed", help="repetition k uses seed + k"),
    task: Optional[str] = _TASK,
    config: Optional[Path] = _CONFIG,
    out: Optional[Path] = _OUT,
    resume: bool = _RESUME,
    launcher: str = _LAUNCHER,
    reps_per_job: Optional[int] = _REPS_PER_JOB,
    workers: int = _WORKERS,
    ray_address: Optional[str] = _RAY_ADDRESS,
    slurm_partition: Optional[str] = _PARTITION,
    slurm_time: int = _SLURM_TIME,
    slurm_gpus: int = _SLURM_GPUS,
    reps_per_task: Optional[int] = _REPS_PER_TASK,
    new_arithmetic: bool = _NEW_ARITHMETIC,
):
    """Evolve controllers on fixed bodies (paper 4.2); several --body = joint min-fitness (4.3)."""
    name = "fixed-" + "-".join(body) if body and all(b.isalpha() for b in body) else "fixed"
    _study("fixed", name, config, out, resume,
           dict(bodies=list(body) if body else None, controller=controller, reps=reps,
                generations=generations, seed=seed, task=task),
           _options(launcher, reps_per_job, workers, ray_address, slurm_partition, slurm_time, slurm_gpus,
                    reps_per_task, new_arithmetic))


@app.command()
@one_line_errors
def transfer(
    runs: List[Path] = typer.Argument(..., help="run directories (voxtai coopt / voxtai fixed)"),
    distance: List[int] = typer.Option([1, 2, 3, 4, 5], "--distance", help="body mutations away"),
    neighbours: int = typer.Option(20, "--neighbours", help="distinct neighbours per distance"),
    shots: List[int] = typer.Option([0, 1], "--shots", help="0 = zero-shot, 1 = one-shot"),
    generation: Optional[List[int]] = typer.Option(None, "--generation", help="saved generation(s); default the last"),
    seed: int = typer.Option(0, "--seed"),
    out: Path = typer.Option(Path("results/transfer"), "--out"),
    arch: Optional[str] = typer.Option(None, "--arch", help="default: each run's own"),
    task: Optional[str] = typer.Option(None, "--task", help="check that every run is on this task "
                                       "(each run is always evaluated on its own task)"),
    launcher: str = _LAUNCHER,
    reps_per_job: Optional[int] = typer.Option(None, "--reps-per-job", help="sources (run champions) per job"),
    workers: int = _WORKERS,
    ray_address: Optional[str] = _RAY_ADDRESS,
    slurm_partition: Optional[str] = _PARTITION,
    slurm_time: int = _SLURM_TIME,
    slurm_gpus: int = _SLURM_GPUS,
    reps_per_task: Optional[int] = _REPS_PER_TASK,
):
    """Zero- and one-shot transfer of run champions to mutated bodies (paper 4.4, Figs. 8-9)."""
    from voxtai.experiments.transfer import summary

    from voxtai.runs.lock import DirectoryLock
    from voxtai.experiments.transfer import MAX_DISTANCE, MAX_NEIGHBOURS

    if any(not 1 <= d <= MAX_DISTANCE for d in distance):
        raise VoxtaiError(f"--distance takes 1..{MAX_DISTANCE}, got {sorted(set(distance))}")
    if not 1 <= neighbours <= MAX_NEIGHBOURS:
        raise VoxtaiError(f"--neighbours takes 1..{MAX_NEIGHBOURS:,}, got {neighbours}")
    if not set(shots) <= {0, 1} or not shots:
        raise VoxtaiError("--shots takes 0 and/or 1")
    check_output_dir(out)
    _check_seed(seed)
    if task is not None:
        from voxtai.evolve.config import load_config

        for run in runs:
            own = load_config(run / "config.toml").task if (run / "config.toml").exists() else None
            if own is not None and own != task:
                raise VoxtaiError(f"{run}: a run on {own}, not {task}")
    options = _options(launcher, reps_per_job, workers, ray_address, slurm_partition, slurm_time, slurm_gpus,
                       reps_per_task)
    with DirectoryLock(out):
        rows, path = _transfer(runs, sorted(set(distance)), neighbours, shots, generation, seed, out, arch, options)
    table = Table(title="mean relative change in fitness")
    for col in ("controller", "distance", "zero-shot", "one-shot", "samples"):
        table.add_column(col, justify="right")
    for (controller, d), (z, o, n) in summary(rows).items():
        table.add_row(controller, str(d), f"{z:+.3f}", f"{o:+.3f}", str(n))
    console.print(table)
    console.print(f"written to {path}")


def _transfer(runs, distance, neighbours, shots, generation, seed, out, arch, options):
    """The transfer rows, computed here with a progress bar or as launcher jobs; written to out/."""
    from voxtai.analysis.results import load_transfer
    from voxtai.experiments.transfer import load_sources, transfer_table

    path = out / "transfer.csv"
    if options.distributed:  # slices of sources as jobs, each writing a part; merged in order
        from voxtai.experiments.launch import launch, run_transfer_job, split_transfer
        from voxtai.experiments.transfer import merge_parts

        jobs = split_transfer(runs, generation, distance, neighbours, shots, seed, out, options.reps_per_job,
                              options.workers)
        where = f"{options.workers} workers" if options.workers > 1 else options.launcher
        with console.status(f"transfer: {len(jobs)} job(s) on {where}"):
            parts = launch(jobs, options, fn=run_transfer_job)
        merge_parts([Path(p) for p in parts], path)
    else:  # resumable: a rerun with the same arguments keeps the slices of sources already done
        sources = [s for run in runs for s in load_sources(run, generation)]
        with Progress(*Progress.get_default_columns(), console=console) as bar:
            row = bar.add_task(f"transfer: {len(sources)} source(s) x {len(distance)} distance(s)",
                               total=len(sources))

            def report(done, total):
                bar.update(row, completed=done, total=total)

            transfer_table(sources, distance, neighbours, tuple(shots), seed, path, arch=arch, progress=report)
    return load_transfer(path), path


@app.command()
@one_line_errors
def study(
    config: Path = typer.Option(Path("configs/smoke.toml"), "--config", help="study TOML (configs/smoke.toml)"),
    out: Path = typer.Option(Path("results/smoke"), "--out"),
    launcher: str = _LAUNCHER,
    reps_per_job: Optional[int] = _REPS_PER_JOB,
    workers: int = _WORKERS,
    ray_address: Optional[str] = _RAY_ADDRESS,
    slurm_partition: Optional[str] = _PARTITION,
    slurm_time: int = _SLURM_TIME,
    slurm_gpus: int = _SLURM_GPUS,
    reps_per_task: Optional[int] = _REPS_PER_TASK,
    new_arithmetic: bool = _NEW_ARITHMETIC,
):
    """Co-optimisation for both controllers, fixed and joint runs, transfer, figures and report."""
    from voxtai.study import load_study, run_study

    plan = load_study(config)
    options = _options(launcher, reps_per_job, workers, ray_address, slurm_partition, slurm_time, slurm_gpus,
                       reps_per_task, new_arithmetic)
    for made in run_study(plan, out, options, lambda jobs: _launch(jobs, options), console.print):
        console.print(f"figures: {len(made['figures'])} files in {Path(made['report']).parent}/figures/; "
                      f"report: {made['report']}")


@app.command()
@one_line_errors
def plot(
    results: List[Path] = typer.Argument(..., help="run directories, transfer.csv files or folders of them"),
    out: Path = typer.Option(..., "--out", help="directory for figures (PNG + PDF) and report.md/.csv"),
):
    """The paper's Figures 3, 6-10 and the statistics report from whichever results are present."""
    from voxtai.study import plot_results

    made = plot_results(results, check_output_dir(out), out)
    console.print(f"{len(made['runs'])} run(s), {len(made['tables'])} transfer table(s): "
                  f"{len(made['figures'])} figure files and {made['report']}")


@app.command()
@one_line_errors
def publish(
    study_dir: Path = typer.Argument(..., help="a finished study (voxtai study --out DIR)"),
    out: Path = typer.Option(..., "--out", help="new directory for the data-only copy"),
    unfinished: bool = typer.Option(False, "--unfinished", help="a study under way: carry its finished runs, the "
                                    "logs of its unfinished ones and its transfer slices, to continue it on "
                                    "another machine"),
    generation: Optional[List[int]] = typer.Option(None, "--generation", help="with --unfinished: also keep "
                                                   "the champions of these generations (the transfer's)"),
    reference: Optional[List[Path]] = typer.Option(None, "--reference", help="a finished run committed "
                                                   "elsewhere that the figures include (a task panel's "
                                                   "Walker-v0: results/repro/coopt-modular), read where it is"),
):
    """A finished study's data-only copy (logs, genealogy.csv.xz, champions, figures, report) that
    voxtai plot reads back; no checkpoints."""
    from voxtai.publish import publish as publish_study, size_mb
    from voxtai.study import replot_published_panel

    if generation and not unfinished:
        raise VoxtaiError("--generation goes with --unfinished (a finished study keeps its last generation)")
    written = publish_study(study_dir, out, unfinished, tuple(generation or ()), tuple(reference or ()))
    if reference and not unfinished:  # the panel's table and summary figure with the references' rows
        written = sorted(set(written) | set(replot_published_panel(out)))
    console.print(f"{out}/: {len(written)} files, {size_mb(written):.1f} MB")


@app.command()
@one_line_errors
def render(
    source: Path = typer.Argument(..., help="a run directory or a genome file (genomes/*.npz)"),
    out: Path = typer.Option(..., "--out", help="FILE.png (gait strip) or FILE.gif (animation)"),
    generation: Optional[int] = typer.Option(None, "--generation", help="saved generation (default: last)"),
    rep: int = typer.Option(0, "--rep", help="repetition of a run directory"),
    interval: int = typer.Option(50, "--interval", help="steps between frames of the strip"),
    task: Optional[str] = typer.Option(None, "--task", help="default: a run directory's own task, else Walker-v0"),
):
    """Render a gait: a strip of frames like the paper's Fig. 4, or an animated GIF."""
    from voxtai.analysis.render import gait_animation, gait_strip, load_individual, record_gait, run_settings

    if out.suffix not in (".png", ".gif"):
        raise VoxtaiError(f"{out}: --out must end in .png (strip) or .gif (animation)")
    if interval < 1:
        raise VoxtaiError("--interval must be at least 1")
    if out.is_dir():
        raise VoxtaiError(f"{out}: is a directory; --out names the .png or .gif file to write")
    check_output_dir(out.parent)
    body, controller, genome = load_individual(source, generation, rep)
    settings = run_settings(source)
    if task is not None:
        settings["task"] = task
    gait = record_gait(body, controller, genome, **settings)
    out.parent.mkdir(parents=True, exist_ok=True)
    frames = gait_strip(gait, out, interval) if out.suffix == ".png" else gait_animation(gait, out)
    console.print(f"{out}: {frames} frames")


def _is_int(token: str) -> bool:
    return token.lstrip("-").isdigit() and not token.startswith("--")


# What a value looks like, for the options that may take several values after one flag.
MULTI_VALUE = {
    "--batch": _is_int, "--distance": _is_int, "--shots": _is_int, "--generation": _is_int,
    "--precision": lambda t: t in ("f64", "f32"), "--controller": lambda t: t in ("modular", "global"),
}


def _command_options(argv: List[str]) -> dict[str, bool]:
    """{flag: takes several values} of the subcommand named in argv (empty if none is)."""
    group = typer.main.get_command(app)
    name = next((t for t in argv if not t.startswith("-")), None)
    command = group.commands.get(name) if name else None
    if command is None:
        return {}
    return {opt: bool(getattr(p, "multiple", False)) for p in command.params for opt in getattr(p, "opts", [])
            if opt.startswith("--")}


def expand_multi_value(argv: List[str]) -> List[str]:
    """Rewrite `--opt a b c` as `--opt a --opt b --opt c` for the subcommand's options that take
    several values (Click itself takes one value per flag); a one-value option given twice is an
    error instead of Click's silent last-one-wins."""
    options = _command_options(argv)
    out: List[str] = []
    seen: dict[str, list[str]] = {}  # option (an old name counts as its new one) -> the names it was given as
    i = 0
    while i < len(argv):
        token = argv[i]
        out.append(token)
        i += 1
        flag = token.split("=", 1)[0]
        if flag in options and not options[flag] and flag != "--help":
            name = RENAMED.get(flag, flag)
            given = seen.setdefault(name, [])
            given.append(flag)
            if len(given) == 2:
                if given[0] == given[1]:
                    raise VoxtaiError(f"{flag} takes one value; it was given more than once")
                old = next(f for f in given if f != name)
                raise VoxtaiError(f"{name} takes one value; it was given more than once ({old} is its old name)")
        looks_like = MULTI_VALUE.get(token) if options.get(token) else None
        if looks_like and i < len(argv):
            out.append(argv[i])
            i += 1
            while i < len(argv) and looks_like(argv[i]):
                out += [token, argv[i]]
                i += 1
    return out


# The order a user meets the commands in: a study and its parts, the results, then the tools.
COMMAND_ORDER = ("study", "coopt", "fixed", "transfer", "plot", "render", "publish", "evaluate", "tasks", "replay",
                 "bench")
app.registered_commands.sort(key=lambda c: COMMAND_ORDER.index(c.callback.__name__))


def _flags_without_a_type() -> None:
    """typer's rich help prints a value type beside every option, `<bool>` beside a flag too,
    which reads as if `--debug` took a value; a flag gets none."""
    from typer.core import TyperOption

    typed = TyperOption.display_type_rich
    TyperOption.display_type_rich = lambda self, ctx: None if self.is_flag else typed(self, ctx)


_flags_without_a_type()


def main(argv: Optional[List[str]] = None):
    signal.signal(signal.SIGTERM, _terminate)
    args = list(sys.argv[1:] if argv is None else argv)
    if "--debug" in args:  # accepted anywhere, handled by the top-level callback
        args = ["--debug"] + [a for a in args if a != "--debug"]
    try:
        args = expand_multi_value(args)
    except VoxtaiError as exc:
        _say_error(str(exc))
        return 2
    return app(args=args, prog_name="voxtai")


if __name__ == "__main__":
    sys.exit(main())
