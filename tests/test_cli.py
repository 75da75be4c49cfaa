import numpy as np
from typer.testing import CliRunner

from voxtai.cli import app


def test_replay_writes_trajectories_and_reports_parity(case_files, tmp_path):
    files = [f for f in case_files if f.stem in ("walker_triped_sine", "walker_random1_3_sine")]
    result = CliRunner().invoke(app, ["replay", *map(str, files), "--out", str(tmp_path)],
                                env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    assert "short ok" in result.output
    with np.load(tmp_path / "walker_triped_sine.npz") as out:
        assert out["pos"].shape == (265, 2, 36) and out["vel"].shape == (265, 2, 36)
        assert out["reward"].shape == (264,) and out["done"].sum() == 1 and out["reward"][-1] == -3.0
    with np.load(tmp_path / "walker_random1_3_sine.npz") as out, np.load(files[0]) as ref:
        assert out["pos"].shape == ref["pos"].shape
        assert np.abs(out["pos"][:50] - ref["pos"][:50]).max() < 1e-9


def test_bench_small_run_reports_a_rate():
    result = CliRunner().invoke(app, ["bench", "--batch", "4", "--steps", "2", "--precision", "f64"],
                                env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    row = next(line for line in result.output.splitlines() if line.strip("│ ").startswith("4 "))
    rate = float(row.split("│")[3].replace(",", ""))
    assert rate > 0
