"""Figures and the statistics report from small synthetic result files with known statistics."""

import csv

import numpy as np
import pytest
import torch
from scipy import stats as sps
from typer.testing import CliRunner

from voxtai.sim.body import named_body
from voxtai.cli import app
from voxtai.evolve.config import RunConfig, to_toml
from voxtai.control.controllers import Architecture
from voxtai.analysis import figures
from voxtai.analysis.render import frame_indices, gait_strip, record_gait
from voxtai.evolve.episodes import task_architecture
from voxtai.sim.worlds import load_world
from voxtai.analysis.results import find_runs, load_transfer
from voxtai.analysis.claims import claims, write_claims
from voxtai.analysis.stats import body_shares, convergence_generation, plateau_share, report

MODULAR = np.array([9.0, 10.5, 11.0, 12.0, 10.0, 11.5])
GLOBAL = np.array([8.0, 9.5, 9.0, 10.0, 7.5, 9.9])


def _write_run(path, config, finals, gens=20, genealogy=None):
    path.mkdir(parents=True)
    (path / "config.toml").write_text(to_toml(config))
    with open(path / "fitness.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["rep", "gen", "best", "mean", "median"])
        for rep, final in enumerate(finals):
            for g in range(gens + 1):
                best = final * min(1.0, (g + 1) / (gens / 2))  # reaches the final value at gens/2 - 1
                w.writerow([rep, g, best, best / 2, best / 2])
    with open(path / "genealogy.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["rep", "gen", "id", "parent", "mutation", "fitness", "parent_fitness", "survived", "body",
                    "body_fitness"])
        for row in genealogy or []:
            w.writerow(row)


# Lineage 0 <- 1 (body, better) <- 2 (controller, worse) <- 3 (body, better); plus 4 (controller, better).
GENEALOGY = [[0, 0, 0, -1, "random", 1.0, "nan", 1, "", ""], [0, 1, 1, 0, "body", 2.0, 1.0, 1, "", ""],
             [0, 2, 2, 1, "controller", 1.5, 2.0, 1, "", ""], [0, 3, 3, 2, "body", 5.0, 1.5, 1, "", ""],
             [0, 3, 4, 0, "controller", 1.2, 1.0, 0, "", ""]]


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    root = tmp_path_factory.mktemp("synthetic")
    for c, finals in (("modular", MODULAR), ("global", GLOBAL)):
        _write_run(root / f"coopt-{c}", RunConfig(controller=c, reps=6, generations=20), finals,
                   genealogy=GENEALOGY)
        _write_run(root / f"fixed-worm-{c}", RunConfig(experiment="fixed", bodies=["worm"], controller=c,
                                                       reps=6, generations=20), finals - 5)
        _write_run(root / f"joint-{c}", RunConfig(experiment="fixed", controller=c, reps=6, generations=20,
                                                  bodies=["biped", "worm", "triped", "block"]), finals / 10)
    rows = []
    for c, shift in (("modular", 0.0), ("global", -0.3)):
        for src, run in (("coopt", root / f"coopt-{c}"), ("fixed", root / f"fixed-worm-{c}")):
            for d in (1, 2):
                for k in range(8):
                    rel = -0.1 * d + shift - 0.01 * k
                    rows.append([str(run), 0, 20, c, "33333", d, k, "33330", 1.0, 1 + rel, 1 + rel / 2, rel, rel / 2])
    (root / "transfer").mkdir()
    with open(root / "transfer" / "transfer.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["run", "rep", "generation", "controller", "source_body", "distance", "neighbour",
                    "neighbour_body", "f_original", "f_zero", "f_one", "rel_zero", "rel_one"])
        w.writerows(rows)
    return root


def _cell(rows, group, metric):
    return next(r for r in rows if r.group == group and r.metric == metric)


def test_report_matches_scipy_on_the_same_arrays(results):
    runs, tables = find_runs([results])
    assert {r.group for r in runs} == {"coopt", "fixed:worm", "joint"}
    rows = report(runs, [r for t in tables for r in load_transfer(t)])
    mean = _cell(rows, "coopt", "champion mean")
    assert float(mean.modular) == pytest.approx(MODULAR.mean(), rel=1e-3)
    assert float(mean.global_) == pytest.approx(GLOBAL.mean(), rel=1e-3)
    assert float(mean.p_value) == pytest.approx(sps.ranksums(MODULAR, GLOBAL).pvalue, rel=1e-3)
    assert "10.42" in mean.paper
    iqr = _cell(rows, "coopt", "champion IQR").modular
    assert iqr == f"[{np.percentile(MODULAR, 25):.4g}, {np.percentile(MODULAR, 75):.4g}]"
    fixed = _cell(rows, "fixed:worm", "champion mean")
    assert float(fixed.p_value) == pytest.approx(sps.ranksums(MODULAR - 5, GLOBAL - 5).pvalue, rel=1e-3)
    conv = _cell(rows, "coopt", "mean generation to 80 % of final")
    assert float(conv.modular) == 7.0  # (g + 1) / 10 >= 0.8 first at g = 7
    zero = _cell(rows, "coopt gen 20", "d = 2: zero-shot relative change")
    assert float(zero.modular) == pytest.approx(-0.235, abs=1e-9)
    assert float(zero.p_value) < 0.05


def test_statistics_helpers():
    curves = np.array([[0.0, 1.0, 2.0, 2.0], [1.0, 1.0, 1.0, 4.0]])
    assert convergence_generation(curves, 0.9).tolist() == [2.0, 3.0]
    assert plateau_share(curves) == 0.0  # window shrinks to the whole run: both improved by > 0.1


def test_body_shares_walk_the_champion_lineage(results):
    runs, _ = find_runs([results / "coopt-modular"])
    lineage, population = body_shares(runs[0])
    # Champion 3: links 3 (body, success), 2 (controller, failure), 1 (body, success) -> 2 of 2 body.
    assert lineage.tolist() == [1.0]
    # Successful children: 1 (body), 3 (body), 4 (controller) -> 2/3.
    assert population.tolist() == [pytest.approx(2 / 3)]
    # To generation 2 (a longer run read at a shorter one's length): champion 1, born in generation
    # 1 (body, success); successful children 1 only.
    assert [s.tolist() for s in body_shares(runs[0], last=2)] == [[1.0], [1.0]]
    lineage, population = body_shares(runs[0], last=0)  # the random founder: no mutation yet
    assert np.isnan(lineage).all() and np.isnan(population).all()


def test_plot_writes_every_figure_as_png_and_pdf(results, tmp_path):
    result = CliRunner().invoke(app, ["plot", str(results), "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    for stem in ("fig3_coopt", "fig6_fixed", "fig7_joint", "fig8_transfer_fixed", "fig9_transfer_coopt",
                 "fig10_mutations"):
        for ext in ("png", "pdf"):
            assert (tmp_path / f"{stem}.{ext}").stat().st_size > 1000, stem
    text = (tmp_path / "report.md").read_text()
    assert "co-optimisation (4.1)" in text and "transfer (4.4)" in text
    assert (tmp_path / "report.csv").read_text().startswith("section,group,metric")
    assert "modular champions fitter (mean), generation 20" in (tmp_path / "claims.md").read_text()


def test_fig3_compares_champions_of_runs_of_different_lengths_at_the_shorter_runs_last_generation(
        tmp_path, monkeypatch):
    """A carried, unfinished study: the modular run logged 20 generations, the global one 6."""
    _write_run(tmp_path / "coopt-modular", RunConfig(controller="modular", reps=6, generations=20), MODULAR)
    _write_run(tmp_path / "coopt-global", RunConfig(controller="global", reps=6, generations=20), GLOBAL, gens=6)
    drawn, boxed = [], []
    monkeypatch.setattr(figures, "_save", lambda fig, out, name: drawn.append(fig) or [])
    monkeypatch.setattr(figures, "_boxes", lambda ax, data, names: boxed.append((data, names)))
    figures.fig3(find_runs([tmp_path])[0], tmp_path)
    assert drawn[0].axes[1].get_title() == "champions, gen 6"
    (data, names), = boxed
    assert names == ["modular", "global"]
    assert np.allclose(data[0], MODULAR * 7 / 10) and np.allclose(data[1], GLOBAL)


def test_gait_strip_frame_count(tmp_path):
    arch = Architecture("modular")
    gait = record_gait(named_body("worm"), "modular", torch.zeros(arch.n_params, dtype=torch.float64), steps=200)
    assert gait.steps.tolist() == list(range(0, 201, 4))
    assert len(frame_indices(gait, 50)) == 5  # steps 0, 50, 100, 150, 200 (nearest recorded)
    assert gait_strip(gait, tmp_path / "strip.png", 50) == 5
    assert (tmp_path / "strip.png").stat().st_size > 1000
    assert gait.task == "Walker-v0"


def test_a_task_gait_carries_its_task_and_terrain():
    arch = task_architecture("modular", "UpStepper-v0")  # the paper's inputs and the floor sight
    gait = record_gait(named_body("worm"), "modular", torch.zeros(arch.n_params, dtype=torch.float64),
                       task="UpStepper-v0")
    assert gait.task == "UpStepper-v0"  # the strip's and the animation's titles name it
    world = load_world("UpStepper-v0")
    assert len(gait.terrain) == sum(len(t.mesh.voxel_points) for t in world.terrain)
    assert gait.terrain[..., 1].max() > 0.5  # the stairs climb above the start's ground
    assert gait.steps[-1] == world.max_episode_steps  # the task's own episode


def test_plot_and_render_errors(tmp_path):
    result = CliRunner().invoke(app, ["plot", str(tmp_path), "--out", str(tmp_path / "o")])
    assert result.exit_code == 1 and "no runs" in result.output
    result = CliRunner().invoke(app, ["render", str(tmp_path), "--out", str(tmp_path / "x.png")])
    assert result.exit_code == 1 and "saved genomes" in result.output
    result = CliRunner().invoke(app, ["render", str(tmp_path), "--out", str(tmp_path / "x.jpg")])
    assert result.exit_code == 1 and ".png" in result.output


def test_claims_put_each_paper_claim_against_the_study(results, tmp_path):
    runs, tables = find_runs([results])
    rows = {(c.section, c.claim): c for c in claims(runs, [r for t in tables for r in load_transfer(t)])}
    mean = rows["4.1 co-optimisation", "modular champions fitter (mean), generation 20"]
    assert mean.p == pytest.approx(sps.ranksums(MODULAR, GLOBAL).pvalue) and mean.p < 0.05
    assert (mean.verdict, mean.n) == ("holds", "6 vs 6")
    # Both controllers' curves reach 80 % at the same generation: no difference, so not shown.
    assert rows["4.1 co-optimisation", "modular converges earlier (80 % of final)"].verdict == "not shown"
    # A 20-generation run cannot take the paper's 500-generation plateau check.
    plateau = next(c for k, c in rows.items() if k[1].startswith("runs have converged"))
    assert plateau.verdict == "not comparable"
    # The worm's champions differ by 5 - 5 = the coopt difference, significant: the paper's
    # "comparable" is contradicted, and there is no biped to compare.
    assert rows["4.2 fixed bodies", "comparable on the worm"].verdict == "contradicted"
    assert not any(k[1] == "global better on the biped" for k in rows)
    # Synthetic transfer: -0.1 d (+ -0.3 for global) - 0.01 k; one-shot is half of zero-shot.
    falls = rows["4.4 transfer", "relative change falls with distance"]
    assert falls.verdict == "holds" and falls.n == "128"
    assert rows["4.4 transfer", "modular never significantly worse, often better"].voxtai == \
        "worse in 0, better in 8 of 8 comparisons"
    assert rows["4.4 transfer", "one-shot still below half the original fitness"].verdict == "does not hold"
    assert rows["4.3 joint training", "final fitness comparable"].verdict == "contradicted"
    md, _ = write_claims(list(rows.values()), tmp_path)
    assert md.read_text().count("\n| 4.") == sum(k[0].startswith("4.") for k in rows)


def test_a_claim_of_no_difference_needs_an_equivalence_test():
    from voxtai.analysis.claims import _comparable, tost_p

    rng = np.random.default_rng(0)
    a, b = 10 + rng.normal(0, 0.1, 40), 10 + rng.normal(0, 0.1, 40)
    verdict, p, note = _comparable(a, b)  # tight and large: within 10 % of the mean, shown
    assert verdict == "holds (equivalent)" and p > 0.05 and tost_p(a, b, 1.0) < 1e-6
    wide = np.array([5.0, 7.0, 9.0, 4.0, 6.5]), np.array([6.0, 4.5, 8.0, 7.5, 5.0])
    verdict, p, note = _comparable(*wide)  # n = 5 and a wide spread: nothing shown either way
    assert verdict == "no difference found at n = 5 vs 5" and p > 0.05 and "not shown equivalent" in note
    assert _comparable(MODULAR, GLOBAL)[0] == "contradicted"
    assert np.isnan(tost_p([1.0], [1.0, 2.0], 0.5))


def test_a_longer_co_optimisation_is_quoted_at_generation_500_and_at_its_end(tmp_path):
    for c, finals in (("modular", MODULAR), ("global", GLOBAL)):
        _write_run(tmp_path / f"coopt-{c}", RunConfig(controller=c, reps=6, generations=600), finals, gens=600)
    runs, _ = find_runs([tmp_path])
    names = [c.claim for c in claims(runs, []) if c.claim.startswith("modular champions fitter")]
    assert names == ["modular champions fitter (mean), generation 500", "modular champions fitter (mean), generation 600"]
