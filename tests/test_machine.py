"""Every run records the machine it computed on (config.toml's [[machine]] tables); a run goes on in
the arithmetic it was computed in or, with --new-arithmetic, says from where it does not; a run
continued where its bits can change says so in one line."""

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from voxtai.evolve.config import History, MachineRecord, RunConfig, load_config_history, to_toml
from voxtai.runs.machine import ARITHMETIC, bit_changes, this_machine
from voxtai.runs.runner import Run
from test_faults import cli, one_line_error, snapshot

SMALL = RunConfig(reps=2, generations=2, seed=5, episode_steps=20, save_every=1, checkpoint_every=1)
DATA = Path(__file__).parent.parent / "results" / "repro"


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("machine") / "run"
    Run.create(out, SMALL).run()
    return out


def _strip_machines(config: Path) -> None:
    """The config.toml of a run made before runs recorded their machines (arithmetic 1)."""
    stored, history = load_config_history(config)
    config.write_text(to_toml(stored, History(history.extensions, [])))


def test_a_new_run_records_this_machine_from_generation_0(finished):
    _, history = load_config_history(finished / "config.toml")
    here = this_machine(0)
    assert history.machines == [here] and here.arithmetic == ARITHMETIC
    assert here.architecture and here.torch and here.taichi.count(".") == 2 and here.numpy and here.cpu
    assert history.arithmetic_at(0) == ARITHMETIC and History().arithmetic_at(5) == 1
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).parent, capture_output=True, text=True)
    if head.returncode == 0:  # a checkout (CI's fresh clone, a developer's tree): the commit it runs
        assert re.fullmatch(r"[0-9a-f]{12}(-dirty)?", here.code) and head.stdout.startswith(here.code[:12])
    else:
        assert here.code.startswith("voxtai ") or here.code == "unknown"


def test_a_record_from_before_runs_kept_their_code_reads_and_a_resume_adds_one_without_a_note(finished, tmp_path,
                                                                                               capsys):
    out = tmp_path / "run"
    shutil.copytree(finished, out)
    config = out / "config.toml"
    config.write_text(re.sub(r"^code = .*\n", "", config.read_text(), flags=re.M))
    _, history = load_config_history(config)
    assert history.machines[0].code == "" and history.machines[0] == MachineRecord(**{**vars(this_machine(0)),
                                                                                        "code": ""})
    code, output = cli(capsys, "coopt", "--resume", "--out", out, "--generations", "3")
    assert code in (0, None) and "note:" not in output, output  # a commit keeps the bits: recorded, not noted
    _, history = load_config_history(config)
    assert [(m.from_generation, m.code) for m in history.machines] == [(0, ""), (3, this_machine(3).code)]


def test_a_machine_record_missing_a_field_is_refused_in_one_line_that_names_the_required_and_optional(
        finished, tmp_path, capsys):
    out = tmp_path / "run"
    shutil.copytree(finished, out)
    config = out / "config.toml"
    config.write_text(re.sub(r"^torch = .*\n", "", config.read_text(), flags=re.M))
    before = snapshot(out)
    line = one_line_error(*cli(capsys, "coopt", "--resume", "--out", out, "--generations", "3"))
    assert "[[machine]] entries need" in line and "torch" in line and "may have code" in line, line
    assert snapshot(out) == before


def test_a_run_of_another_arithmetic_is_refused_unchanged_or_continued_with_new_arithmetic(finished, tmp_path, capsys):
    out = tmp_path / "run"
    shutil.copytree(finished, out)
    _strip_machines(out / "config.toml")
    before = snapshot(out)
    line = one_line_error(*cli(capsys, "coopt", "--resume", "--out", out, "--generations", "3"))
    assert "computed in arithmetic 1" in line and "--new-arithmetic" in line
    assert snapshot(out) == before  # nothing written: neither the new length nor a record
    code, output = cli(capsys, "coopt", "--resume", "--out", out, "--generations", "3", "--new-arithmetic")
    assert code in (0, None), output
    _, history = load_config_history(out / "config.toml")
    assert [(m.from_generation, m.arithmetic) for m in history.machines] == [(3, ARITHMETIC)]
    assert history.arithmetic_at(2) == 1 and history.arithmetic_at(3) == ARITHMETIC


def test_a_resume_where_the_bits_can_change_says_so_and_is_recorded(finished, tmp_path, capsys):
    out = tmp_path / "run"
    shutil.copytree(finished, out)
    stored, history = load_config_history(out / "config.toml")
    other = MachineRecord(**{**vars(history.machines[0]), "torch": "1.0.0", "cpu": "Some Other CPU"})
    (out / "config.toml").write_text(to_toml(stored, History(history.extensions, [other])))
    code, output = cli(capsys, "coopt", "--resume", "--out", out, "--generations", "3")
    assert code in (0, None), output
    notes = [line for line in output.splitlines() if line.startswith("note:")]
    assert len(notes) == 1 and "generation 3" in notes[0] and "torch 1.0.0 -> " in notes[0], output
    _, history = load_config_history(out / "config.toml")
    assert [m.from_generation for m in history.machines] == [0, 3] and history.machines[1] == this_machine(3)
    assert bit_changes(other, this_machine(0)) == [f"torch 1.0.0 -> {this_machine(0).torch}"]


def test_a_resume_on_the_same_machine_records_nothing(finished, tmp_path, capsys):
    out = tmp_path / "run"
    shutil.copytree(finished, out)
    code, output = cli(capsys, "coopt", "--resume", "--out", out, "--generations", "3")
    assert code in (0, None) and "note:" not in output, output
    config = (out / "config.toml").read_text()
    assert len(re.findall(r"^\[\[machine\]\]$", config, re.M)) == 1 and "[[extended]]" in config


@pytest.mark.slow
def test_the_committed_arithmetic_1_study_still_rebuilds_and_continues_with_new_arithmetic(tmp_path, capsys):
    """Its mutations drew torch.randn (noise.py's legacy draw), replayed generation by generation and
    checked against every logged row and saved genome; then one generation of arithmetic 2."""
    out = tmp_path / "fixed"
    shutil.copytree(DATA / "fixed-biped-global", out)
    code, output = cli(capsys, "fixed", "--resume", "--out", out, "--generations", "301", "--new-arithmetic")
    assert code in (0, None), output
    _, history = load_config_history(out / "config.toml")
    assert [(m.from_generation, m.arithmetic) for m in history.machines] == [(301, ARITHMETIC)]
    assert (out / "FINISHED").exists() and len((out / "fitness.csv").read_text().splitlines()) == 1 + 5 * 302
