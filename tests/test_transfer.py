import numpy as np
import pytest
from typer.testing import CliRunner

from voxtai.cli import app, expand_multi_value
from voxtai.evolve.config import RunConfig
from voxtai.evolve.mutation import mutate_body
from voxtai.runs.runner import Run
from voxtai.errors import VoxtaiError
from voxtai.experiments import transfer
from voxtai.experiments.transfer import (load_sources, neighbours, rows_by_source, summary, transfer_study, transfer_table,
                                        write_rows)

SMALL = dict(reps=2, generations=2, episode_steps=40, save_every=1, checkpoint_every=1)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    Run.create(root / "coopt", RunConfig(**SMALL)).run()
    Run.create(root / "fixed", RunConfig(experiment="fixed", bodies=["worm"], controller="global", **SMALL)).run()
    return root


def test_neighbours_are_distinct_and_d_mutations_away():
    body = np.array([[0] * 5] * 3 + [[3, 3, 4, 0, 0], [3, 2, 4, 1, 0]])
    for d in (1, 3):
        found = neighbours(body, d, 20, np.random.default_rng([7, d]))
        assert len(found) == 20
        keys = {b.tobytes() for b in found}
        assert len(keys) == 20 and body.tobytes() not in keys
        # Replaying the same generator by hand: each neighbour is d chained mutations.
        rng = np.random.default_rng([7, d])
        replay = []
        while len(replay) < 20:
            b = body
            for _ in range(d):
                b = mutate_body(b, rng)
            if b.tobytes() != body.tobytes() and b.tobytes() not in {x.tobytes() for x in replay}:
                replay.append(b)
        assert all(np.array_equal(a, b) for a, b in zip(found, replay))


def test_zero_and_one_shot_on_real_runs(runs):
    sources = load_sources(runs / "coopt") + load_sources(runs / "fixed")
    assert len(sources) == 4 and all(s.generation == 2 for s in sources)
    rows = transfer_study(sources, [1, 2], count=3, seed=1)
    assert len(rows) == 4 * 2 * 3
    for r in rows:
        assert r["f_one"] >= r["f_zero"]  # the one-shot best includes the unmutated controller
        assert r["neighbour_body"] != r["source_body"]
    again = transfer_study(sources, [1, 2], count=3, seed=1)
    assert again == rows  # seeded and reproducible
    table = summary(rows)
    assert set(table) == {("modular", 1), ("modular", 2), ("global", 1), ("global", 2)}


def test_transfer_to_own_body_changes_nothing(runs):
    sources = [s for s in load_sources(runs / "fixed") if s.fitness > 0] or load_sources(runs / "fixed")
    rows = transfer_study(sources, [0], count=20, seed=0, shots=(0,))
    for r in rows:
        assert r["f_zero"] == r["f_original"]
        if r["f_original"] > 0:
            assert r["rel_zero"] == 0.0


def test_batch_size_does_not_change_results(runs):
    sources = load_sources(runs / "coopt")
    big = transfer_study(sources, [1], count=4, seed=2)
    small = transfer_study(sources, [1], count=4, seed=2, max_batch=17)
    assert big == small


def test_a_killed_transfer_table_resumes_from_its_finished_slices(runs, tmp_path, monkeypatch):
    sources = load_sources(runs / "coopt") + load_sources(runs / "fixed")
    monkeypatch.setattr(transfer, "SLICE_SOURCES", 1)
    whole = tmp_path / "whole.csv"
    write_rows(whole, transfer_study(sources, [1], count=2, seed=4))
    calls = []

    def killed_in_third_slice(done, total):
        calls.append(done)
        if len(calls) == 3:
            raise KeyboardInterrupt

    table = tmp_path / "table.csv"
    with pytest.raises(KeyboardInterrupt):
        transfer_table(sources, [1], 2, (0, 1), 4, table, progress=killed_in_third_slice)
    slices = tmp_path / "table.csv.slices"
    assert sorted(p.name for p in slices.glob("sources*.csv")) == ["sources00000-00001.csv", "sources00001-00002.csv"]
    with pytest.raises(VoxtaiError, match="other sources or settings"):
        transfer_table(sources, [1], 2, (0, 1), 5, table)  # another seed must not reuse them
    calls.clear()
    transfer_table(sources, [1], 2, (0, 1), 4, table, progress=lambda done, total: calls.append(done))
    assert calls == [3.0, 4.0]  # only the two unfinished slices ran
    assert table.read_text() == whole.read_text() and not slices.exists()


def test_a_table_made_again_evaluates_only_the_sources_an_earlier_table_lacks(runs, tmp_path, monkeypatch):
    """What a study does when a run grew: the rows of a source the earlier table holds at the same
    index are kept, and the table is byte for byte the one made from scratch."""
    sources = load_sources(runs / "coopt", [1, 2]) + load_sources(runs / "fixed")
    whole = tmp_path / "whole.csv"
    transfer_table(sources, [1, 2], 2, (0, 1), 3, whole)
    earlier = rows_by_source(whole)
    del earlier[(str(sources[2].run), sources[2].rep, sources[2].generation)]  # kept, evaluated, kept
    evaluated = []
    real = transfer.evaluate
    monkeypatch.setattr(transfer, "evaluate", lambda batch, config: evaluated.append(len(batch)) or real(batch, config))
    again = tmp_path / "again.csv"
    transfer_table(sources, [1, 2], 2, (0, 1), 3, again, previous=earlier)
    assert again.read_bytes() == whole.read_bytes()
    assert len(sources) == 6 and sum(evaluated) == 1 * 2 * 2 * (1 + transfer.ONE_SHOT_CHILDREN)
    evaluated.clear()
    transfer_table(sources, [1, 2], 2, (0, 1), 4, tmp_path / "reseeded.csv", previous=rows_by_source(whole))
    assert sum(evaluated) == 6 * 2 * 2 * (1 + transfer.ONE_SHOT_CHILDREN)  # other neighbours drawn: nothing kept


def test_cli_transfer_and_errors(runs, tmp_path):
    args = expand_multi_value(["transfer", str(runs / "coopt"), "--distance", "1", "2", "--neighbours", "2",
                               "--out", str(tmp_path)])
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    lines = (tmp_path / "transfer.csv").read_text().splitlines()
    assert len(lines) == 1 + 2 * 2 * 2
    for bad, message in ((["transfer", str(tmp_path), "--distance", "1"], "not a voxtai run"),
                         (["transfer", str(runs / "coopt"), "--generation", "9"], "not saved"),
                         (["transfer", str(runs / "coopt"), "--distance", "0"], "takes 1..1000")):
        result = CliRunner().invoke(app, bad)
        assert result.exit_code == 1 and message in result.output, result.output


def test_multi_value_options_expand():
    assert expand_multi_value(["transfer", "r", "--distance", "1", "2", "3", "--out", "x"]) == [
        "transfer", "r", "--distance", "1", "--distance", "2", "--distance", "3", "--out", "x"]
    assert expand_multi_value(["bench", "--precision", "f64", "f32", "--batch", "8"]) == [
        "bench", "--precision", "f64", "--precision", "f32", "--batch", "8"]


def test_a_runs_champions_reproduce_their_logged_fitness_on_the_machine_that_ran_it(runs, monkeypatch, capsys):
    import re
    import runpy
    from pathlib import Path

    script = Path(__file__).resolve().parent.parent / "scripts" / "champions_here.py"
    monkeypatch.setattr("sys.argv", ["champions_here.py", str(runs / "coopt"), "--born-by", "1"])
    with pytest.raises(SystemExit) as done:
        runpy.run_path(str(script), run_name="__main__")
    said = capsys.readouterr().out
    counts = re.findall(r"champions born (?:by|after) generation 1: (\d+) of (\d+) reproduce", said)
    assert done.value.code == 0 and all(a == b for a, b in counts), said
    assert sum(int(b) for _, b in counts) == 2 * 3, said  # 2 repetitions x generations 0, 1 and 2
