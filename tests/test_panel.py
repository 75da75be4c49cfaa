"""The task panel's statistics (effect size, its interval, Holm's correction, the gain generation)
against hand-computed values, and a two-task study end to end: per-task reports and the panel's
table and figure, made again by `voxtai plot` from the study's files alone."""

import numpy as np
import pytest
from typer.testing import CliRunner

from voxtai.analysis.panel import PanelRow, effect_interval, effect_size, gain_generation, holm
from voxtai.cli import app


def test_effect_size_is_the_probability_of_a_win_with_ties_halved():
    assert effect_size([3, 4], [1, 2]) == 1.0 and effect_size([1, 2], [3, 4]) == 0.0
    assert effect_size([1, 2], [1, 2]) == 0.5
    assert effect_size([2], [1, 2, 3]) == pytest.approx(0.5)  # one win, one tie, one loss
    lo, hi = effect_interval(np.arange(20) + 5.0, np.arange(20.0))
    assert 0.5 < lo < effect_size(np.arange(20) + 5.0, np.arange(20.0)) < hi <= 1.0


def test_holm_steps_down_and_keeps_order():
    assert holm([0.01, 0.04, 0.03, float("nan")])[:3] == pytest.approx([0.03, 0.06, 0.06])
    assert np.isnan(holm([0.01, float("nan")])[1]) and holm([0.5, 0.9]) == [1.0, 1.0]


def test_gain_generation_and_verdicts():
    curves = np.array([[0.0, 0.5, 0.8, 1.0], [1.0, 1.0, 1.0, 3.0]])
    assert gain_generation(curves).tolist() == [2.0, 3.0]
    better = PanelRow("T", "champions", np.arange(20) + 30.0, np.arange(20.0))
    assert better.verdict == "modular better" and better.effect == 1.0
    better.holm_p = 0.06  # the same p, undone by the correction across tasks
    assert better.verdict == "modular better (not after Holm)"
    faster = PanelRow("T", "gain", np.arange(20.0), np.arange(20) + 30.0, lower_is_better=True)
    assert faster.verdict == "modular better"
    same = PanelRow("T", "champions", np.full(20, 2.0), np.full(20, 2.0))
    assert same.verdict.startswith("unfit")
    close = PanelRow("T", "champions", 100 + np.linspace(-1, 1, 20), 100 + np.linspace(-1, 1, 20)[::-1] + 0.01)
    assert close.verdict.startswith("comparable")


PANEL = """
controllers = ["modular", "global"]
tasks = ["Climber-v0", "Jumper-v0"]
[coopt]
reps = 3
generations = 1
population = 4
"""


@pytest.mark.slow  # two tasks' episodes, one env step at a time, and their gaits rendered: about 45 s
@pytest.mark.usefixtures("kernel_cache")
def test_a_two_task_study_answers_per_task_and_across_and_replots_the_same(tmp_path):
    config = tmp_path / "panel.toml"
    config.write_text(PANEL)
    out = tmp_path / "study"
    result = CliRunner().invoke(app, ["study", "--config", str(config), "--out", str(out)])
    assert result.exit_code == 0, result.output
    for task in ("Climber-v0", "Jumper-v0"):
        assert (out / task / "report.md").exists() and (out / task / "figures" / "fig3_coopt.png").exists()
    table = (out / "panel.md").read_text()
    # the champions and the gain (one generation has no half way); and the body share of successful mutations
    assert table.count("| Climber-v0 |") == 3 and table.count("| Jumper-v0 |") == 3
    assert "| 3 vs 3 |" in table and (out / "figures" / "panel_effects.png").exists()
    again = tmp_path / "again"
    result = CliRunner().invoke(app, ["plot", str(out), "--out", str(again)])
    assert result.exit_code == 0, result.output
    assert (again / "panel.md").read_text() == table and (again / "panel.csv").read_bytes() == (out / "panel.csv").read_bytes()
    assert (again / "Jumper-v0" / "report.md").read_bytes() == (out / "Jumper-v0" / "report.md").read_bytes()
    # Published with a Walker-v0 study committed elsewhere as its reference: the copy keeps the
    # per-task reports and figures and the panel's table, and its replot reads the reference where it lies.
    walker = tmp_path / "walker.toml"
    walker.write_text(PANEL.replace('tasks = ["Climber-v0", "Jumper-v0"]', ""))
    result = CliRunner().invoke(app, ["study", "--config", str(walker), "--out", str(tmp_path / "repro")])
    assert result.exit_code == 0, result.output
    published = tmp_path / "results" / "tasks"
    references = [str(tmp_path / "repro" / f"coopt-{c}") for c in ("modular", "global")]
    result = CliRunner().invoke(app, ["publish", str(out), "--out", str(published),
                                      *(a for r in references for a in ("--reference", r))])
    assert result.exit_code == 0, result.output
    assert (published / "references.toml").read_text().endswith(
        'runs = ["../../repro/coopt-modular", "../../repro/coopt-global"]\n')
    assert (published / "Climber-v0" / "report.md").exists() and (published / "figures" / "panel_effects.png").exists()
    assert (published / "Jumper-v0" / "figures" / "fig3_coopt.png").exists()
    replot = tmp_path / "replot"
    result = CliRunner().invoke(app, ["plot", str(published), "--out", str(replot)])
    assert result.exit_code == 0, result.output
    assert "6 run(s)" in result.output and not (replot / "Walker-v0").exists()  # the reference in the panel only
    with_walker = (replot / "panel.md").read_text()
    assert with_walker.count("| Walker-v0 |") == with_walker.count("| Climber-v0 |") == 3
    # the copy's own panel is made again with its reference, so that it reads as its replot does
    for name in ("panel.md", "panel.csv"):
        assert (published / name).read_bytes() == (replot / name).read_bytes(), name
    direct = tmp_path / "direct"
    result = CliRunner().invoke(app, ["plot", str(out), *references, "--out", str(direct)])
    assert result.exit_code == 0, result.output
    assert (direct / "panel.md").read_text() == with_walker
    result = CliRunner().invoke(app, ["publish", str(out), "--out", str(tmp_path / "bad"), "--reference", str(out)])
    assert result.exit_code == 1 and "not a run directory" in result.output
