"""Statistics of the paper (method spec §8): bootstrap CIs, rank-sum tests, convergence,
successful-mutation shares, and the report that puts each next to the paper's number."""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import stats as sps

from voxtai.analysis.results import RunData, by_controller

RESAMPLES = 1000
CONFIDENCE = 0.95
CONVERGENCE_LEVELS = (0.80, 0.90, 0.95, 0.99)
PLATEAU_WINDOW, PLATEAU_GAIN = 500, 0.1
CONTROLLERS = ("modular", "global")

PAPER = {
    "coopt mean": "10.42 vs 9.67 (p = 0.0016)",
    "coopt median": "modular higher",
    "coopt range": "[6.51, 12.5] vs [4.73, 12.23]",
    "coopt IQR": "[9.1, 11.5] vs [7.9, 11.2]",
    "converge 80%": "439.84 vs 709.61 (p < 0.05)",
    "converge 90%": "1001.74 vs 1466.28 (p < 0.05)",
    "converge 95%": "1379.71 vs 1786.89 (p < 0.05)",
    "converge 99%": "2710.06 vs 3059.37 (p < 0.05)",
    "plateau share": "> 90 % for both",
    "fixed:biped": "global better (p < 0.01)",
    "fixed:worm": "comparable (p > 0.05)",
    "fixed:triped": "comparable (p > 0.05)",
    "fixed:block": "comparable (p > 0.05)",
    "joint": "comparable (p > 0.05); modular converges faster",
    "transfer": "< 0, falls with distance; modular never significantly worse; one-shot > zero-shot, < -0.5",
    "body share (lineage)": "modular larger (p < 0.05)",
    "body share (population)": "modular larger (p < 0.05)",
}


def bootstrap_ci(values, seed: int = 0) -> tuple[float, float]:
    """95 % percentile bootstrap CI of the mean (scipy.stats.bootstrap, 1000 resamples)."""
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    if len(values) < 2 or np.all(values == values[0]):
        m = float(values.mean()) if len(values) else float("nan")
        return m, m
    res = sps.bootstrap((values,), np.mean, confidence_level=CONFIDENCE, n_resamples=RESAMPLES,
                        method="percentile", random_state=np.random.default_rng(seed))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def curve_ci(curves: np.ndarray, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and 95 % percentile bootstrap CI over runs at every generation of (runs, gens) curves.

    Each resample's mean at every generation is a count-weighted average, so all generations
    are bootstrapped together with the same resamples in one matrix product."""
    runs = curves.shape[0]
    mean = curves.mean(axis=0)
    if runs < 2:
        return mean, mean, mean
    rng = np.random.default_rng(seed)
    counts = np.stack([np.bincount(rng.integers(0, runs, runs), minlength=runs) for _ in range(RESAMPLES)])
    means = counts @ curves / runs
    lo, hi = np.percentile(means, [100 * (1 - CONFIDENCE) / 2, 100 * (1 + CONFIDENCE) / 2], axis=0)
    return mean, lo, hi


def ranksum_p(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    if len(a) == 0 or len(b) == 0:
        return float("nan")
    return float(sps.ranksums(a, b).pvalue)


def convergence_generation(curves: np.ndarray, level: float) -> np.ndarray:
    """Per run, the first generation whose best reaches `level` of the run's final best."""
    target = level * curves[:, -1:]
    return np.argmax(curves >= target, axis=1).astype(float)


def plateau_share(curves: np.ndarray) -> float:
    """Share of runs whose best improved by at most 0.1 over their last 500 generations."""
    window = min(PLATEAU_WINDOW, curves.shape[1] - 1)
    return float(np.mean(curves[:, -1] - curves[:, -1 - window] <= PLATEAU_GAIN))


def body_shares(run: RunData, last: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per repetition, the share of BODY among successful mutations (child > parent, strictly):
    (a) along the champion's lineage back to its random founder, (b) over the whole run; both up to
    generation `last` where given (a longer run read at a shorter one's length)."""
    g = run.genealogy
    born = g.gen <= last if last is not None else np.ones(len(g), bool)
    lineage, population = [], []
    for rep in np.unique(g.rep):
        at = np.flatnonzero((g.rep == rep) & born)
        ids, parents, kinds = g.id[at], g.parent[at], g.mutation[at]
        wins = np.isin(kinds, ("body", "controller")) & (g.fitness[at] > g.parent_fitness[at])
        population.append(np.mean(kinds[wins] == "body") if wins.any() else np.nan)
        row_of = dict(zip(ids.tolist(), range(len(ids))))
        node = int(np.lexsort((ids, -g.fitness[at]))[0])  # the fittest, the earliest-born among equals
        chain = []
        while parents[node] >= 0:
            chain.append(node)
            node = row_of[int(parents[node])]
        chain_wins = kinds[chain][wins[chain]] if chain else kinds[:0]
        lineage.append(np.mean(chain_wins == "body") if len(chain_wins) else np.nan)
    return np.array(lineage), np.array(population)


@dataclass
class Row:
    section: str
    group: str
    metric: str
    modular: str
    global_: str
    p_value: str
    paper: str


def _fmt(x) -> str:
    return "-" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.4g}"


def _describe(values: np.ndarray) -> dict[str, float]:
    lo, hi = bootstrap_ci(values)
    return {"n": len(values), "mean": float(np.mean(values)), "median": float(np.median(values)),
            "min": float(np.min(values)), "max": float(np.max(values)), "q1": float(np.percentile(values, 25)),
            "q3": float(np.percentile(values, 75)), "ci_low": lo, "ci_high": hi}


def report(runs: list[RunData], transfer_rows: list[dict]) -> list[Row]:
    rows: list[Row] = []

    def pair(section, group, metric, values: dict[str, np.ndarray], fmt, paper_key=None, test=True):
        """One row: fmt(controller) per controller, the rank-sum p of `values` between them."""
        both = all(c in values for c in CONTROLLERS)
        p = ranksum_p(values["modular"], values["global"]) if both and test else float("nan")
        rows.append(Row(section, group, metric, *(fmt(c) if c in values else "-" for c in CONTROLLERS),
                        _fmt(p), PAPER.get(paper_key or "", "")))

    def mean_of(values):
        return lambda c: _fmt(float(np.nanmean(values[c])))

    groups = sorted({r.group for r in runs}, key=lambda g: (g != "coopt", g))
    for group in groups:
        curves = by_controller(runs, group)
        champions = {c: v[:, -1] for c, v in curves.items()}
        d = {c: _describe(v) for c, v in champions.items()}
        section = {"coopt": "co-optimisation (4.1)", "joint": "joint (4.3)"}.get(group, "fixed body (4.2)")

        def paper(key, group=group):
            return key if group == "coopt" else None

        pair(section, group, "champion mean", champions, lambda c: _fmt(d[c]["mean"]),
             "coopt mean" if group == "coopt" else group)
        pair(section, group, "champion median", champions, lambda c: _fmt(d[c]["median"]), paper("coopt median"))
        pair(section, group, "champion range", champions,
             lambda c: f"[{_fmt(d[c]['min'])}, {_fmt(d[c]['max'])}]", paper("coopt range"))
        pair(section, group, "champion IQR", champions,
             lambda c: f"[{_fmt(d[c]['q1'])}, {_fmt(d[c]['q3'])}]", paper("coopt IQR"))
        pair(section, group, "champion mean 95% CI", champions,
             lambda c: f"[{_fmt(d[c]['ci_low'])}, {_fmt(d[c]['ci_high'])}]", test=False)
        pair(section, group, "runs", champions, lambda c: str(d[c]["n"]), test=False)
        for level in CONVERGENCE_LEVELS:
            conv = {c: convergence_generation(v, level) for c, v in curves.items()}
            pair(section, group, f"mean generation to {int(level * 100)} % of final", conv, mean_of(conv),
                 paper(f"converge {int(level * 100)}%"))
        plateau = {c: plateau_share(v) for c, v in curves.items()}
        pair(section, group, f"share of runs improving <= {PLATEAU_GAIN} in the last {PLATEAU_WINDOW} gens",
             plateau, lambda c: _fmt(plateau[c]), paper("plateau share"), test=False)
    coopt = [r for r in runs if r.group == "coopt" and r.genealogy]
    if coopt:
        for label, which in (("body share (lineage)", 0), ("body share (population)", 1)):
            values: dict[str, list] = {}
            for run in coopt:
                values.setdefault(run.config.controller, []).extend(body_shares(run)[which].tolist())
            arrays = {c: np.array(v) for c, v in values.items()}
            pair("successful mutations (Fig. 10)", "coopt", label, arrays, mean_of(arrays), label)
    for (source, distance), (zero, one) in transfer_groups(transfer_rows, runs).items():
        pair("transfer (4.4)", source, f"d = {distance}: zero-shot relative change", zero, mean_of(zero), "transfer")
        pair("transfer (4.4)", source, f"d = {distance}: one-shot relative change", one, mean_of(one), "transfer")
    return rows


def _groups_by_path_suffix(runs: list[RunData]) -> dict[tuple[str, ...], str]:
    """Each run's group under every trailing part of its path that no other run shares: transfer
    tables name runs by the path they were given, which a copied or published study changes."""
    seen: dict[tuple[str, ...], set[str]] = {}
    for r in runs:
        parts = r.path.resolve().parts
        for k in range(1, len(parts) + 1):
            seen.setdefault(parts[-k:], set()).add(str(r.path.resolve()))
    return {suffix: next(r.group for r in runs if str(r.path.resolve()) in paths)
            for suffix, paths in seen.items() if len(paths) == 1}


def transfer_source_group(row: dict, groups_by_suffix: dict[tuple[str, ...], str]) -> str:
    parts = Path(row["run"]).parts
    group = next((groups_by_suffix[parts[-k:]] for k in range(len(parts), 0, -1) if parts[-k:] in groups_by_suffix), "")
    if group.startswith("fixed:"):
        return group
    return f"coopt gen {row['generation']}" if group == "coopt" else group or "unknown"


def transfer_groups(rows: list[dict], runs: list[RunData]) -> dict[tuple[str, int], tuple[dict, dict]]:
    """{(source group, distance): ({controller: zero-shot changes}, {controller: one-shot changes})}."""
    groups_by_suffix = _groups_by_path_suffix(runs)
    out: dict[tuple[str, int], tuple[dict, dict]] = {}
    for row in rows:
        key = (transfer_source_group(row, groups_by_suffix), row["distance"])
        zero, one = out.setdefault(key, ({}, {}))
        zero.setdefault(row["controller"], []).append(row["rel_zero"])
        one.setdefault(row["controller"], []).append(row["rel_one"])
    return {k: ({c: np.array(v) for c, v in z.items()}, {c: np.array(v) for c, v in o.items()})
            for k, (z, o) in sorted(out.items())}


def write_table(out: Path, stem: str, header: list[str], cells: list[list]) -> tuple[Path, Path]:
    """out/STEM.csv written (header, then the cells' rows); returns it and out/STEM.md, for the
    caller's markdown of the same table."""
    out.mkdir(parents=True, exist_ok=True)
    csv_path, md_path = out / f"{stem}.csv", out / f"{stem}.md"
    with open(csv_path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(cells)
    return csv_path, md_path


def write_report(rows: list[Row], out: Path) -> tuple[Path, Path]:
    csv_path, md_path = write_table(out, "report", ["section", "group", "metric", "modular", "global",
                                                    "p_value (rank-sum)", "paper"],
                                    [[r.section, r.group, r.metric, r.modular, r.global_, r.p_value, r.paper]
                                     for r in rows])
    lines = ["# voxtai statistics report", "",
             "Two-sided Wilcoxon rank-sum tests (scipy.stats.ranksums) between controllers; 95 % percentile "
             f"bootstrap CIs of the mean ({RESAMPLES} resamples, scipy.stats.bootstrap).", ""]
    section = None
    for r in rows:
        if r.section != section:
            section = r.section
            lines += ["", f"## {section}", "", "| group | metric | modular | global | p | paper |",
                      "|---|---|---|---|---|---|"]
        lines.append(f"| {r.group} | {r.metric} | {r.modular} | {r.global_} | {r.p_value} | {r.paper} |")
    md_path.write_text("\n".join(lines) + "\n")
    return md_path, csv_path
