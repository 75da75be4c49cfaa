from pathlib import Path

import pytest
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


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory):
    """(study file, study directory) of the tiny study, run once."""
    root = tmp_path_factory.mktemp("tiny")
    config = root / "tiny.toml"
    config.write_text(TINY)
    out = root / "study"
    result = CliRunner().invoke(app, ["study", "--config", str(config), "--out", str(out)])
    assert result.exit_code == 0, result.output
    (root / "study.log").write_text(result.output)
    return config, out


def test_tiny_study_end_to_end_then_nothing_to_redo(tiny_study):
    config, out = tiny_study
    for name in ("coopt-modular", "coopt-global", "fixed-worm-modular", "fixed-worm-global", "joint-modular",
                 "joint-global"):
        assert (out / name / "FINISHED").exists(), name
    rows = (out / "transfer" / "transfer.csv").read_text().splitlines()
    assert len(rows) == 1 + (2 * 2 * 2 + 2 * 2) * 2  # coopt: 2 reps x 2 gens x 2 ctrl; fixed: 2 reps x 2 ctrl
    for stem in ("fig3_coopt", "fig6_fixed", "fig7_joint", "fig8_transfer_fixed", "fig9_transfer_coopt",
                 "fig10_mutations", "fig4_gaits"):
        assert (out / "figures" / f"{stem}.png").exists(), stem
    assert (out / "report.md").exists() and (out / "report.csv").exists() and (out / "claims.md").exists()
    log = (out.parent / "study.log").read_text()  # the transfer announces its slices of sources
    assert "transfer (coopt): 8/8 sources" in log and "transfer (fixed): 4/4 sources" in log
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


@pytest.mark.parametrize("text, message", [
    ('tasks = "UpStepper-v0"\n[coopt]\n', "give a non-empty list of names"),
    ("tasks = []\n[coopt]\n", "give a non-empty list of names"),
    ('tasks = ["UpStepper-v0", "UpStepper-v0"]\n[coopt]\n', "UpStepper-v0 is listed twice"),
    ('controllers = ["modular", "global", "modular"]\n[coopt]\n', "modular is listed twice"),
    ('[fixed]\nbodies = ["biped", "worm", "biped"]\n', "biped is listed twice"),
    ("[fixed]\nbodies = 3\n", "give a non-empty list of body names"),
    ('[fixed]\nbodies = "biped"\n', "give a non-empty list of body names"),
    ("[fixed]\nbodies = []\n", "give a non-empty list of body names"),
    ("coopt = 3\n", "coopt must be a section ([coopt]), not a value"),
])
def test_a_study_that_would_make_a_run_twice_or_names_no_list_is_refused_in_one_line(tmp_path, text, message):
    """Two runs of one name would share one directory."""
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    result = CliRunner().invoke(app, ["study", "--config", str(bad), "--out", str(tmp_path / "o")])
    assert result.exit_code == 1 and message in result.output
    assert "Traceback" not in result.output and not (tmp_path / "o").exists()


def test_a_published_study_plots_to_the_same_report(tiny_study, tmp_path):
    _, out = tiny_study
    published = tmp_path / "published"
    result = CliRunner().invoke(app, ["publish", str(out), "--out", str(published)])
    assert result.exit_code == 0, result.output
    assert not list(published.rglob("checkpoint*")) and list(published.rglob("genealogy.csv.xz"))
    assert not list(published.rglob("genealogy.csv"))
    runs = {line.split(",")[0] for line in (published / "transfer" / "transfer.csv").read_text().splitlines()[1:]}
    assert runs == {"coopt-modular", "coopt-global", "fixed-worm-modular", "fixed-worm-global"}  # no machine paths
    replot = tmp_path / "replot"
    result = CliRunner().invoke(app, ["plot", str(published), "--out", str(replot)])
    assert result.exit_code == 0, result.output
    for name in ("report.csv", "claims.csv"):
        assert (replot / name).read_text() == (out / name).read_text() == (published / name).read_text()
    assert (replot / "fig4_gaits.png").exists() and (replot / "fig9_transfer_coopt.png").exists()


def test_an_unfinished_study_carried_to_a_fresh_machine_finishes_to_the_same_report(tiny_study, tmp_path):
    """What has finished travels (--unfinished), the rest runs again there, and the result is the same."""
    import shutil

    config, out = tiny_study
    study = tmp_path / "study"
    shutil.copytree(out, study)
    (study / "fixed-worm-global" / "FINISHED").unlink()  # as if it were still running
    for name in ("transfer/transfer.csv", "report.md", "report.csv", "claims.md", "claims.csv"):
        (study / name).unlink()
    shutil.rmtree(study / "transfer" / "fixed")
    shutil.rmtree(study / "figures")
    carry = tmp_path / "carry"
    result = CliRunner().invoke(app, ["publish", str(study), "--out", str(carry), "--unfinished",
                                      "--generation", "1", "--generation", "2"])
    assert result.exit_code == 0, result.output
    assert (carry / "fixed-worm-modular" / "FINISHED").exists()  # the unfinished run travels as its logs
    assert not (carry / "fixed-worm-global" / "FINISHED").exists() and (carry / "fixed-worm-global" / "fitness.csv").exists()
    assert (carry / "transfer" / "coopt" / "parts" / "sources0000.csv").exists()
    assert sorted(p.name for p in (carry / "coopt-global" / "genomes").iterdir()) == [
        "rep000_gen00001.npz", "rep000_gen00002.npz", "rep001_gen00001.npz", "rep001_gen00002.npz"]
    assert not list(carry.rglob("checkpoint*")) and not list(carry.rglob("genealogy.csv"))

    shutil.rmtree(study)
    shutil.copytree(carry, study)  # the fresh machine: the carried copy at the study's own path
    result = CliRunner().invoke(app, ["study", "--config", str(config), "--out", str(study)])
    assert result.exit_code == 0, result.output
    assert result.output.count("finished earlier, skipped") == 5
    for name in ("report.csv", "claims.csv"):
        assert (study / name).read_text() == (out / name).read_text(), name
    published = tmp_path / "published"
    result = CliRunner().invoke(app, ["publish", str(study), "--out", str(published)])
    assert result.exit_code == 0, result.output
    assert (published / "coopt-global" / "genealogy.csv.xz").read_bytes() == (
        carry / "coopt-global" / "genealogy.csv.xz").read_bytes()


def test_a_study_whose_generations_grew_carries_its_runs_on_and_redoes_a_stale_transfer(tiny_study, tmp_path):
    import shutil

    config, out = tiny_study
    study = tmp_path / "study"
    shutil.copytree(out, study)
    grown = tmp_path / "grown.toml"
    grown.write_text(TINY.replace("[coopt]\nreps = 2\ngenerations = 2", "[coopt]\nreps = 2\ngenerations = 3")
                     .replace("generations = [1, 2]", "generations = [1, 3]"))
    result = CliRunner().invoke(app, ["study", "--config", str(grown), "--out", str(study)])
    assert result.exit_code == 0, result.output
    assert "coopt-modular: carried from 2 to 3 generations" in result.output
    said = " ".join(result.output.split())  # rich wraps long lines
    assert "making it again, keeping the rows of the 8 sources it holds" in said  # generation 1's and the fixed runs'
    assert result.output.count("finished earlier, skipped") == 4
    for run in ("coopt-modular", "coopt-global"):
        rows = (study / run / "fitness.csv").read_text().splitlines()
        assert len(rows) == 1 + 2 * 4 and rows[:7] == (out / run / "fitness.csv").read_text().splitlines(), run
    table = (study / "transfer" / "transfer.csv").read_text()
    assert ",3,modular," in table and ",2,modular," not in table
    before = (out / "transfer" / "transfer.csv").read_text().replace(f"{out}/", "").splitlines()
    kept = [line for line in before if ",1,modular," in line or ",1,global," in line]  # fixed runs: generation 1
    assert len(kept) == 8 * 2 and set(kept) <= set(table.replace(f"{study}/", "").splitlines())
    reseeded = tmp_path / "reseeded.toml"
    reseeded.write_text(grown.read_text().replace("generations = [1, 3]", "generations = [1, 3]\nseed = 5"))
    result = CliRunner().invoke(app, ["study", "--config", str(reseeded), "--out", str(study)])
    assert result.exit_code == 0 and "keeping the rows of the 0 sources it holds" in " ".join(result.output.split())
    shrunk = tmp_path / "shrunk.toml"
    shrunk.write_text(TINY.replace("[coopt]\nreps = 2\ngenerations = 2", "[coopt]\nreps = 2\ngenerations = 1")
                      .replace("generations = [1, 2]", "generations = [1]"))
    result = CliRunner().invoke(app, ["study", "--config", str(shrunk), "--out", str(study)])
    assert result.exit_code == 1 and "holds 3 generations" in result.output and "never cut" in result.output


def test_a_damaged_previous_transfer_table_is_set_aside_and_the_study_finishes_as_a_fresh_one(tiny_study, tmp_path):
    """As a study killed while it made its table again leaves it, with previous.csv's bytes lost."""
    import re
    import shutil

    import numpy as np

    config, fresh = tiny_study
    study = tmp_path / "study"
    shutil.copytree(fresh, study)
    table = study / "transfer" / "transfer.csv"
    table.unlink()
    (study / "transfer" / "previous.csv").write_bytes(np.random.default_rng(0).bytes(4096))
    result = CliRunner().invoke(app, ["study", "--config", str(config), "--out", str(study)])
    assert result.exit_code == 0, result.output
    said = "".join(result.output.split())  # rich wraps long lines, within paths too
    assert "previous.csv:notareadabletransfertable" in said and "setasideas" in said
    assert (study / "transfer" / "previous.csv.unreadable").exists()
    def runs_by_name(text: str) -> str:  # a table names its runs by path: this study's or the fresh one's
        return re.sub(r"^[^,]*/(?=(coopt|fixed)-)", "", text, flags=re.M)

    assert runs_by_name(table.read_text()) == runs_by_name((fresh / "transfer" / "transfer.csv").read_text())


def test_transfer_rows_of_another_arithmetic_are_never_kept(tiny_study, tmp_path):
    from voxtai.experiments.transfer import kept_rows, load_sources, rows_by_source

    _, study = tiny_study
    table = study / "transfer" / "transfer.csv"
    sources = load_sources(study / "coopt-modular", [1, 2])

    def kept(path: Path) -> int:
        held = rows_by_source(path)
        return sum(kept_rows(held, s, i, [1], 2, (0, 1), 0) is not None for i, s in enumerate(sources))

    assert kept(table) == len(sources) == 4
    old = tmp_path / "arithmetic-1.csv"  # the same table as arithmetic 1 wrote it: no arithmetic column
    old.write_text("".join(line.rsplit(",", 1)[0] + "\n" for line in table.read_text().splitlines()))
    assert kept(old) == 0


def test_publish_refuses_what_it_cannot_copy(tiny_study, tmp_path):
    _, out = tiny_study
    result = CliRunner().invoke(app, ["publish", str(out), "--out", str(tmp_path / "p"), "--generation", "1"])
    assert result.exit_code == 1 and "--generation goes with --unfinished" in result.output
    running = tmp_path / "running" / "coopt-modular"
    running.mkdir(parents=True)
    (running / "config.toml").write_bytes((out / "coopt-modular" / "config.toml").read_bytes())
    result = CliRunner().invoke(app, ["publish", str(running.parent), "--out", str(tmp_path / "p")])
    assert result.exit_code == 1 and "have not finished" in result.output and "--unfinished" in result.output
    result = CliRunner().invoke(app, ["publish", str(running.parent), "--out", str(tmp_path / "p"), "--unfinished"])
    assert result.exit_code == 1 and "no run has saved a generation yet" in result.output


REPRO = Path(__file__).resolve().parent.parent / "results" / "repro"


@pytest.mark.slow
@pytest.mark.skipif(not (REPRO / "report.csv").exists(), reason="results/repro is committed once the study finishes")
def test_the_committed_reproduction_study_replots_from_its_files_alone(tmp_path):
    result = CliRunner().invoke(app, ["plot", str(REPRO), "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    for name in ("report.csv", "claims.csv"):
        assert (tmp_path / name).read_text() == (REPRO / name).read_text(), name
    committed = {p.name for p in (REPRO / "figures").glob("*.png")}
    assert {"fig3_coopt.png", "fig4_gaits.png", "fig6_fixed.png", "fig8_transfer_fixed.png"} <= committed
    assert committed <= {p.name for p in tmp_path.glob("*.png")}
    assert not list(REPRO.rglob("checkpoint*")) and not list(REPRO.rglob("genealogy.csv"))


TASKS = REPRO.parent / "tasks"


@pytest.mark.slow
@pytest.mark.skipif(not (TASKS / "panel.md").exists(), reason="results/tasks is committed once the study finishes")
def test_the_committed_task_panel_replots_from_its_files_alone(tmp_path):
    """The panel's table, each task's report and claims, byte for byte, and every committed figure;
    the panel is the one the issue asked for: 7 tasks or more besides Walker-v0 (read from
    results/repro), 20 repetitions x 100 generations or more per controller and task."""
    result = CliRunner().invoke(app, ["plot", str(TASKS), "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    tasks = sorted(p.parent.name for p in TASKS.glob("*/report.csv"))
    assert len(tasks) >= 7 and "Walker-v0" not in tasks
    for name in ["panel.md", "panel.csv"] + [f"{t}/{n}" for t in tasks for n in ("report.csv", "claims.csv")]:
        assert (tmp_path / name).read_bytes() == (TASKS / name).read_bytes(), name
    assert "| Walker-v0 | champions, generation " in (TASKS / "panel.md").read_text()  # read from results/repro
    committed = {p.relative_to(TASKS).as_posix().replace("figures/", "") for p in TASKS.rglob("figures/*.png")}
    assert "panel_effects.png" in committed and all(f"{t}/fig3_coopt.png" in committed for t in tasks)
    assert committed <= {p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*.png")}
    for task in tasks:
        for controller in ("modular", "global"):
            lines = (TASKS / task / f"coopt-{controller}" / "fitness.csv").read_text().splitlines()
            assert {line.split(",")[0] for line in lines[1:]} == {str(r) for r in range(20)}
            assert len(lines) - 1 >= 20 * 101, (task, controller)
    assert not list(TASKS.rglob("checkpoint*")) and not list(TASKS.rglob("genealogy.csv"))


def test_the_time_left_of_a_transfer_is_not_fooled_by_slices_kept_from_an_earlier_table(monkeypatch):
    from voxtai import study

    clock = iter([0.0, 0.0, 0.0, 600.0, 1200.0])  # three kept slices at once, then 10 minutes a slice
    monkeypatch.setattr(study.time, "monotonic", lambda: next(clock))
    said = []
    report = study.slice_announcer("transfer (coopt)", said.append)
    for done in (8, 16, 24, 32, 40):
        report(done, 48)
    assert said[-1].endswith("transfer (coopt): 40/48 sources, about 10 min left"), said
