"""Spreading a study's repetition groups over processes or machines: local (in this process, or
in `workers` processes of this machine), Ray, SLURM (submitit).

A study of R repetitions is cut into groups of K (`--reps-per-job K`); each group is one job
that batches its K repetitions in one simulator on its node and writes its own run directory
(DIR/reps{a}-{b}/, a complete run with first_rep = a). Repetition k has seed + k and the same
global index whatever the grouping, so its rows and genomes are identical under every launcher.
A job that dies is retried and resumes from its run's last checkpoint; a finished group returns
at once, so rerunning a finished study does nothing. The driver shows every job's progress in
one rich view by reading the groups' fitness.csv files.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Callable

from voxtai.evolve.config import RunConfig, from_dict, load_config, load_config_history, read_toml, to_toml
from voxtai.errors import VoxtaiError
from voxtai.files import atomic_write

LAUNCHERS = ("local", "ray", "slurm")
RETRIES = 3


@dataclass
class LaunchOptions:
    launcher: str = "local"
    reps_per_job: int | None = None
    ray_address: str | None = None
    slurm_partition: str | None = None
    slurm_time_min: int = 24 * 60
    slurm_gpus: int = 0
    slurm_cpus: int | None = None
    slurm_cluster: str | None = None  # submitit's cluster: None = auto (slurm), "local" for tests
    cpus_per_job: int = 1  # Ray's num_cpus per job
    workers: int = 1  # local launcher: jobs run in this many processes of this machine at once
    new_arithmetic: bool = False  # runs of another arithmetic continue in this voxtai's (--new-arithmetic)

    def __post_init__(self):
        if self.launcher not in LAUNCHERS:
            raise VoxtaiError(f"unknown launcher {self.launcher!r}; choose local, ray or slurm")
        if self.reps_per_job is not None and self.reps_per_job < 1:
            raise VoxtaiError("--reps-per-job must be at least 1")
        if self.workers < 1:
            raise VoxtaiError(f"--workers must be at least 1, got {self.workers}")
        if self.workers > 1 and self.launcher != "local":
            raise VoxtaiError(f"--workers is for the local launcher; {self.launcher} places its own jobs")

    @property
    def distributed(self) -> bool:
        return self.launcher != "local" or self.reps_per_job is not None or self.workers > 1

    @property
    def in_process(self) -> bool:
        """Jobs run one after another in this process (with its detailed progress bar)."""
        return self.launcher == "local" and self.workers == 1


@dataclass
class Job:
    out: str
    config: dict  # RunConfig as a plain dict (travels to other processes and machines)
    new_arithmetic: bool = False  # continue a run of another arithmetic in this voxtai's (runner.check_arithmetic)

    @property
    def run_config(self) -> RunConfig:
        return from_dict(self.config, "job")


def split(config: RunConfig, out: Path, reps_per_job: int | None) -> list[Job]:
    """One job for the whole run (DIR itself), or one per group of `reps_per_job` repetitions."""
    if reps_per_job is None:
        return [Job(str(out), asdict(config))]
    jobs = []
    for a in range(0, config.reps, reps_per_job):
        n = min(reps_per_job, config.reps - a)
        first = config.first_rep + a
        group = config.replace(first_rep=first, reps=n)
        jobs.append(Job(str(Path(out) / f"reps{first:03d}-{first + n - 1:03d}"), asdict(group)))
    return jobs


def open_job(job: Job):
    """The job's Run: created, or opened to continue (a retried job resumes its checkpoint)."""
    from voxtai.runs.runner import Run

    out = Path(job.out)
    config = job.run_config
    if out.exists() and (out / "config.toml").exists():
        run = Run.open(out)
        run.new_arithmetic = job.new_arithmetic
        if not run.config.starts(config):
            raise VoxtaiError(f"{out}: holds a run with another configuration")
        run.extend(config.generations)  # a group of a run carried to more generations
    else:
        if out.exists() and any(out.iterdir()):
            raise VoxtaiError(f"{out}: not empty and not a run directory")
        run = Run.create(out, config)
    return run


def run_job(job: Job) -> str:
    """Evolve the job's run directory to the end (idempotent: a finished run returns at once)."""
    run = open_job(job)
    (Path(job.out) / ".worker.pid").write_text(str(os.getpid()))  # lets tests kill a worker
    run.start()
    for note in run.notes:  # a worker's stderr: the terminal, or a batch system's log
        print(note, file=sys.stderr)
    run.run()
    return job.out


def carry_arithmetic(jobs: list[Job], accept_new: bool) -> list[Job]:
    """The jobs, refused in one line before any of them starts or any file changes when a run of
    another arithmetic would continue without `accept_new` (--new-arithmetic), which they carry."""
    from voxtai.runs.runner import check_arithmetic

    for job in jobs:
        config = Path(job.out) / "config.toml"
        if config.exists() and not (Path(job.out) / "FINISHED").exists():
            check_arithmetic(Path(job.out), load_config_history(config)[1], accept_new)
    return [replace(job, new_arithmetic=accept_new) for job in jobs]


MANIFEST = "launch.toml"


def write_manifest(out: Path, config: RunConfig, reps_per_job: int) -> None:
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / MANIFEST, (f"# repetition groups of one run; every group is a run directory\n"
                                  f"reps_per_job = {reps_per_job}\n\n[run]\n" + to_toml(config)).encode())


def read_manifest(out: Path) -> tuple[RunConfig, int]:
    """The manifest's run configuration and group size (`reps_per_job`; manifests written before
    the launcher's unit was renamed say `reps_per_task`, and are read the same)."""
    data = read_toml(out / MANIFEST, "launch manifest")
    key = "reps_per_job" if "reps_per_job" in data else "reps_per_task"
    return from_dict(data["run"], str(out / MANIFEST)), int(data[key])


def jobs_of(out: Path) -> tuple[RunConfig, list[Job]]:
    """The jobs of an existing study directory: a plain run, or groups listed by a manifest."""
    out = Path(out)
    if (out / "config.toml").exists():
        config = load_config(out / "config.toml")
        return config, split(config, out, None)
    if (out / MANIFEST).exists():
        config, k = read_manifest(out)
        return config, split(config, out, k)
    raise VoxtaiError(f"{out}: not a voxtai run directory (no config.toml or {MANIFEST})")


def extend(out: Path, generations: int, accept_new: bool = False) -> list[Job]:
    """Carry the run in `out` to `generations` (its groups follow as their jobs open); its jobs,
    which carry `accept_new` (carry_arithmetic)."""
    from voxtai.runs.lock import DirectoryLock
    from voxtai.runs.runner import Run

    out = Path(out)
    config, _ = jobs_of(out)
    if (out / "config.toml").exists():
        run = Run.open(out)
        run.new_arithmetic = accept_new
        run.extend(generations)
    elif generations < config.generations:
        raise VoxtaiError(f"{out}: the run has {config.generations} generations; it can be continued to "
                          f"more, never cut to {generations}")
    elif generations > config.generations:
        with DirectoryLock(out):  # the manifest first: a group left behind by a kill follows when it opens
            stored, k = read_manifest(out)
            write_manifest(out, stored.replace(generations=generations), k)
    jobs = carry_arithmetic(jobs_of(out)[1], accept_new)
    for job in jobs:
        if (Path(job.out) / "config.toml").exists():
            open_job(job)
    return jobs


def finished(jobs: list[Job]) -> bool:
    return all((Path(t.out) / "FINISHED").exists() for t in jobs)


def generations_done(job: Job) -> int:
    """Completed generations of a job, from its fitness.csv (0 before the first one)."""
    path = Path(job.out) / "fitness.csv"
    if not path.exists():
        return 0
    with open(path) as f:
        lines = sum(1 for _ in f) - 1
    return max(0, lines // max(1, job.config["reps"]))


def launch(jobs: list, options: LaunchOptions, monitor: Callable[[list], None] | None = None,
           poll_s: float = 0.5, run_local: Callable | None = None, fn: Callable = None) -> list:
    """Run fn(job) for every job with the chosen launcher (default fn: evolve a run job);
    `monitor(jobs)` is called while they run. The local launcher runs them one after another in
    this process, with `run_local` when given (e.g. to show a detailed progress bar), or with
    `workers` > 1 in that many processes of this machine."""
    fn = fn or run_job
    if options.in_process:
        return [(run_local or fn)(t) for t in jobs]
    if options.launcher == "local":
        return _launch_pool(jobs, fn, options, monitor, poll_s)
    if options.launcher == "ray":
        return _launch_ray(jobs, fn, options, monitor, poll_s)
    return _launch_slurm(jobs, fn, options, monitor, poll_s)


def _one_thread_each() -> None:
    """Worker start-up: one torch and one Taichi thread per worker process. Processes that share
    cores otherwise slow each other far beyond their share (torch's OpenMP threads spin while
    they wait); the results do not depend on the thread counts. On Linux a worker also ends with
    the process that started it (a killed study leaves no run going on without it)."""
    if sys.platform.startswith("linux"):
        import ctypes
        import signal

        ctypes.CDLL(None).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    os.environ["OMP_NUM_THREADS"] = "1"
    os.environ["VOXTAI_CPU_THREADS"] = "1"
    import torch

    torch.set_num_threads(1)


def _launch_pool(jobs, fn, options, monitor, poll_s) -> list:
    """The jobs in `workers` fresh processes of this machine, in order as workers come free; the
    first failure stops the rest (their runs keep their checkpoints, so a rerun continues)."""
    import multiprocessing
    from concurrent.futures import FIRST_EXCEPTION, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    context = multiprocessing.get_context("spawn")  # a fresh interpreter: no forked Taichi or torch state
    pool = ProcessPoolExecutor(min(options.workers, len(jobs)) or 1, mp_context=context, initializer=_one_thread_each)
    try:
        futures = [pool.submit(fn, t) for t in jobs]
        pending = set(futures)
        while pending:
            done, pending = wait(pending, timeout=poll_s, return_when=FIRST_EXCEPTION)
            if monitor:
                monitor(jobs)
            failed = [f for f in done if f.exception() is not None]
            if failed:
                exc = failed[0].exception()
                if isinstance(exc, VoxtaiError):
                    raise exc
                if isinstance(exc, BrokenProcessPool):
                    raise VoxtaiError("a worker process died (killed, or out of memory); run the "
                                      "same command again to continue from the checkpoints") from None
                raise VoxtaiError(f"a worker failed: {type(exc).__name__}: {exc}") from None
        return [f.result() for f in futures]
    except BaseException:  # a failure, Ctrl-C or SIGTERM stops the jobs still running, not only the queued
        for process in list(getattr(pool, "_processes", {}).values()):
            process.terminate()  # its run keeps its last checkpoint (every write is atomic)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _launch_ray(jobs, fn, options, monitor, poll_s) -> list:
    try:
        import ray
    except ImportError:
        raise VoxtaiError("the ray launcher needs Ray: pip install 'voxtai[ray]'") from None
    address = options.ray_address or os.environ.get("RAY_ADDRESS")
    started_here = not ray.is_initialized()
    if started_here:
        ray.init(address=address, include_dashboard=False, log_to_driver=False,
                 runtime_env={"env_vars": {"VOXTAI_CPU_THREADS": str(options.cpus_per_job)}})
    try:
        remote = ray.remote(num_cpus=options.cpus_per_job, max_retries=RETRIES, retry_exceptions=False)(fn)
        refs = [remote.remote(t) for t in jobs]
        pending = list(refs)
        while pending:
            _, pending = ray.wait(pending, num_returns=len(pending), timeout=poll_s)
            if monitor:
                monitor(jobs)
        return ray.get(refs)
    except ray.exceptions.RayTaskError as exc:
        cause = exc.cause if isinstance(getattr(exc, "cause", None), Exception) else exc
        raise VoxtaiError(f"a job failed on ray: {cause}") from None
    finally:
        if started_here:
            ray.shutdown()


class _SubmititJob:
    """A submitit callable that requeues itself on preemption or timeout; the rerun resumes."""

    def __init__(self, fn: Callable):
        self.fn = fn

    def __call__(self, job):
        return self.fn(job)

    def checkpoint(self, job):
        import submitit

        return submitit.helpers.DelayedSubmission(self, job)


def _launch_slurm(jobs, fn, options, monitor, poll_s) -> list:
    try:
        import submitit
    except ImportError:
        raise VoxtaiError("the slurm launcher needs submitit: pip install 'voxtai[slurm]'") from None
    folder = Path(jobs[0].out).parent / ".submitit"  # every job kind has an `out` path
    executor = submitit.AutoExecutor(folder=folder, cluster=options.slurm_cluster)
    params = {"timeout_min": options.slurm_time_min, "slurm_array_parallelism": len(jobs)}
    if executor.cluster == "slurm":
        params.update({"slurm_partition": options.slurm_partition, "gpus_per_node": options.slurm_gpus,
                       "cpus_per_task": options.slurm_cpus, "slurm_additional_parameters": {"requeue": True}})
    executor.update_parameters(**{k: v for k, v in params.items() if v is not None})
    submitted = executor.map_array(_SubmititJob(fn), jobs)
    results = []
    for slurm_job, job in zip(submitted, jobs):
        for attempt in range(RETRIES + 1):
            while not slurm_job.done():
                if monitor:
                    monitor(jobs)
                time.sleep(poll_s)
            try:
                results.append(slurm_job.result())
                break
            except Exception as exc:  # a dead or failed SLURM job: resubmit, it resumes from its checkpoint
                if attempt == RETRIES:
                    raise VoxtaiError(f"{job.out}: job failed {RETRIES + 1} times ({exc})") from None
                slurm_job = executor.submit(_SubmititJob(fn), job)
    if monitor:
        monitor(jobs)
    return results


@dataclass
class TransferJob:
    """One slice [first, last) of a transfer study's sources, written to its own part file."""

    out: str  # part CSV
    runs: list[str]
    generations: list[int] | None
    distances: list[int]
    neighbours: int
    shots: tuple[int, ...]
    seed: int
    first: int
    last: int
    previous: str | None = None  # an earlier table whose still valid rows are kept (transfer.kept_rows)


def run_transfer_job(job: TransferJob, progress: Callable[[float, int], None] | None = None) -> str:
    """Evaluate the slice (idempotent: an existing part file is kept, and a killed job keeps the
    slices of its part it finished)."""
    from voxtai.experiments.transfer import load_sources, rows_by_source, transfer_table

    out = Path(job.out)
    if out.exists():
        return job.out
    sources = [s for run in job.runs for s in load_sources(Path(run), job.generations)]
    transfer_table(sources[job.first:job.last], job.distances, job.neighbours, job.shots, job.seed, out,
                   first_index=job.first, progress=progress,
                   previous=rows_by_source(Path(job.previous)) if job.previous else None)
    return job.out


def sources_done(job: TransferJob) -> int:
    """Sources a transfer job has finished: all once its part exists, else its finished slices."""
    from voxtai.experiments.transfer import slice_dir

    if Path(job.out).exists():
        return job.last - job.first
    return sum(int(b) - int(a) for a, b in
               (f.stem.removeprefix("sources").split("-") for f in slice_dir(Path(job.out)).glob("sources*-*.csv")))


def split_transfer(runs: list[Path], generations, distances, neighbours, shots, seed, out: Path,
                   sources_per_job: int | None, parts: int = 1, previous: Path | None = None) -> list[TransferJob]:
    """Jobs of `sources_per_job` sources each; else one job, or for `parts` > 1 workers jobs of one
    slice (transfer.SLICE_SOURCES) each, taken by the workers as they come free, so that the work
    spreads evenly when sources differ in cost or an earlier table's rows are kept (`previous`)."""
    from voxtai.experiments.transfer import SLICE_SOURCES, load_sources

    n = sum(len(load_sources(Path(r), generations)) for r in runs)
    size = sources_per_job or (max(n, 1) if parts <= 1 else SLICE_SOURCES)
    return [TransferJob(str(out / "parts" / f"sources{a:04d}.csv"), [str(r) for r in runs], generations,
                        list(distances), neighbours, tuple(shots), seed, a, min(a + size, n),
                        str(previous) if previous else None)
            for a in range(0, n, size)]
