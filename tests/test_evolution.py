import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from voxtai.cli import app
from voxtai.evolve.config import RunConfig, from_dict, load_config
from voxtai.errors import VoxtaiError
from voxtai.evolve.evolution import BODY, CONTROLLER, RANDOM, Evolution, Repetition
from voxtai.runs.runner import Run

SMALL = dict(episode_steps=30, save_every=2, checkpoint_every=1)


def _rows(path, rep=None):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return [r for r in rows if rep is None or r["rep"] == str(rep)]


def _strip_rep(rows):
    return [{k: v for k, v in r.items() if k != "rep"} for r in rows]


def test_ages_and_offspring_bookkeeping():
    evo = Evolution(RunConfig(experiment="coopt", episode_steps=20))
    rep = Repetition.start(0, 1)
    first = evo.initial(rep)
    evo.evaluate([first])
    rep.members = first
    assert all(m.age == 0 and m.kind == RANDOM and m.parent == -1 for m in first)
    new = evo.ask(rep, 1)
    assert len(new) == 17 and new[-1].kind == RANDOM
    assert [m.parent for m in new[:16]] == [m.id for m in first]  # one child per parent, in order
    assert {m.kind for m in new[:16]} <= {BODY, CONTROLLER}
    for child, parent in zip(new[:16], first):
        if child.kind == BODY:
            assert child.genome is parent.genome and not np.array_equal(child.body, parent.body)
        else:
            assert np.array_equal(child.body, parent.body) and not (child.genome == parent.genome).all()
    evo.evaluate([new])
    survived = evo.tell(rep, new)
    assert len(rep.members) == 16 and sum(survived) == sum(m.born == 1 for m in rep.members)
    assert all(m.age == 1 for m in rep.members)  # children start at 0, the initial ones were 0 too
    best = max(first + new, key=lambda m: m.fitness)
    assert rep.members[0] is best
    again = evo.ask(rep, 2)
    evo.evaluate([again])
    evo.tell(rep, again)
    assert all(m.age == (2 if m.born < 2 else 1) for m in rep.members)


def test_fixed_runs_only_mutate_controllers(tmp_path):
    cfg = RunConfig(experiment="fixed", bodies=["worm"], reps=1, generations=2, **SMALL)
    Run.create(tmp_path / "f", cfg).run()
    kinds = {r["mutation"] for r in _rows(tmp_path / "f" / "genealogy.csv")}
    assert kinds == {RANDOM, CONTROLLER}


def test_repetition_3_alone_equals_repetition_3_of_4(tmp_path):
    Run.create(tmp_path / "four", RunConfig(reps=4, generations=3, seed=1, **SMALL)).run()
    Run.create(tmp_path / "one", RunConfig(reps=1, generations=3, seed=4, **SMALL)).run()
    for name in ("fitness.csv", "genealogy.csv"):
        assert _strip_rep(_rows(tmp_path / "four" / name, 3)) == _strip_rep(_rows(tmp_path / "one" / name, 0))
    a = np.load(tmp_path / "four" / "final" / "rep003.npz")
    b = np.load(tmp_path / "one" / "final" / "rep000.npz")
    assert np.array_equal(a["genomes"], b["genomes"]) and np.array_equal(a["bodies"], b["bodies"])


def _same_outputs(a: Path, b: Path):
    for name in ("fitness.csv", "genealogy.csv", "config.toml", "FINISHED"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    for sub in ("genomes", "final"):
        names = sorted(p.name for p in (a / sub).iterdir())
        assert names == sorted(p.name for p in (b / sub).iterdir())
        for n in names:
            x, y = np.load(a / sub / n), np.load(b / sub / n)
            assert x.files == y.files and all(np.array_equal(x[k], y[k]) for k in x.files), n


@pytest.mark.usefixtures("kernel_cache")
def test_killed_run_resumes_bit_exactly(tmp_path):
    config = tmp_path / "small.toml"
    config.write_text('experiment = "coopt"\nreps = 2\ngenerations = 16\nseed = 3\nepisode_steps = 30\n'
                      'save_every = 2\ncheckpoint_every = 2\n')
    Run.create(tmp_path / "whole", load_config(config)).run()
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "voxtai", "coopt", "--config", str(config), "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env={**os.environ})
    deadline = time.time() + 120
    while time.time() < deadline:  # wait until a later generation than the first checkpoint ran
        if (out / "fitness.csv").exists() and len((out / "fitness.csv").read_text().splitlines()) >= 1 + 2 * 5:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (out / "FINISHED").exists(), "the run finished before it could be killed"
    result = CliRunner().invoke(app, ["coopt", "--out", str(out), "--resume"])
    assert result.exit_code == 0, result.output
    _same_outputs(out, tmp_path / "whole")
    progress = [line for line in result.output.splitlines() if "robot-steps/s" in line]
    assert "s/gen" not in progress[0] and "s/gen" in progress[-1]  # no rate before a generation was timed
    again = CliRunner().invoke(app, ["coopt", "--out", str(out), "--resume"])
    assert again.exit_code == 0 and "already finished" in again.output


def test_smoke_coopt_improves_best_fitness(tmp_path):
    Run.create(tmp_path / "s", RunConfig(reps=2, generations=8, seed=1, episode_steps=100)).run()
    rows = _rows(tmp_path / "s" / "fitness.csv")
    for rep in ("0", "1"):
        best = [float(r["best"]) for r in rows if r["rep"] == rep]
        assert len(best) == 9
        assert all(b2 >= b1 for b1, b2 in zip(best, best[1:]))  # elitism
        assert best[-1] > best[0]


def test_config_errors_name_the_key(tmp_path):
    with pytest.raises(VoxtaiError, match="unknown key.*generatons"):
        from_dict({"generatons": 3})
    with pytest.raises(VoxtaiError, match="reps = 'many': expected int"):
        from_dict({"reps": "many"})
    with pytest.raises(VoxtaiError, match="mc_ratio"):
        from_dict({"mc_ratio": 1.5})
    with pytest.raises(VoxtaiError, match="needs at least one body"):
        from_dict({"experiment": "fixed"})
    Run.create(tmp_path / "x", RunConfig(generations=1, **SMALL))
    with pytest.raises(VoxtaiError, match="not empty"):
        Run.create(tmp_path / "x", RunConfig(generations=1, **SMALL))
    result = CliRunner().invoke(app, ["coopt", "--out", str(tmp_path / "x"), "--resume", "--reps", "7"])
    assert result.exit_code == 1 and "--reps" in result.output
    result = CliRunner().invoke(app, ["fixed", "--body", "blob", "--reps", "1"])
    assert result.exit_code == 1 and "blob" in result.output


def test_progress_lines_give_the_recent_rate_not_the_average_since_the_start():
    from voxtai.cli import RATE_WINDOW_S, RecentRate

    rate = RecentRate(0.0, 0)
    t, g = 0.0, 0
    while t < 3600:  # an hour at 60 s a generation (a busy machine), a line a minute
        t, g = t + 60, g + 1
        rate.add(t, g)
    for _ in range(20):  # then 20 minutes at 15 s a generation
        t, g = t + 60, g + 4
        last = rate.add(t, g)
    assert last == 15.0 and t - rate.samples[0][0] >= RATE_WINDOW_S
    assert RecentRate(0.0, 5).add(60.0, 5) is None  # no generation has passed: no rate yet
