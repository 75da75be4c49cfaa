"""Fault injection: a hostile or careless user, a killed process, a second writer, a full or
read-only disk, forged and damaged files. Every case ends in one line (no traceback) and leaves
the run directory as it was, or resumes to files identical to an uninterrupted run."""

import os
import shutil
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from voxtai.runs import checkpoint
from voxtai.cli import main
from voxtai.evolve.config import RunConfig, to_toml
from voxtai.runs.lock import DirectoryLock
from voxtai.runs.runner import Run

SMALL = RunConfig(reps=2, generations=4, seed=3, episode_steps=30, save_every=2, checkpoint_every=2)


def cli(capsys, *args) -> tuple[int, str]:
    """Run the real entry point in this process: (exit code, everything it printed)."""
    try:
        code = main([str(a) for a in args])
    except SystemExit as exc:
        code = exc.code
    out = capsys.readouterr()
    return code, out.out + out.err


def one_line_error(code: int, output: str, expected_code: int = 1, alone: bool = True) -> str:
    """The error line; `alone`: nothing else was printed (a failure mid-run may follow its progress bar)."""
    assert code == expected_code, output
    assert "Traceback" not in output, output
    lines = [line for line in output.splitlines() if line.strip()]
    errors = [line for line in lines if line.startswith("error: ")]
    assert len(errors) == 1 and lines[-1] == errors[0] and (len(lines) == 1 or not alone), output
    return errors[0]


def snapshot(directory: Path) -> dict[str, bytes]:
    return {str(p.relative_to(directory)): p.read_bytes() for p in sorted(directory.rglob("*"))
            if p.is_file() and p.name != ".lock"}


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("faults") / "whole"
    Run.create(out, SMALL).run()
    return out


def interrupted_copy(finished_run: Path, tmp_path: Path) -> Path:
    """The finished run as it stands just after its last checkpoint, before the final files."""
    out = tmp_path / "run"
    shutil.copytree(finished_run, out)
    (out / "FINISHED").unlink()
    shutil.rmtree(out / "final")
    return out


# ---- a second writer ----

def test_second_writer_is_refused_and_a_dead_holders_lock_is_taken_over(finished_run, tmp_path, capsys):
    out = interrupted_copy(finished_run, tmp_path)
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from voxtai.runs.lock import DirectoryLock; "
                               "DirectoryLock(sys.argv[1]).acquire(); print('held', flush=True); time.sleep(60)",
                               str(out)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        before = snapshot(out)
        line = one_line_error(*cli(capsys, "coopt", "--resume", "--out", out))
        assert f"in use by voxtai pid {holder.pid}" in line
        assert snapshot(out) == before  # nothing written by the refused writer
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    assert (out / ".lock").exists()  # the dead holder's lock file stays behind ...
    code, output = cli(capsys, "coopt", "--resume", "--out", out)  # ... and is taken over
    assert code in (0, None), output
    for name in ("fitness.csv", "genealogy.csv", "FINISHED"):
        assert (out / name).read_bytes() == (finished_run / name).read_bytes()


def test_a_second_study_on_the_same_directory_is_refused(tmp_path, capsys):
    study = tmp_path / "study.toml"
    study.write_text("controllers = ['modular']\n[coopt]\nreps = 1\ngenerations = 1\nepisode_steps = 10\n")
    with DirectoryLock(tmp_path / "out"):
        line = one_line_error(*cli(capsys, "study", "--config", study, "--out", tmp_path / "out"))
    assert "in use by voxtai pid" in line and not (tmp_path / "out" / "coopt-modular").exists()


# ---- resume checks the logs against the checkpoint ----

def _cut_fitness_to_header(out):
    path = out / "fitness.csv"
    path.write_bytes(path.read_bytes().splitlines(keepends=True)[0])


def _forge_a_row(out):
    path = out / "genealogy.csv"
    data = path.read_bytes()
    path.write_bytes(data[:-40] + b"9" * 38 + b"\r\n")  # same size, other content


@pytest.mark.parametrize("damage, message", [
    (_cut_fitness_to_header, "shorter than the"),
    (lambda out: (out / "genealogy.csv").unlink(), "genealogy.csv: missing"),
    (_forge_a_row, "differs from the log the checkpoint was written beside"),
    (lambda out: (out / "genomes" / "rep001_gen00002.npz").unlink(), "rep001_gen00002.npz: missing"),
])
def test_resume_refuses_logs_that_do_not_match_the_checkpoint(finished_run, tmp_path, capsys, damage, message):
    out = interrupted_copy(finished_run, tmp_path)
    damage(out)
    before = snapshot(out)
    line = one_line_error(*cli(capsys, "coopt", "--resume", "--out", out))
    assert message in line and "cannot continue exactly" in line
    assert snapshot(out) == before  # refused: not padded, not truncated, nothing added


def test_resume_drops_rows_written_after_the_checkpoint(finished_run, tmp_path, capsys):
    out = interrupted_copy(finished_run, tmp_path)
    with open(out / "fitness.csv", "a") as f:
        f.write("0,5,1.0,1.0,1.0\r\n0,5,1.0")  # a generation past the checkpoint, the last row half written
    code, output = cli(capsys, "coopt", "--resume", "--out", out)
    assert code in (0, None), output
    assert (out / "fitness.csv").read_bytes() == (finished_run / "fitness.csv").read_bytes()


# ---- checkpoints are data only ----

def _pickle_that_touches(path: Path) -> bytes:
    return b"cos\nsystem\n(S'touch " + str(path).encode() + b"'\ntR."


def _npz(path: Path, **arrays) -> bytes:
    np.savez(path, **arrays)
    return path.read_bytes()


def _forged_checkpoints(tmp_path, good: Path) -> dict[str, bytes]:
    data = good.read_bytes()
    with np.load(good) as loaded:
        arrays = dict(loaded)
    return {
        "empty": b"",
        "truncated": data[: len(data) // 2],
        "garbage": os.urandom(4096),
        "pickle": _pickle_that_touches(tmp_path / "pwned"),
        "foreign npz": _npz(tmp_path / "foreign.npz", x=np.arange(3)),
        "object array": _npz(tmp_path / "objects.npz", meta=np.array([{"format": checkpoint.FORMAT}], dtype=object)),
        "wrong genome length": _npz(tmp_path / "short.npz", **{**arrays, "genome": arrays["genome"][:, :, :10]}),
        "string genomes": _npz(tmp_path / "strings.npz", **{**arrays, "genome": arrays["genome"].astype(str)}),
        "other seed": _npz(tmp_path / "seed.npz", **{**arrays, "meta": np.frombuffer(
            data_meta(arrays).replace(b'"seed": 3', b'"seed": 4'), dtype=np.uint8)}),
    }


def data_meta(arrays) -> bytes:
    return arrays["meta"].tobytes()


def test_forged_damaged_or_foreign_checkpoints_are_refused_in_one_line(finished_run, tmp_path, capsys):
    out = interrupted_copy(finished_run, tmp_path)
    for name, payload in _forged_checkpoints(tmp_path, out / checkpoint.NAME).items():
        (out / checkpoint.NAME).write_bytes(payload)
        before = snapshot(out)
        line = one_line_error(*cli(capsys, "coopt", "--resume", "--out", out))
        assert str(out / checkpoint.NAME) in line, (name, line)
        assert snapshot(out) == before, name
    assert not (tmp_path / "pwned").exists()


def test_an_old_pickle_checkpoint_is_never_loaded(finished_run, tmp_path, capsys):
    out = interrupted_copy(finished_run, tmp_path)
    (out / checkpoint.NAME).unlink()
    (out / checkpoint.LEGACY_NAME).write_bytes(_pickle_that_touches(tmp_path / "pwned"))
    line = one_line_error(*cli(capsys, "coopt", "--resume", "--out", out))
    assert "old pickle checkpoint" in line and not (tmp_path / "pwned").exists()


def test_checkpoint_round_trip_is_exact(finished_run):
    config = Run.open(finished_run).config
    generation, reps, marks = checkpoint.load(finished_run / checkpoint.NAME, config)
    assert generation == config.total_generations and len(reps) == config.reps
    final = np.load(finished_run / "final" / "rep001.npz")
    members = reps[1].members
    assert np.array_equal(np.stack([m.genome.numpy() for m in members]), final["genomes"])
    assert np.array_equal(np.stack([m.body for m in members]), final["bodies"])
    assert [m.id for m in members] == final["ids"].tolist() and [m.age for m in members] == final["ages"].tolist()
    assert set(marks) == {"fitness.csv", "genealogy.csv"}


# ---- full and read-only disks (a small tmpfs; needs root and mount, else skipped) ----

@pytest.fixture
def small_disk(tmp_path):
    mount = tmp_path / "disk"
    mount.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("needs root and mount(8) for a tmpfs")
    made = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=192k", "tmpfs", str(mount)], capture_output=True)
    if made.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({made.stderr.decode().strip()})")
    yield mount
    subprocess.run(["umount", "-l", str(mount)], check=False)


def test_full_then_read_only_disk_ends_in_one_line_and_resumes_exactly(finished_run, small_disk, capsys):
    out = small_disk / "run"
    (small_disk / "config.toml").write_text(to_toml(SMALL))
    line = one_line_error(*cli(capsys, "coopt", "--config", small_disk / "config.toml", "--out", out), alone=False)
    assert "No space left on device" in line and "--resume" in line
    assert not list(out.rglob(".*.tmp"))  # no stale temporary file
    subprocess.run(["mount", "-o", "remount,ro", str(small_disk)], check=True)
    line = one_line_error(*cli(capsys, "coopt", "--resume", "--out", out))
    assert "Read-only file system" in line
    subprocess.run(["mount", "-o", "remount,rw,size=64m", str(small_disk)], check=True)
    code, output = cli(capsys, "coopt", "--resume", "--out", out)
    assert code in (0, None), output
    for name in ("fitness.csv", "genealogy.csv", "FINISHED"):
        assert (out / name).read_bytes() == (finished_run / name).read_bytes(), name


# ---- Ctrl-C ----

STOPPED = SMALL.replace(generations=10)  # the signal comes at its first checkpoint (generation 2), mid-run


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """STOPPED run to its end."""
    whole = tmp_path_factory.mktemp("uninterrupted") / "run"
    Run.create(whole, STOPPED).run()
    return whole


@pytest.mark.parametrize("sent, code, word", [(signal.SIGINT, 130, "interrupted"), (signal.SIGTERM, 143, "terminated")])
def test_a_stop_signal_says_how_to_continue_and_the_run_resumes_exactly(uninterrupted, tmp_path, capsys, sent, code,
                                                                         word):
    """Ctrl-C, or SIGTERM (kill, a batch system's time limit): one line saying how to continue, and
    the checkpoint left behind resumes to the files of the uninterrupted run. A thread sends the
    signal to this process once the run has checkpointed, as a terminal or kill would."""
    import threading

    config = tmp_path / "small.toml"
    config.write_text(to_toml(STOPPED))
    out = tmp_path / "run"
    running = threading.Event()
    running.set()

    def once_checkpointed():
        deadline = time.time() + 120
        while time.time() < deadline and not (out / checkpoint.NAME).exists():
            time.sleep(0.02)
        if running.is_set():
            os.kill(os.getpid(), sent)

    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    signal.signal(signal.SIGINT, signal.default_int_handler)
    threading.Thread(target=once_checkpointed, daemon=True).start()
    try:
        with pytest.raises(SystemExit) as stop:
            main(["coopt", "--config", str(config), "--out", str(out)])
    finally:
        running.clear()
        for s, handler in handlers.items():
            signal.signal(s, handler)
    err = capsys.readouterr().err
    if stop.value.code == 0:
        pytest.skip("the run finished before the signal came")
    assert stop.value.code == code and word in err and "--resume --out" in err and "Traceback" not in err, err
    resumed, output = cli(capsys, "coopt", "--resume", "--out", out)
    assert resumed in (0, None), output
    for name in ("fitness.csv", "genealogy.csv"):
        assert (out / name).read_bytes() == (uninterrupted / name).read_bytes(), name


# ---- bad input, each one line ----

@pytest.fixture
def files(tmp_path):
    d = tmp_path
    (d / "cfgdir").mkdir()
    (d / "binary.toml").write_bytes(b"\xff\xfe\x00\x01binary")
    (d / "nan.toml").write_text("controller_sigma = nan\n")
    (d / "cuda.toml").write_text('arch = "cuda"\n')
    (d / "afile").write_text("x")
    (d / "empty.txt").write_text("")
    (d / "good_study.toml").write_text("controllers = ['modular']\n[coopt]\nreps = 1\ngenerations = 1\n")
    (d / "huge.txt").write_text("1e20 3 3\n3 3 3\n")
    np.save(d / "complex_body.npy", np.full((5, 5), 3 + 0j))
    np.save(d / "complex_genome.npy", np.ones(6657) * 1j)
    np.save(d / "string_genome.npy", np.array(["1.0"] * 6657))
    np.savez(d / "pos1d.npz", body=np.full((1, 3), 3), actions=np.ones((3, 3)), pos=np.zeros(5))
    np.savez(d / "string_actions.npz", body=np.full((1, 3), 3), actions=np.array([["a", "b", "c"]]))
    np.savez(d / "small_body_genome.npz", genome=np.zeros(6657), bodies=np.full((1, 3, 3), 3), controller="modular")
    (d / "garbage_fitness").mkdir()
    (d / "garbage_fitness" / "config.toml").write_text(to_toml(SMALL))
    (d / "garbage_fitness" / "fitness.csv").write_text("rep,gen,best,mean,median\n0,0,1.0\n")
    (d / "transfer.csv").write_bytes(b"")
    (d / "not_python").write_text("#!/bin/sh\necho hello\n")
    (d / "not_python").chmod(0o755)
    (d / "bad_transfer.toml").write_text("controllers = ['modular']\n[coopt]\nreps = 1\ngenerations = 2\n"
                                         "[transfer]\nneighbours = 'many'\n")
    return d


BAD_INPUT = [
    (["coopt", "--seed", str(2**70), "--out", "{d}/o"], "2**63 - 1"),
    (["coopt", "--reps", str(10**9), "--out", "{d}/o"], "over the limit of 10,000"),
    (["evaluate", "--body", "/".join(["3" * 2000] * 2000), "--controller", "modular"], "larger than the 10x10 limit"),
    (["coopt", "--config", "{d}/nan.toml", "--out", "{d}/o"], "controller_sigma = nan"),
    (["coopt", "--config", "{d}/cuda.toml", "--out", "{d}/o"], "cuda"),
    (["coopt", "--config", "{d}/cfgdir", "--out", "{d}/o"], "not a file"),
    (["coopt", "--config", "{d}/binary.toml", "--out", "{d}/o"], "not UTF-8"),
    (["coopt", "--reps", "1", "--out", "{d}/afile"], "not a directory"),
    (["fixed", "--body", "blob", "--out", "{d}/o"], "blob"),
    (["fixed", "--body", "{d}/complex_body.npy", "--out", "{d}/o"], "complex128"),
    (["evaluate", "--body", "\u0663\u0663\u0663", "--controller", "modular"], "not a body name"),
    (["evaluate", "--body", "bodies/mine.npy", "--controller", "modular"], "no such body file"),
    (["evaluate", "--body", "[slurm]", "--controller", "modular"], "'[slurm]'"),  # no rich markup eaten
    (["evaluate", "--body", "biped", "--controller", "modular", "--genome", "{d}/complex_genome.npy"], "complex128"),
    (["evaluate", "--body", "biped", "--controller", "modular", "--genome", "{d}/string_genome.npy"], "<U3"),
    (["replay", "{d}/pos1d.npz", "--out", "{d}/r"], "'pos' has shape (5,)"),
    (["replay", "{d}/string_actions.npz", "--out", "{d}/r"], "actions must be numbers"),
    (["render", "{d}/small_body_genome.npz", "--out", "{d}/x.png"], "expected a 5x5 body"),
    (["plot", "{d}/garbage_fitness", "--out", "{d}/p"], "fewer fields than the header"),
    (["plot", "{d}/transfer.csv", "--out", "{d}/p"], "not a transfer table"),
    (["bench", "--batch", "4", "--steps", "1", "--rounds", "1", "--precision", "f64",
      "--vs-evogym", "{d}/not_python"], "did not print the timing line"),
    (["study", "--config", "{d}/bad_transfer.toml", "--out", "{d}/s"], "neighbours = 'many'"),
    (["transfer", "{d}", "--distance", "5000", "--out", "{d}/t"], "takes 1..1000"),
    (["transfer", "{d}", "--out", "{d}/afile"], "not a directory"),
    (["evaluate", "--body", "biped", "--controller", "modular", "--seed", str(2**70)], "2**63 - 1"),
    (["transfer", "{d}", "--seed", "-1", "--out", "{d}/t"], "2**63 - 1"),
    (["evaluate", "--body", "{d}/empty.txt", "--controller", "modular"], "the body file is empty"),
    (["evaluate", "--body", "{d}/huge.txt", "--controller", "modular"], "material(s) 1e+20 outside 0..4"),
    (["plot", "{d}/garbage_fitness", "--out", "{d}/afile"], "afile: exists and is not a directory"),
    (["render", "{d}/small_body_genome.npz", "--out", "{d}/afile/x.png"], "afile: exists and is not a directory"),
    (["replay", "{d}/pos1d.npz", "--out", "{d}/afile"], "afile: exists and is not a directory"),
    (["study", "--config", "{d}/good_study.toml", "--out", "{d}/afile"], "afile: exists and is not a directory"),
    (["publish", "{d}", "--out", "{d}/afile"], "afile: exists and is not a directory"),
]


@pytest.mark.parametrize("args, message", BAD_INPUT, ids=[" ".join(a[:2])[:40] + f" {i}" for i, (a, _) in
                                                           enumerate(BAD_INPUT)])
def test_bad_input_gets_one_line_and_leaves_nothing_behind(files, capsys, args, message):
    with warnings.catch_warnings(record=True) as caught:  # a library's warning would print before the line
        warnings.simplefilter("always")
        line = one_line_error(*cli(capsys, *[a.format(d=files) for a in args]))
    assert message in line
    assert not [w for w in caught if "taichi" not in w.filename], [str(w.message) for w in caught]
    for made in ("o", "r", "p", "s", "t"):  # a refused start leaves no directory
        assert not (files / made).exists(), made


def test_an_option_given_twice_is_a_usage_error(capsys):
    line = one_line_error(*cli(capsys, "coopt", "--controller", "modular", "--controller", "global"), 2)
    assert "--controller takes one value" in line
    code, output = cli(capsys, "coopt", "--controller", "modular", "global")
    assert code == 2 and "global" in output and "Traceback" not in output


def test_resume_names_the_option_to_drop(finished_run, tmp_path, capsys):
    out = interrupted_copy(finished_run, tmp_path)
    line = one_line_error(*cli(capsys, "coopt", "--resume", "--out", out, "--reps", "7"))
    assert "drop --reps" in line
    line = one_line_error(*cli(capsys, "fixed", "--resume", "--out", out, "--body", "worm"))
    assert "holds a coopt run; continue it with voxtai coopt --resume" in line


def test_an_unexpected_error_is_one_line_unless_debug(monkeypatch, capsys):
    def broken(*args, **kwargs):
        raise RuntimeError("injected fault")

    monkeypatch.setattr("voxtai.sim.body.load_body", broken)
    line = one_line_error(*cli(capsys, "evaluate", "--body", "biped", "--controller", "modular"))
    assert "unexpected RuntimeError: injected fault" in line and "--debug" in line
    with pytest.raises(RuntimeError, match="injected fault"):
        main(["evaluate", "--body", "biped", "--controller", "modular", "--debug"])
