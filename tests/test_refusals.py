"""A refused command changes nothing: an extension whose rebuild or checkpoint does not hold, a
damaged transfer table, forged case files and draws, options a task does not take. Each is one
line naming the problem, with the run directory's bytes compared before and after (or, for a
damaged table, set aside and the study finishing as a fresh one)."""

import lzma
import shutil
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from voxtai.errors import VoxtaiError
from voxtai.evolve.config import RunConfig
from voxtai.publish import publish
from voxtai.runs.runner import Run
from voxtai.sim.replay import load_case
from test_faults import cli, one_line_error, snapshot

SHORT = RunConfig(reps=2, generations=3, seed=4, episode_steps=20, save_every=2, checkpoint_every=2)
DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("refusals") / "run"
    Run.create(out, SHORT).run()
    return out


def _published(finished: Path, tmp_path: Path) -> Path:
    out = tmp_path / "published"
    publish(finished, out)  # config.toml, fitness.csv, genealogy.csv.xz, the last genomes: no checkpoint
    return out


def _last_digit_changed(path: Path, row: int, column: int) -> None:
    """One number of a CSV log changed in its last digit, every byte else as it was."""
    lines = path.read_bytes().split(b"\n")
    cells = lines[row].rstrip(b"\r").split(b",")
    cells[column] = cells[column][:-1] + (b"1" if cells[column][-1:] != b"1" else b"2")
    lines[row] = b",".join(cells) + (b"\r" if lines[row].endswith(b"\r") else b"")
    path.write_bytes(b"\n".join(lines))


def _refused_unchanged(capsys, out: Path, *extra) -> str:
    before = snapshot(out)
    line = one_line_error(*cli(capsys, "coopt", "--resume", "--out", out, "--generations", "5", *extra))
    assert snapshot(out) == before, "a refused extension changed the run directory"
    return line


@pytest.mark.parametrize("damage", ["fitness value", "genealogy cut", "genealogy fitness"])
def test_an_extension_whose_rebuild_is_refused_changes_nothing(finished, tmp_path, capsys, damage):
    out = _published(finished, tmp_path)
    packed = out / "genealogy.csv.xz"
    if damage == "fitness value":
        _last_digit_changed(out / "fitness.csv", 3, 3)
    elif damage == "genealogy cut":
        packed.write_bytes(packed.read_bytes()[:len(packed.read_bytes()) // 2])
    else:
        plain = tmp_path / "genealogy.csv"
        plain.write_bytes(lzma.decompress(packed.read_bytes()))
        _last_digit_changed(plain, 20, 5)
        packed.write_bytes(lzma.compress(plain.read_bytes()))
    line = _refused_unchanged(capsys, out)
    assert "cannot be rebuilt" in line or "not a readable" in line, line


def test_an_extension_whose_checkpoint_does_not_match_its_logs_changes_nothing(finished, tmp_path, capsys):
    out = tmp_path / "run"
    shutil.copytree(finished, out)
    _last_digit_changed(out / "fitness.csv", 5, 2)  # within the digest the checkpoint holds of the log
    assert "differs from the log the checkpoint was written beside" in _refused_unchanged(capsys, out)


def test_an_extension_without_a_checkpoint_rebuilds_then_grows(finished, tmp_path, capsys):
    out = tmp_path / "run"
    shutil.copytree(finished, out)
    (out / "checkpoint.npz").unlink()
    code, output = cli(capsys, "coopt", "--resume", "--out", out, "--generations", "5")
    assert code in (0, None), output
    whole = tmp_path / "whole"
    Run.create(whole, SHORT.replace(generations=5)).run()
    for name in ("fitness.csv", "genealogy.csv"):
        assert (out / name).read_bytes() == (whole / name).read_bytes(), name


def _forged(tmp_path: Path, source: Path, **changes) -> Path:
    with np.load(source) as data:
        arrays = {k: data[k] for k in data.files}
    arrays.update(changes)
    path = tmp_path / source.name
    np.savez(path, **arrays)
    return path


@pytest.mark.parametrize("key, value, message", [
    ("pos_package", lambda a: a["pos_package"][:5], "'pos_package' has shape (5, 2, 12); the case's pos records"),
    ("obs", lambda a: a["obs"][:5], "'obs' has shape (5,"),
    ("draws", lambda a: np.array(["1", "2"]), "'draws' has shape (2,) and dtype <U1; expected one row of numbers"),
    ("draws", lambda a: np.array(3.0), "'draws' has shape () and dtype float64"),
    ("draws", lambda a: np.array([np.nan, 1.0, 2.0]), "NaN at position 0"),
])
def test_forged_replay_cases_are_one_line(tmp_path, capsys, key, value, message):
    source = DATA / "objects" / "catcher_v0_random20261218a_sine.npz"
    with np.load(source) as data:
        forged = _forged(tmp_path, source, **{key: value(data)})
    with pytest.raises(VoxtaiError, match=message.replace("(", r"\(").replace(")", r"\)")):
        load_case(forged)
    line = one_line_error(*cli(capsys, "replay", forged, "--out", tmp_path / "out"))
    assert message in line and not (tmp_path / "out").exists()


@pytest.mark.parametrize("task, draws, message", [
    ("Catcher-v0", [np.nan, 2, 3], "NaN at position 0"),
    ("BidirectionalWalker-v0", [30, np.nan, 40], "NaN at position 1"),
    ("Catcher-v0", "1, 2", "a draw is a row of numbers"),
    ("Catcher-v0", {"x": 1}, "a draw is a row of numbers"),
    ("Catcher-v0", [["a", "b"]], "a draw is a row of numbers"),
])
def test_bad_draws_through_gymnasium_name_draws(task, draws, message):
    import voxtai.envs  # noqa: F401  (registers the environments)

    env = gym.make(f"voxtai/{task}", body="biped")
    with pytest.raises(gym.error.Error, match=message) as caught:
        env.reset(options={"draws": draws})
    assert "options['draws']" in str(caught.value)


def test_evaluate_refuses_walker_options_on_other_tasks(capsys):
    line = one_line_error(*cli(capsys, "evaluate", "--task", "Thrower-v0", "--body", "biped", "--controller",
                               "modular", "--fitness", "code"))
    assert "is Walker-v0's" in line and "Thrower-v0" in line
    line = one_line_error(*cli(capsys, "evaluate", "--task", "Thrower-v0", "--body", "biped", "--controller",
                               "modular", "--steps", "20"))
    assert "--steps" in line
    with pytest.raises(VoxtaiError, match="fitness"):
        RunConfig(task="Thrower-v0", fitness="code").validate()



@pytest.mark.parametrize("listing, message", [
    ('runs = ["../nowhere"]\n', "../nowhere: no run directory there"),
    ('runs = "../run"\n', "runs must be a list of run directories"),
    ("runs = [\n", "not valid TOML"),
])
def test_a_broken_references_file_is_one_line(finished, tmp_path, capsys, listing, message):
    folder = tmp_path / "panel"
    shutil.copytree(finished, folder / "run")
    (folder / "references.toml").write_text(listing)
    line = one_line_error(*cli(capsys, "plot", folder, "--out", tmp_path / "figures"))
    assert message in line and "references" in line, line
    assert not (tmp_path / "figures").exists() or not any((tmp_path / "figures").iterdir())
