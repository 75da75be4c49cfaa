import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from voxtai.sim.body import load_body, validate_body
from voxtai.cli import app
from voxtai.errors import VoxtaiError
from voxtai.sim.simulator import BatchSim


@pytest.mark.parametrize(
    "body, message",
    [
        (np.zeros(5), "2-D"),
        ([[3, 7], [3, 3]], "outside 0..4"),
        ([[3, -1]], "outside 0..4"),
        ([[3, 0, 3]], "disconnected"),
        ([[1, 2], [2, 1]], "no actuator"),
        ([[0, 0], [0, 0]], "no voxels"),
        ([[3.5, 3]], "integers"),
        ([[3]], "one-voxel"),
    ],
)
def test_bad_bodies_are_named(body, message):
    with pytest.raises(VoxtaiError, match=message) as err:
        validate_body(body, "robot 7")
    assert "robot 7" in str(err.value)


def test_batch_names_the_bad_body():
    with pytest.raises(VoxtaiError, match="third: the body is disconnected"):
        BatchSim([[[3, 3]], [[3, 4]], [[3, 0, 4]]], names=["first", "second", "third"])


def test_wrong_action_shapes_and_nan():
    sim = BatchSim([[[3, 3, 3]], [[4, 4]]], names=["worm3", "pair"])
    with pytest.raises(VoxtaiError, match=r"expected \(2, 3\)"):
        sim.step(torch.ones(2, 2, dtype=torch.float64))
    with pytest.raises(VoxtaiError, match=r"pair: action array has shape \(3,\), expected \(2,\)"):
        sim.step([np.ones(3), np.ones(3)])
    bad = torch.ones(2, 3, dtype=torch.float64)
    bad[1, 0] = float("nan")
    with pytest.raises(VoxtaiError, match="NaN action for pair"):
        sim.step(bad)
    assert int(sim.steps.sum()) == 0  # nothing was advanced by the rejected calls


def test_body_file_errors(tmp_path):
    missing = tmp_path / "nope.npy"
    with pytest.raises(VoxtaiError, match="no such body file"):
        load_body(str(missing))
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(VoxtaiError, match="cannot read body file"):
        load_body(str(junk))
    good = tmp_path / "b.txt"
    good.write_text("00000/33333/33333/33033/33033")
    assert np.array_equal(load_body(str(good)), load_body("biped"))


def test_cli_errors_are_one_line_without_traceback(tmp_path):
    bad = tmp_path / "bad.npz"
    np.savez(bad, body=np.array([[3, 0, 3]]), actions=np.ones((4, 2)))
    result = CliRunner().invoke(app, ["replay", str(bad), "--out", str(tmp_path / "o")])
    assert result.exit_code == 1
    assert "disconnected" in result.output
    assert "Traceback" not in result.output and len(result.output.strip().splitlines()) == 1
    result = CliRunner().invoke(app, ["replay", str(tmp_path / "none.npz"), "--out", str(tmp_path)])
    assert result.exit_code == 1 and "no such case file" in result.output
    result = CliRunner().invoke(app, ["bench", "--arch", "tpu", "--batch", "2"])
    assert result.exit_code == 1 and "unknown arch" in result.output


def test_an_unknown_compile_mode_is_one_line(monkeypatch):
    from voxtai.sim.backend import compile_mode

    monkeypatch.setenv("VOXTAI_COMPILE", "fast")
    with pytest.raises(VoxtaiError, match="VOXTAI_COMPILE='fast' is not a compile mode; choose one of optimized, quick"):
        compile_mode()
    monkeypatch.setenv("VOXTAI_COMPILE", "optimized")
    assert compile_mode() == "optimized"
