"""The task panel: the paper's co-optimisation question (4.1) asked on each task of a study with
`tasks`, and answered across them.

Per task, modular against global, each over its repetitions' best fitness: the champions at the
last generation, the best at generation 100 and at half way, and the generations each run took to
gain 80 % of what it gained in all (the paper's 80 % of the final fitness presumes positive
fitness, which tasks' summed rewards need not be). Each row: n, means, the two-sided Wilcoxon
rank-sum p, the effect size A = P(a modular run beats a global one) + P(tie) / 2 (Vargha and
Delaney's A: 0.5 no effect, scale-free, so tasks compare) with a 95 % bootstrap interval, and a
verdict that says "not shown" when p >= 0.05 and "comparable" only when an equivalence test says
so. Many tasks are many tests: the champions' p are Holm-corrected across the panel, a verdict
that the correction undoes says so, and the panel's answer reads the corrected ones.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from voxtai.analysis.claims import ALPHA, EQUIVALENCE, tost_p
from voxtai.analysis.results import RunData, by_controller
from voxtai.analysis.stats import RESAMPLES, body_shares, ranksum_p, write_table

EARLY = 100  # the Walker study's clearest separation came this early (p = 0.0038 with 20 vs 20)
GAIN_LEVEL = 0.80
SEED = 0


def effect_size(a, b) -> float:
    """Vargha-Delaney A: the probability that a value of `a` exceeds one of `b`, ties halved."""
    a, b = np.asarray(a, float)[:, None], np.asarray(b, float)[None, :]
    return float(np.mean((a > b) + 0.5 * (a == b)))


def effect_interval(a, b, seed: int = SEED) -> tuple[float, float]:
    """95 % percentile bootstrap interval of A, resampling each group's runs."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    rng = np.random.default_rng(seed)
    draws = [effect_size(a[rng.integers(0, len(a), len(a))], b[rng.integers(0, len(b), len(b))])
             for _ in range(RESAMPLES)]
    lo, hi = np.percentile(draws, [2.5, 97.5])
    return float(lo), float(hi)


def gain_generation(curves: np.ndarray, level: float = GAIN_LEVEL) -> np.ndarray:
    """Per run, the first generation whose best has gained `level` of the run's whole gain."""
    target = curves[:, :1] + level * (curves[:, -1:] - curves[:, :1])
    return np.argmax(curves >= target, axis=1).astype(float)


def holm(p: list[float]) -> list[float]:
    """Holm's step-down adjustment of a family of p values (NaN left out of the family)."""
    p = np.asarray(p, float)
    finite = np.flatnonzero(np.isfinite(p))
    order = finite[np.argsort(p[finite], kind="stable")]
    adjusted = np.full_like(p, np.nan)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (len(order) - rank) * p[i]))
        adjusted[i] = running
    return adjusted.tolist()


@dataclass
class PanelRow:
    task: str
    measure: str  # "champions, generation G" | "best, generation g" | "generations to 80 % of the gain"
    modular: np.ndarray
    glob: np.ndarray
    lower_is_better: bool = False
    holm_p: float = float("nan")

    @property
    def p(self) -> float:
        return ranksum_p(self.modular, self.glob)

    @property
    def effect(self) -> float:
        """A for "modular better": over -values where fewer generations are better."""
        sign = -1.0 if self.lower_is_better else 1.0
        return effect_size(sign * self.modular, sign * self.glob)

    @functools.cached_property
    def interval(self) -> tuple[float, float]:
        sign = -1.0 if self.lower_is_better else 1.0
        return effect_interval(sign * self.modular, sign * self.glob)

    @property
    def verdict(self) -> str:
        p = self.p
        if not np.isfinite(p):
            return "not run"
        if np.all(self.modular == self.modular[0]) and np.array_equal(np.unique(self.glob), self.modular[:1]):
            return "unfit: every run of both controllers the same"
        if p < ALPHA:
            better = "modular better" if self.effect > 0.5 else "global better"
            return better + " (not after Holm)" if self.holm_p >= ALPHA else better
        margin = EQUIVALENCE * abs(float(np.mean(np.concatenate([self.modular, self.glob]))))
        if tost_p(self.modular, self.glob, margin) < ALPHA:
            return "comparable (equivalent within 10 %)"
        return "not shown"


def task_rows(task: str, runs: list[RunData], last: int | None = None) -> list[PanelRow]:
    """The panel's rows of one task's co-optimisation runs (to generation `last`, default their end)."""
    curves = by_controller([r for r in runs if r.config.task == task], "coopt")
    if not {"modular", "global"} <= curves.keys():
        return []
    length = min(c.shape[1] for c in curves.values()) if last is None else last + 1
    mod, glob = (curves[c][:, :length] for c in ("modular", "global"))
    end = length - 1
    rows = [PanelRow(task, f"champions, generation {end}", mod[:, end], glob[:, end])]
    for g in sorted({EARLY, end // 2}):
        if 0 < g < end:
            rows.append(PanelRow(task, f"best, generation {g}{' (half way)' if g == end // 2 else ''}",
                                 mod[:, g], glob[:, g]))
    rows.append(PanelRow(task, f"generations to {GAIN_LEVEL:.0%} of the gain", gain_generation(mod),
                         gain_generation(glob), lower_is_better=True))
    return rows


def panel(runs: list[RunData], tasks: list[str], last: dict[str, int] | None = None) -> list[PanelRow]:
    """Every task's rows, the champions' p Holm-corrected across the tasks."""
    rows = [row for task in tasks for row in task_rows(task, runs, (last or {}).get(task))]
    champions = [r for r in rows if r.measure.startswith("champions")]
    for row, adjusted in zip(champions, holm([r.p for r in champions])):
        row.holm_p = adjusted
    return rows


def _num(x: float) -> str:
    return "-" if not np.isfinite(x) else f"{x:.3g}"


COLUMNS = ("task", "measure", "n", "modular", "global", "p", "p (Holm)", "A", "A 95 % CI", "verdict")


def _cells(row: PanelRow) -> list[str]:
    lo, hi = row.interval
    return [row.task, row.measure, f"{len(row.modular)} vs {len(row.glob)}",
            f"{_num(np.mean(row.modular))} (median {_num(np.median(row.modular))})",
            f"{_num(np.mean(row.glob))} (median {_num(np.median(row.glob))})", _num(row.p), _num(row.holm_p),
            f"{row.effect:.2f}", f"[{lo:.2f}, {hi:.2f}]", row.verdict]


def body_share_rows(runs: list[RunData], tasks: list[str], last: dict[str, int] | None = None) -> list[list[str]]:
    """Fig. 10's numbers per task: the BODY share of successful mutations (lineages, populations),
    to generation `last[task]` where given."""
    out = []
    for task in tasks:
        shares = {c: ([], []) for c in ("modular", "global")}
        for run in runs:
            if run.config.task == task and run.group == "coopt" and run.genealogy is not None:
                lineage, population = body_shares(run, (last or {}).get(task))
                shares[run.config.controller][0].extend(lineage[np.isfinite(lineage)])
                shares[run.config.controller][1].extend(population[np.isfinite(population)])
        if all(shares[c][1] for c in shares):
            (ml, mp), (gl, gp) = shares["modular"], shares["global"]
            out.append([task, f"{_num(np.mean(ml))} vs {_num(np.mean(gl))}", _num(ranksum_p(ml, gl)),
                        f"{_num(np.mean(mp))} vs {_num(np.mean(gp))}", _num(ranksum_p(mp, gp))])
    return out


def write_panel(rows: list[PanelRow], shares: list[list[str]], out: Path) -> tuple[Path, Path]:
    """panel.md (the tables to read) and panel.csv (the rows' cells) in `out`."""
    cells = [_cells(r) for r in rows]
    csv_path, md_path = write_table(out, "panel", COLUMNS, cells)
    lines = ["# The task panel: modular against global co-optimisation, task by task", "",
             "Each row compares the repetitions' best fitness (or, for the gain, the generations to it) of the "
             "two controllers. p: two-sided Wilcoxon rank-sum; p (Holm): the champions' p corrected across the "
             f"panel's tasks. A: the probability that a modular run does better than a global one (0.5: no "
             f"effect), with its 95 % bootstrap interval over runs ({RESAMPLES} resamples). \"not shown\": "
             f"p >= {ALPHA}; \"comparable\" only where two one-sided Welch t-tests place the means within "
             f"{EQUIVALENCE:.0%} of their pooled mean at p < {ALPHA}.", "",
             "| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(c.replace("|", "/") for c in row) + " |" for row in cells]
    if shares:
        lines += ["", "## The share of successful mutations that changed the body (Fig. 10, per task)", "",
                  "| task | lineages, modular vs global | p | populations, modular vs global | p |",
                  "|---|---|---|---|---|"]
        lines += ["| " + " | ".join(row) + " |" for row in shares]
    md_path.write_text("\n".join(lines) + "\n")
    return md_path, csv_path


def effects_figure(rows: list[PanelRow], out: Path) -> list[Path]:
    """One dot per task and measure: A with its interval, 0.5 marked, the champions' Holm-significant
    ones filled: the panel's answer at a glance."""
    from voxtai.analysis.figures import _save, plt

    tasks = list(dict.fromkeys(r.task for r in rows))
    kinds = [("champions", "champions, last generation", "tab:blue"), ("best, generation", "best, generation 100",
                                                                        "tab:orange")]
    fig, ax = plt.subplots(figsize=(7, 0.5 * len(tasks) + 1.5))
    for k, (prefix, label, colour) in enumerate(kinds):
        for t, task in enumerate(tasks):
            picked = [r for r in rows if r.task == task and r.measure.startswith(prefix)
                      and (prefix == "champions" or r.measure.startswith(f"best, generation {EARLY}"))]
            if not picked:
                continue
            r = picked[0]
            lo, hi = r.interval
            y = t + (k - 0.5) * 0.3
            significant = (r.holm_p if prefix == "champions" else r.p) < ALPHA
            ax.plot([lo, hi], [y, y], color=colour, linewidth=1.5)
            ax.plot(r.effect, y, "o", color=colour, markerfacecolor=colour if significant else "white",
                    label=label if t == 0 else None)
    ax.axvline(0.5, color="grey", linestyle="--", linewidth=1)
    ax.set_yticks(range(len(tasks)), tasks)
    ax.set_ylim(len(tasks) - 0.4, -0.6)
    ax.set_xlim(0, 1)
    ax.set_xlabel("A = P(modular run better than global run), 95 % bootstrap CI\n"
                  "filled: p < 0.05 (champions: Holm-corrected across tasks)")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1), fontsize=8)
    ax.set_title("Does modular control help co-optimisation on other tasks?")
    return _save(fig, out, "panel_effects")
