from typer.testing import CliRunner

from voxtai.cli import app

TINY = """
controllers = ["modular", "global"]
[coopt]
reps = 2
generations = 2
episode_steps = 30
save_every = 1
[fixed]
bodies = ["worm"]
reps = 2
generations = 1
episode_steps = 30
[joint]
reps = 1
generations = 1
episode_steps = 30
[transfer]
distances = [1]
neighbours = 2
generations = [1, 2]
"""


def test_tiny_study_end_to_end_then_nothing_to_redo(tmp_path):
    config = tmp_path / "tiny.toml"
    config.write_text(TINY)
    out = tmp_path / "study"
    result = CliRunner().invoke(app, ["study", "--config", str(config), "--out", str(out)])
    assert result.exit_code == 0, result.output
    for name in ("coopt-modular", "coopt-global", "fixed-worm-modular", "fixed-worm-global", "joint-modular",
                 "joint-global"):
        assert (out / name / "FINISHED").exists(), name
    rows = (out / "transfer" / "transfer.csv").read_text().splitlines()
    assert len(rows) == 1 + (2 * 2 * 2 + 2 * 2) * 2  # coopt: 2 reps x 2 gens x 2 ctrl; fixed: 2 reps x 2 ctrl
    for stem in ("fig3_coopt", "fig6_fixed", "fig7_joint", "fig8_transfer_fixed", "fig9_transfer_coopt",
                 "fig10_mutations", "fig4_gaits"):
        assert (out / "figures" / f"{stem}.png").exists(), stem
    assert (out / "report.md").exists() and (out / "report.csv").exists()
    again = CliRunner().invoke(app, ["study", "--config", str(config), "--out", str(out)])
    assert again.exit_code == 0 and again.output.count("finished earlier, skipped") == 6


def test_study_config_errors(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[coopt]\nreps = 1\ngenerationz = 2\n")
    result = CliRunner().invoke(app, ["study", "--config", str(bad), "--out", str(tmp_path / "o")])
    assert result.exit_code == 1 and "generationz" in result.output
    bad.write_text("controllers = ['hybrid']\n")
    result = CliRunner().invoke(app, ["study", "--config", str(bad), "--out", str(tmp_path / "o")])
    assert result.exit_code == 1 and "controllers" in result.output
