import sys

import numpy as np
import pytest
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
    result = CliRunner().invoke(app, ["bench", "--batch", "4", "--steps", "2", "--precision", "f64",
                                      "--rounds", "2"], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    assert "medians of 2 rounds" in result.output
    row = next(line for line in result.output.splitlines() if line.strip("│ ").startswith("4 "))
    rate = float(row.split("│")[3].replace(",", ""))
    assert rate > 0


def test_episodes_bench_times_the_episodes_and_their_bridge():
    from voxtai.bench import run_episodes_bench

    r = run_episodes_bench(3, "global", "f64", "cpu", steps=12)
    assert r.batch == 3 and r.controller == "global" and r.seconds > 0
    assert 0 < r.robot_steps_per_s <= 3 * 12 / r.seconds + 1e-6  # at most every robot, every step
    assert 0 < r.bridge_share < 1


def test_episodes_bench_warms_up_with_the_launches_the_episodes_make(monkeypatch):
    """One held action (action_repeat steps) first: a one-step warm-up would leave the episodes'
    first launches to load another kernel instance (more steps per launch, another pool choice)."""
    from voxtai import bench
    from voxtai.evolve import episodes

    seen = []
    real = episodes.evaluate
    monkeypatch.setattr(episodes, "evaluate", lambda pop, config: seen.append(config) or real(pop, config))
    bench.run_episodes_bench(2, "global", "f64", "cpu", steps=8)
    assert [c.steps for c in seen] == [seen[1].action_repeat, 8]


def test_bench_against_a_python_without_evogym_fails_in_one_line():
    result = CliRunner().invoke(app, ["bench", "--batch", "2", "--steps", "1", "--precision", "f64",
                                      "--vs-evogym", sys.executable, "--evogym-bodies", "1",
                                      "--evogym-steps", "1"], env={"COLUMNS": "200"})
    assert result.exit_code == 1
    assert "EvoGym run failed" in result.output and "evogym==2.0.0" in result.output
    assert "Traceback" not in result.output


@pytest.mark.parametrize("args, message", [
    (["--batch", str(10**9)], "over the simulator's limit of 131,072"),
    (["--episodes", "--batch", str(10**9)], "over the simulator's limit of 131,072"),
    (["--batch", "2", "--evogym-bodies", str(10**8)], "--evogym-bodies must be 1 to 1,024"),
    (["--batch", "2", "--evogym-steps", "0"], "--evogym-steps positive"),
])
def test_bench_refuses_sizes_it_cannot_run_before_making_a_body(args, message):
    """A billion-robot batch used to start making a billion bodies (episodes: fail in torch)."""
    result = CliRunner().invoke(app, ["bench", *args], env={"COLUMNS": "200"})
    assert result.exit_code == 1 and message in result.output and "Traceback" not in result.output


def test_bench_rejects_zero_rounds():
    result = CliRunner().invoke(app, ["bench", "--batch", "2", "--rounds", "0"])
    assert result.exit_code == 1 and "--rounds" in result.output
