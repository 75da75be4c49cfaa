"""Launchers: the same files whatever runs the repetition groups (real local Ray cluster, submitit)."""

import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from voxtai.evolve.config import RunConfig
from voxtai.experiments.launch import (MANIFEST, LaunchOptions, finished, jobs_of, launch, read_manifest, split,
                                      write_manifest)

pytestmark = pytest.mark.usefixtures("kernel_cache")  # workers are child processes

CONFIG = RunConfig(reps=4, generations=4, seed=2, episode_steps=30, save_every=2, checkpoint_every=1)


def _study(out: Path, options: LaunchOptions, monitor=None):
    write_manifest(out, CONFIG, options.reps_per_job)
    jobs = split(CONFIG, out, options.reps_per_job)
    launch(jobs, options, monitor, poll_s=0.1)
    return jobs


def _files(root: Path) -> dict[str, bytes]:
    out = {}
    for p in sorted(root.rglob("*")):
        rel = str(p.relative_to(root))
        if p.is_file() and not rel.startswith(".submitit") and p.name not in ("checkpoint.npz", ".worker.pid", ".lock"):
            out[rel] = p.read_bytes() if p.suffix != ".npz" else {k: v.tobytes() for k, v in np.load(p).items()}
    return out


@pytest.fixture(scope="module")
def local_study(tmp_path_factory):
    out = tmp_path_factory.mktemp("local") / "study"
    _study(out, LaunchOptions(reps_per_job=2))
    return out


@pytest.fixture(scope="module")
def ray_cluster():
    ray = pytest.importorskip("ray")
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False,
             runtime_env={"env_vars": {"VOXTAI_CPU_THREADS": "1"}})
    yield ray
    ray.shutdown()


def test_grouping_keeps_repetitions_identical(local_study, tmp_path):
    whole = tmp_path / "whole"
    launch(split(CONFIG, whole, None), LaunchOptions())
    import csv

    rows = lambda p: sorted((r["rep"], r["gen"], r["best"]) for r in csv.DictReader(open(p)))  # noqa: E731
    grouped = rows(local_study / "reps000-001" / "fitness.csv") + rows(local_study / "reps002-003" / "fitness.csv")
    assert sorted(grouped) == rows(whole / "fitness.csv")
    config, jobs = jobs_of(local_study)
    assert config == CONFIG and finished(jobs) and len(jobs) == 2


def test_ray_two_jobs_equal_local_launcher(local_study, ray_cluster, tmp_path):
    out = tmp_path / "ray"
    _study(out, LaunchOptions(launcher="ray", reps_per_job=2))
    assert _files(out) == _files(local_study)


def test_killed_ray_worker_is_retried_and_resumes_identically(local_study, ray_cluster, tmp_path):
    out, killed = tmp_path / "killed", []
    thread = _kill_when_started(out / "reps000-001", killed)
    _study(out, LaunchOptions(launcher="ray", reps_per_job=2))
    thread.join()
    assert killed, "the worker finished before it could be killed"
    assert _files(out) == _files(local_study)
    launch(split(CONFIG, out, 2), LaunchOptions(launcher="ray", reps_per_job=2))  # finished: nothing to do
    assert _files(out) == _files(local_study)


def test_two_worker_processes_equal_the_local_launcher(local_study, tmp_path):
    out, seen = tmp_path / "workers", []
    _study(out, LaunchOptions(reps_per_job=2, workers=2), monitor=lambda ts: seen.append(len(ts)))
    assert _files(out) == _files(local_study) and seen and set(seen) == {2}


def _kill_when_started(target: Path, killed: list) -> threading.Thread:
    """SIGKILL the worker of `target` once it has logged two generations and before it finishes."""
    def assassin():
        deadline = time.time() + 120
        while time.time() < deadline:
            pid_file, fitness = target / ".worker.pid", target / "fitness.csv"
            if pid_file.exists() and fitness.exists() and len(fitness.read_text().splitlines()) >= 1 + 2 * 2:
                if not (target / "FINISHED").exists():
                    os.kill(int(pid_file.read_text()), signal.SIGKILL)
                    killed.append(True)
                return
            time.sleep(0.02)

    thread = threading.Thread(target=assassin)
    thread.start()
    return thread


def test_a_killed_worker_process_is_one_line_and_the_rerun_resumes_identically(local_study, tmp_path):
    from voxtai.errors import VoxtaiError

    out, killed = tmp_path / "killed-worker", []
    thread = _kill_when_started(out / "reps002-003", killed)
    with pytest.raises(VoxtaiError, match="worker process died"):
        _study(out, LaunchOptions(reps_per_job=2, workers=2))
    thread.join()
    assert killed, "the worker finished before it could be killed"
    launch(split(CONFIG, out, 2), LaunchOptions(reps_per_job=2, workers=2))
    assert _files(out) == _files(local_study)


def test_submitit_local_executor_for_the_slurm_path(local_study, tmp_path):
    pytest.importorskip("submitit")
    out = tmp_path / "slurm"
    _study(out, LaunchOptions(launcher="slurm", reps_per_job=2, slurm_cluster="local", slurm_time_min=10))
    assert _files(out) == _files(local_study)


def test_a_manifest_says_reps_per_job_and_one_with_the_old_key_reads_the_same(tmp_path):
    new, old = tmp_path / "new", tmp_path / "old"
    write_manifest(new, CONFIG, 3)
    text = (new / MANIFEST).read_text()
    assert "\nreps_per_job = 3\n" in text and "reps_per_task" not in text
    old.mkdir()
    (old / MANIFEST).write_text(text.replace("reps_per_job = 3", "reps_per_task = 3"))  # written before the rename
    assert read_manifest(old) == read_manifest(new) == (CONFIG, 3)
    config, jobs = jobs_of(old)
    assert config == CONFIG and [Path(j.out).name for j in jobs] == ["reps000-002", "reps003-003"]
    assert [j.config for j in jobs] == [j.config for j in jobs_of(new)[1]]


def test_launcher_errors():
    from voxtai.errors import VoxtaiError

    with pytest.raises(VoxtaiError, match="unknown launcher"):
        LaunchOptions(launcher="k8s")
    with pytest.raises(VoxtaiError, match="reps-per-job"):
        LaunchOptions(reps_per_job=0)
    with pytest.raises(VoxtaiError, match="workers must be at least 1"):
        LaunchOptions(workers=0)
    with pytest.raises(VoxtaiError, match="workers is for the local launcher"):
        LaunchOptions(launcher="ray", workers=2)


@pytest.mark.skipif(not os.uname().sysname == "Linux", reason="workers end with their parent on Linux")
def test_killing_the_command_ends_its_worker_processes(tmp_path):
    import subprocess
    import sys

    out = tmp_path / "orphans"
    command = subprocess.Popen([sys.executable, "-m", "voxtai", "coopt", "--controller", "modular", "--reps", "2",
                                "--generations", "200", "--reps-per-job", "1", "--workers", "2", "--out", str(out)],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    pid_files = [out / "reps000-000" / ".worker.pid", out / "reps001-001" / ".worker.pid"]
    deadline = time.time() + 120
    while time.time() < deadline and not all(p.exists() and p.read_text() for p in pid_files):
        time.sleep(0.1)
    workers = [int(p.read_text()) for p in pid_files]
    command.kill()
    command.wait()
    deadline = time.time() + 10
    while time.time() < deadline and any(Path(f"/proc/{w}").exists() for w in workers):
        time.sleep(0.1)
    assert not any(Path(f"/proc/{w}").exists() for w in workers), "a worker outlived the killed command"


def test_background_log_has_one_end_line_per_job_it_saw_running(tmp_path):
    """Without a terminal, `--workers` logs each job's generation; a job that ends gets its line
    at once and only once, and one already finished when first seen gets none."""
    from types import SimpleNamespace

    from voxtai import cli

    def job(name, generations_done):
        out = tmp_path / name
        out.mkdir()
        (out / "fitness.csv").write_text("header\n" + "row\n" * generations_done)
        return SimpleNamespace(out=str(out), config={"generations": 3, "reps": 1})

    running, waiting, done_before = job("coopt-modular", 1), job("coopt-global", 0), job("fixed-worm-global", 4)
    jobs = [running, waiting, done_before]
    monitor = cli._job_log_lines(jobs)
    with cli.console.capture() as first:
        monitor(jobs)
    (Path(running.out) / "fitness.csv").write_text("header\n" + "row\n" * 4)
    with cli.console.capture() as end:
        monitor(jobs)
    with cli.console.capture() as after:
        monitor(jobs)
    assert first.get() == "" and after.get() == ""  # within LOG_EVERY_S and nothing just ended
    lines = end.get().splitlines()
    assert len(lines) == 1 and "coopt-modular: gen 3/3, " in lines[0] and "s/gen" in lines[0]


@pytest.mark.slow
def test_sigterm_stops_the_running_workers_too(tmp_path):
    """A study on several workers stopped by SIGTERM (kill, a batch system's time limit) ends at
    once with its one line, its workers with it (not after they finish their runs), and resumes."""
    import subprocess
    import sys

    config = tmp_path / "long.toml"
    config.write_text("reps = 4\ngenerations = 400\nepisode_steps = 30\ncheckpoint_every = 1\n")
    out = tmp_path / "study"
    proc = subprocess.Popen([sys.executable, "-m", "voxtai", "coopt", "--config", str(config), "--out", str(out),
                             "--reps-per-job", "2", "--workers", "2"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    groups = [out / "reps000-001", out / "reps002-003"]
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and not all((g / "checkpoint.npz").exists() for g in groups):
        time.sleep(0.1)
    workers = [int((g / ".worker.pid").read_text()) for g in groups]
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 143 and "terminated" in err, err
    time.sleep(1)
    for pid in workers:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    assert all(not (g / "FINISHED").exists() for g in groups)
