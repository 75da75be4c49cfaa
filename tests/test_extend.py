"""Runs carried to more generations, and runs rebuilt from their logs: both end with the files of
a run that asked for that many generations from the start."""

import lzma
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from voxtai.evolve.config import RunConfig, load_config_history, to_toml
from voxtai.publish import publish
from voxtai.runs.runner import Run
from test_faults import cli, one_line_error

SHORT = RunConfig(reps=2, generations=5, seed=3, episode_steps=30, save_every=3, checkpoint_every=2)
LONG = SHORT.replace(generations=16)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """(a 16-generation run, a finished 5-generation run of the same configuration)."""
    root = tmp_path_factory.mktemp("extend")
    Run.create(root / "long", LONG).run()
    Run.create(root / "short", SHORT).run()
    return root / "long", root / "short"


def same_run(a: Path, b: Path) -> None:
    """The logs, saved genomes and final populations of two runs are the same bytes."""
    for name in ("fitness.csv", "genealogy.csv", "FINISHED"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    for sub in ("genomes", "final"):
        names = sorted(p.name for p in (a / sub).iterdir())
        assert names == sorted(p.name for p in (b / sub).iterdir()), sub
        for n in names:
            assert (a / sub / n).read_bytes() == (b / sub / n).read_bytes(), n


@pytest.mark.usefixtures("kernel_cache")
def test_a_run_carried_to_more_generations_and_killed_midway_ends_as_one_asked_for_them(runs, tmp_path, capsys):
    long, short = runs
    out = tmp_path / "run"
    shutil.copytree(short, out)
    cmd = [sys.executable, "-m", "voxtai", "coopt", "--resume", "--out", str(out), "--generations", "16"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline:  # a generation past the first checkpoint of the extension
        rows = (out / "fitness.csv").read_text().splitlines()
        if len(rows) >= 1 + 2 * 10:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (out / "FINISHED").exists(), "the extension finished before it could be killed"
    code, output = cli(capsys, "coopt", "--resume", "--out", out)  # the stored length is 16 now
    assert code in (0, None), output
    same_run(out, long)
    config, history = load_config_history(out / "config.toml")
    assert config == LONG and [(e.from_generations, e.to_generations) for e in history.extensions] == [(5, 16)]
    # the 5-generation end is kept: its final populations and its last genomes (off the save_every grid)
    kept = out / "extended" / "gen00005"
    assert sorted(p.name for p in (kept / "final").iterdir()) == ["rep000.npz", "rep001.npz"]
    assert (kept / "genomes" / "rep000_gen00005.npz").read_bytes() == (short / "genomes" / "rep000_gen00005.npz").read_bytes()
    assert not (out / "genomes" / "rep000_gen00005.npz").exists()


def test_fewer_generations_than_run_is_refused_in_one_line(runs, tmp_path, capsys):
    _, short = runs
    out = tmp_path / "run"
    shutil.copytree(short, out)
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    line = one_line_error(*cli(capsys, "coopt", "--resume", "--out", out, "--generations", "3"))
    assert "has 5 generations" in line and "never cut to 3" in line
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    code, output = cli(capsys, "coopt", "--resume", "--out", out, "--generations", "5")
    assert code in (0, None) and "already finished" in output
    line = one_line_error(*cli(capsys, "coopt", "--resume", "--out", out, "--generations", "9", "--seed", "4"))
    assert "drop --seed" in line


def test_a_published_run_is_rebuilt_from_its_logs_and_carried_on_exactly(runs, tmp_path, capsys):
    long, short = runs
    out = tmp_path / "published"
    publish(short, out)  # config.toml, fitness.csv, genealogy.csv.xz, the last genomes: no checkpoint
    assert not (out / "checkpoint.npz").exists() and (out / "genealogy.csv.xz").exists()
    code, output = cli(capsys, "coopt", "--resume", "--out", out, "--generations", "16")
    assert code in (0, None), output
    same_run(out, long)
    assert (out / "checkpoint.npz").read_bytes() == (long / "checkpoint.npz").read_bytes()
    assert not (out / "genealogy.csv.xz").exists()


def test_a_run_published_with_a_gzip_genealogy_is_rebuilt_too(runs, tmp_path, capsys):
    """The form published before xz (results/repro holds it) is still read."""
    import gzip

    long, short = runs
    out = tmp_path / "published"
    publish(short, out)
    packed = out / "genealogy.csv.xz"
    (out / "genealogy.csv.gz").write_bytes(gzip.compress(lzma.decompress(packed.read_bytes()), mtime=0))
    packed.unlink()
    code, output = cli(capsys, "coopt", "--resume", "--out", out, "--generations", "16")
    assert code in (0, None), output
    same_run(out, long)


def _edit_row(text: str, row: int, column: int, value: str) -> str:
    lines = text.split("\n")
    cells = lines[row].split(",")
    cells[column] = value
    lines[row] = ",".join(cells)
    return "\n".join(lines)


@pytest.mark.parametrize("damage, message", [
    (lambda text: _edit_row(text, 0, 4, "kind"), "not a genealogy log of this voxtai"),
    (lambda text: _edit_row(text, 40, 5, "0.5"), "generation 1 does not replay to its rows"),  # a fitness
    (lambda text: _edit_row(text, -2, 7, "2"), "generation 5 does not replay to its rows"),  # a survival flag
])
def test_logs_that_are_not_the_runs_are_refused_when_rebuilt(runs, tmp_path, capsys, damage, message):
    _, short = runs
    out = tmp_path / "published"
    publish(short, out)
    log = out / "genealogy.csv.xz"
    log.write_bytes(lzma.compress(damage(lzma.decompress(log.read_bytes()).decode()).encode()))
    line = one_line_error(*cli(capsys, "coopt", "--resume", "--out", out, "--generations", "16"), alone=False)
    assert message in line, line


def test_a_forged_saved_genome_is_refused_when_rebuilt(runs, tmp_path, capsys):
    _, short = runs
    out = tmp_path / "published"
    publish(short, out)
    genome = out / "genomes" / "rep001_gen00005.npz"
    with np.load(genome) as d:
        arrays = {k: d[k] for k in d.files}
    arrays["genome"][0] += 1e-9
    np.savez(genome, **arrays)
    line = one_line_error(*cli(capsys, "coopt", "--resume", "--out", out), alone=False)
    assert "rep001_gen00005.npz: differs from the champion the logs replay to" in line


def test_a_run_of_repetition_groups_is_carried_group_by_group(tmp_path, capsys):
    config = tmp_path / "short.toml"
    config.write_text(to_toml(SHORT.replace(generations=2)))
    out = tmp_path / "grouped"
    code, output = cli(capsys, "coopt", "--config", config, "--out", out, "--reps-per-job", "1")
    assert code in (0, None), output
    code, output = cli(capsys, "coopt", "--resume", "--out", out, "--generations", "4")
    assert code in (0, None), output
    for group in ("reps000-000", "reps001-001"):
        rows = (out / group / "fitness.csv").read_text().splitlines()
        assert len(rows) == 1 + 5 and (out / group / "FINISHED").exists(), group
    whole = tmp_path / "whole"
    Run.create(whole, SHORT.replace(generations=4)).run()
    rows = (whole / "fitness.csv").read_text().splitlines()
    assert [r for r in rows[1:] if r.startswith("0,")] == (out / "reps000-000" / "fitness.csv").read_text().splitlines()[1:]
    assert "generations = 4" in (out / "launch.toml").read_text()


def test_a_launch_directory_with_the_old_manifest_key_is_read_and_continued(tmp_path, capsys):
    """launch.toml said `reps_per_task` before the launcher's unit was renamed job: such a run still
    resumes, is carried to more generations group by group, and its manifest then says reps_per_job."""
    config = tmp_path / "short.toml"
    config.write_text(to_toml(SHORT.replace(generations=2)))
    out = tmp_path / "grouped"
    code, output = cli(capsys, "coopt", "--config", config, "--out", out, "--reps-per-job", "1")
    assert code in (0, None), output
    manifest = out / "launch.toml"
    assert "\nreps_per_job = 1\n" in manifest.read_text()
    manifest.write_text(manifest.read_text().replace("reps_per_job = 1", "reps_per_task = 1"))
    code, output = cli(capsys, "coopt", "--resume", "--out", out)
    assert code in (0, None) and "already finished" in output, output
    code, output = cli(capsys, "coopt", "--resume", "--out", out, "--generations", "3")
    assert code in (0, None), output
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == ["reps000-000", "reps001-001"]
    whole = tmp_path / "whole"
    Run.create(whole, SHORT.replace(generations=3)).run()
    rows = (whole / "fitness.csv").read_text().splitlines()
    for rep, group in enumerate(("reps000-000", "reps001-001")):
        assert (out / group / "FINISHED").exists(), group
        assert [r for r in rows[1:] if r.startswith(f"{rep},")] == \
            (out / group / "fitness.csv").read_text().splitlines()[1:], group
    text = manifest.read_text()
    assert "\nreps_per_job = 1\n" in text and "reps_per_task" not in text and "generations = 3" in text


def _main(capsys, *args) -> tuple[int, str, str]:
    """The real entry point: (exit code, stdout, stderr)."""
    from voxtai.cli import main

    try:
        code = main([str(a) for a in args])
    except SystemExit as exc:
        code = exc.code
    out = capsys.readouterr()
    return code or 0, out.out, out.err


NOTE = "note: --reps-per-task is renamed --reps-per-job; it still works for now"


def test_the_old_flag_reps_per_task_still_works_after_one_note(tmp_path, capsys):
    config = tmp_path / "short.toml"
    config.write_text(to_toml(SHORT.replace(generations=2)))
    new, old = tmp_path / "new", tmp_path / "old"
    code, _, err = _main(capsys, "coopt", "--config", config, "--out", new, "--reps-per-job", "1")
    assert code == 0 and "note:" not in err, err
    code, _, err = _main(capsys, "coopt", "--config", config, "--out", old, "--reps-per-task", "1")
    assert code == 0 and err.splitlines() == [NOTE], err
    files = lambda root: {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))  # noqa: E731
                          if p.is_file() and p.suffix in (".csv", ".toml") or p.name == "FINISHED"}
    assert files(old) == files(new) and "reps000-000/fitness.csv" in files(new)
    code, _, err = _main(capsys, "coopt", "--config", config, "--out", tmp_path / "x", "--reps-per-task=1")
    assert code == 0 and err.splitlines() == [NOTE], err


@pytest.mark.parametrize("flags", [("--reps-per-job", "1", "--reps-per-task", "2"),
                                   ("--reps-per-task", "1", "--reps-per-job=2"),
                                   ("--reps-per-task", "1", "--reps-per-task", "2")])
def test_reps_per_job_given_twice_under_either_name_is_a_usage_error(tmp_path, capsys, flags):
    code, out, err = _main(capsys, "coopt", "--reps", "2", "--out", tmp_path / "x", *flags)
    assert code == 2 and out == "" and len(err.splitlines()) == 1, err
    if "--reps-per-job" in " ".join(flags):
        assert "--reps-per-job takes one value; it was given more than once (--reps-per-task is its old name)" in err
    else:
        assert "--reps-per-task takes one value; it was given more than once" in err
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("command", ["coopt", "fixed", "study", "transfer"])
def test_help_names_reps_per_job_and_hides_the_old_name(capsys, command):
    from voxtai import cli

    assert {"--reps-per-job", "--reps-per-task"} <= set(cli._command_options([command]))
    code, out, _ = _main(capsys, command, "--help")
    assert code == 0 and "--reps-per-job" in out and "reps-per-task" not in out and " task each" not in out
