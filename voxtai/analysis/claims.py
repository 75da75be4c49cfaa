"""The paper's headline claims (method spec §8), each checked against a study's results: the
paper's number, voxtai's at the study's own scale with n and the rank-sum p, and whether the
paper's direction holds. A claim the study cannot test says so instead of guessing."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import stats as sps

from voxtai.analysis.results import RunData, by_controller
from voxtai.analysis.stats import (CONVERGENCE_LEVELS, PLATEAU_GAIN, PLATEAU_WINDOW, body_shares,
                                   convergence_generation, plateau_share, ranksum_p, transfer_groups, write_table)

ALPHA = 0.05
EQUIVALENCE = 0.10  # a "comparable" claim's margin: means within 10 % of the pooled mean (TOST)
INTERIM = 500  # the study's earlier length: co-optimisation claims are quoted there and at the end
FIXED_BODIES = ("biped", "worm", "triped", "block")
PAPER_CONVERGENCE = {0.80: (439.84, 709.61), 0.90: (1001.74, 1466.28), 0.95: (1379.71, 1786.89),
                     0.99: (2710.06, 3059.37)}
PAPER_GENERATIONS = 5000


@dataclass
class Claim:
    section: str
    claim: str
    paper: str
    voxtai: str = "-"
    n: str = "-"
    p: float = float("nan")
    verdict: str = "not run"
    note: str = ""


def _num(x: float) -> str:
    return "-" if not np.isfinite(x) else f"{x:.3g}"


def _p(p: float) -> str:
    return "-" if not np.isfinite(p) else f"{p:.2g}"


def _clean(values) -> np.ndarray:
    values = np.asarray(values, float)
    return values[np.isfinite(values)]


def _larger(a, b) -> tuple[str, float]:
    """Verdict on "a is larger than b" from a two-sided rank-sum test at ALPHA."""
    a, b = _clean(a), _clean(b)
    if len(a) == 0 or len(b) == 0:
        return "not run", float("nan")
    p = ranksum_p(a, b)
    up = a.mean() > b.mean()
    if np.isfinite(p) and p < ALPHA:
        return ("holds" if up else "contradicted"), p
    return ("not shown (direction holds, not significant)" if up else "not shown"), p


def tost_p(a, b, margin: float) -> float:
    """Two one-sided Welch t-tests that the means differ by less than `margin` (TOST): small when
    the groups are shown equivalent, not merely not shown different."""
    a, b = _clean(a), _clean(b)
    if len(a) < 2 or len(b) < 2 or not margin > 0:
        return float("nan")
    above = sps.ttest_ind(a + margin, b, equal_var=False, alternative="greater").pvalue
    below = sps.ttest_ind(a - margin, b, equal_var=False, alternative="less").pvalue
    return float(max(above, below))


def _comparable(a, b) -> tuple[str, float, str]:
    """Verdict on "a and b are comparable": a difference (rank-sum p < ALPHA) contradicts it; the
    absence of one supports it only through an equivalence test within EQUIVALENCE of the mean."""
    p = ranksum_p(a, b)
    if not np.isfinite(p):
        return "not run", p, ""
    if p < ALPHA:
        return "contradicted", p, ""
    margin = EQUIVALENCE * float(np.mean(np.concatenate([_clean(a), _clean(b)])))
    tost = tost_p(a, b, margin)
    within = f"TOST within +-{EQUIVALENCE:.0%} of the mean ({_num(margin)}): p = {_p(tost)}"
    if np.isfinite(tost) and tost < ALPHA:
        return "holds (equivalent)", p, within
    return f"no difference found at n = {_n(a, b)}", p, f"not shown equivalent: {within}"


def _described(held: bool) -> str:
    return "holds" if held else "does not hold"


def _count_verdict(k: int, total: int, tested: bool) -> str:
    """All groups: holds; some: partly; none: not shown (a test) or does not hold (a description)."""
    return "holds" if k == total else f"partly ({k} of {total})" if k else "not shown" if tested else "does not hold"


def _pair(mod, glob) -> str:
    """Both means, "-" for a group with no values (no successful mutation in a short run)."""
    return " vs ".join(_num(float(np.mean(x)) if len(x) else float("nan")) for x in (mod, glob))


def _n(mod, glob) -> str:
    return f"{len(_clean(mod))} vs {len(_clean(glob))}"


def _champion_claims(section: str, fm: np.ndarray, fg: np.ndarray, at: str) -> list[Claim]:
    """The 4.1 rows on the champions of one generation (`at` names it)."""
    out = []
    verdict, p = _larger(fm, fg)
    out.append(Claim(section, f"modular champions fitter (mean), {at}", "10.42 vs 9.67 (p = 0.0016)", _pair(fm, fg),
                     _n(fm, fg), p, verdict, f"the paper's at generation {PAPER_GENERATIONS}"))
    out.append(Claim(section, f"higher median, {at}", "modular higher",
                     f"{_num(np.median(fm))} vs {_num(np.median(fg))}", _n(fm, fg),
                     verdict=_described(np.median(fm) > np.median(fg))))
    lo_hi = (fm.min() > fg.min(), fm.max() > fg.max())
    out.append(Claim(section, f"higher minimum and maximum, {at}", "[6.51, 12.5] vs [4.73, 12.23]",
                     f"[{_num(fm.min())}, {_num(fm.max())}] vs [{_num(fg.min())}, {_num(fg.max())}]", _n(fm, fg),
                     verdict="holds" if all(lo_hi) else "partly (minimum only)" if lo_hi[0]
                     else "partly (maximum only)" if lo_hi[1] else "does not hold"))
    qm, qg = np.percentile(fm, [25, 75]), np.percentile(fg, [25, 75])
    out.append(Claim(section, f"smaller spread (interquartile range), {at}", "[9.1, 11.5] vs [7.9, 11.2]",
                     f"[{_num(qm[0])}, {_num(qm[1])}] vs [{_num(qg[0])}, {_num(qg[1])}]", _n(fm, fg),
                     verdict=_described(np.diff(qm)[0] < np.diff(qg)[0])))
    return out


def _coopt_claims(runs: list[RunData]) -> list[Claim]:
    section = "4.1 co-optimisation"
    curves = by_controller(runs, "coopt")
    if not {"modular", "global"} <= curves.keys():
        return [Claim(section, "modular champions fitter than global ones", "10.42 vs 9.67 (p = 0.0016)")]
    mod, glob = curves["modular"], curves["global"]
    last = min(mod.shape[1], glob.shape[1]) - 1
    mod, glob = mod[:, :last + 1], glob[:, :last + 1]
    fm, fg = mod[:, last], glob[:, last]
    at = f"generation {last}"
    out = []
    for g in ([INTERIM] if INTERIM < last else []) + [last]:  # the earlier length beside the end
        out += _champion_claims(section, mod[:, g], glob[:, g], f"generation {g}")
    note = ("the paper's runs reach 80 % of their generation-5000 best, about 8.3 (modular) and 7.7 (global), "
            "at generations 440 and 710 on average")
    early = min(INTERIM, last)
    for g in sorted({early // 5, early // 2} - {0}):
        verdict, p = _larger(mod[:, g], glob[:, g])
        out.append(Claim(section, f"faster early adaptation: best at generation {g}",
                         "modular adapts faster early (Fig. 3)", _pair(mod[:, g], glob[:, g]), _n(fm, fg), p, verdict,
                         note))
        note = ""
    for level in CONVERGENCE_LEVELS:
        cm, cg = convergence_generation(mod, level), convergence_generation(glob, level)
        verdict, p = _larger(cg, cm)  # earlier is better: global's generation larger
        paper_m, paper_g = PAPER_CONVERGENCE[level]
        out.append(Claim(section, f"modular converges earlier ({int(level * 100)} % of final)",
                         f"{paper_m} vs {paper_g} (p < 0.05)", _pair(cm, cg), _n(cm, cg), p, verdict,
                         f"to each run's best at {at}, the paper's to generation {PAPER_GENERATIONS}"))
    comparable = last >= 2 * PLATEAU_WINDOW
    share_m, share_g = plateau_share(mod), plateau_share(glob)
    out.append(Claim(section, f"runs have converged (best gained <= {PLATEAU_GAIN} in the last {PLATEAU_WINDOW})",
                     "> 90 % for both", f"{_num(share_m)} vs {_num(share_g)}", _n(fm, fg),
                     verdict=_described(min(share_m, share_g) > 0.9) if comparable
                     else "not comparable",
                     note=f"share of runs, at {at}" if comparable else f"the window is {PLATEAU_WINDOW} generations "
                     f"and the run {last}: the check needs runs of at least {2 * PLATEAU_WINDOW}"))
    return out


def _fixed_claims(runs: list[RunData]) -> list[Claim]:
    section = "4.2 fixed bodies"
    curves = {b: by_controller(runs, f"fixed:{b}") for b in FIXED_BODIES}
    curves = {b: c for b, c in curves.items() if {"modular", "global"} <= c.keys()}
    if not curves:
        return [Claim(section, "global better on the biped, the others comparable", "biped p < 0.01; others p > 0.05")]
    out = []
    final = {b: {k: v[:, -1] for k, v in c.items()} for b, c in curves.items()}
    for body, f in final.items():
        if body == "biped":
            verdict, p = _larger(f["global"], f["modular"])
            out.append(Claim(section, "global better on the biped", "p < 0.01", _pair(f["modular"], f["global"]),
                             _n(f["modular"], f["global"]), p, verdict))
        else:
            verdict, p, note = _comparable(f["modular"], f["global"])
            out.append(Claim(section, f"comparable on the {body}", "p > 0.05", _pair(f["modular"], f["global"]),
                             _n(f["modular"], f["global"]), p, verdict, note))
    if "biped" in final and len(final) > 1:
        means = {c: {b: float(np.mean(f[c])) for b, f in final.items()} for c in ("modular", "global")}
        best = {c: max(m, key=m.get) for c, m in means.items()}
        out.append(Claim(section, "the biped is the best-performing body", "biped best",
                         f"best: {best['modular']} (modular), {best['global']} (global)",
                         verdict=_described(set(best.values()) == {"biped"})))
    faster, parts = 0, []
    for body, c in curves.items():
        cm, cg = convergence_generation(c["modular"], 0.8), convergence_generation(c["global"], 0.8)
        verdict, p = _larger(cg, cm)
        faster += verdict == "holds"
        parts.append(f"{body} {_pair(cm, cg)} (p {_p(p)})")
    out.append(Claim(section, "modular does not converge faster (80 % of final)", "not faster", "; ".join(parts),
                     verdict=_described(faster == 0), note="mean generations, modular vs global"))
    return out


def _joint_claims(runs: list[RunData]) -> list[Claim]:
    section = "4.3 joint training"
    curves = by_controller(runs, "joint")
    if not {"modular", "global"} <= curves.keys():
        return [Claim(section, "final fitness comparable; modular converges faster",
                      "p > 0.05; modular faster", note="no joint-training runs in this study")]
    fm, fg = curves["modular"][:, -1], curves["global"][:, -1]
    verdict, p, note = _comparable(fm, fg)
    cm, cg = convergence_generation(curves["modular"], 0.8), convergence_generation(curves["global"], 0.8)
    faster, p_conv = _larger(cg, cm)
    return [Claim(section, "final fitness comparable", "p > 0.05", _pair(fm, fg), _n(fm, fg), p, verdict, note),
            Claim(section, "modular converges faster (80 % of final)", "modular faster", _pair(cm, cg), _n(cm, cg),
                  p_conv, faster)]


def _transfer_claims(runs: list[RunData], transfer_rows: list[dict]) -> list[Claim]:
    section = "4.4 transfer"
    groups = transfer_groups(transfer_rows, runs)
    if not groups:
        return [Claim(section, "relative change < 0 and falling with distance", "everywhere")]
    shots = {"zero-shot": 0, "one-shot": 1}
    series = {}  # (source, shot, controller) -> {distance: values}
    for (source, distance), pair in groups.items():
        for shot, which in shots.items():
            for controller, values in pair[which].items():
                series.setdefault((source, shot, controller), {})[distance] = _clean(values)
    means = [float(v.mean()) for s in series.values() for v in s.values() if len(v)]
    out = [Claim(section, "relative change < 0 everywhere", "< 0 everywhere",
                 f"{sum(m < 0 for m in means)} of {len(means)} group means < 0 (highest {_num(max(means))})",
                 verdict=_described(all(m < 0 for m in means)),
                 note="groups: source x distance x zero/one-shot x controller")]
    falling = [s[max(s)].mean() < s[min(s)].mean() for s in series.values() if len(s) > 1]
    distance = np.array([d for s in series.values() for d, v in s.items() for _ in v], float)
    change = np.concatenate([v for s in series.values() for v in s.values()])
    rho, p = sps.spearmanr(distance, change) if len(set(distance)) > 1 else (float("nan"), float("nan"))
    out.append(Claim(section, "relative change falls with distance", "falls with distance",
                     f"Spearman rho {_num(rho)}; {sum(falling)} of {len(falling)} series lower at the largest "
                     "distance than at the smallest", str(len(change)), p,
                     "holds" if rho < 0 and p < ALPHA else "not shown"))
    worse = better = total = 0
    for (source, distance), pair in groups.items():
        for which in shots.values():
            if {"modular", "global"} <= pair[which].keys():
                verdict, _ = _larger(pair[which]["modular"], pair[which]["global"])
                worse += verdict == "contradicted"
                better += verdict == "holds"
                total += 1
    out.append(Claim(section, "modular never significantly worse, often better", "never worse",
                     f"worse in {worse}, better in {better} of {total} comparisons",
                     verdict=_described(worse == 0) if total else "not run",
                     note="comparisons: source x distance x zero/one-shot, rank-sum at 0.05"))
    above = below_half = pairs = 0
    for (source, distance), (zero, one) in groups.items():
        for controller in one.keys() & zero.keys():
            verdict, _ = _larger(one[controller], zero[controller])
            above += verdict == "holds"
            below_half += float(np.mean(one[controller])) < -0.5
            pairs += 1
    out.append(Claim(section, "one-shot significantly above zero-shot", "above (p < 0.05)",
                     f"{above} of {pairs} groups", verdict=_count_verdict(above, pairs, tested=True),
                     note="groups: source x distance x controller"))
    out.append(Claim(section, "one-shot still below half the original fitness", "relative change < -0.5",
                     f"{below_half} of {pairs} group means < -0.5",
                     verdict=_count_verdict(below_half, pairs, tested=False)))
    return out


def _mutation_claims(runs: list[RunData]) -> list[Claim]:
    section = "Fig. 10 successful mutations"
    shares: dict[str, tuple[list, list]] = {}
    for run in runs:
        if run.group == "coopt" and run.genealogy is not None:
            lineage, population = body_shares(run)
            mine = shares.setdefault(run.config.controller, ([], []))
            mine[0].extend(lineage.tolist())
            mine[1].extend(population.tolist())
    out = []
    for which, label in enumerate(("champion lineages", "whole populations")):
        claim = f"body share of successful mutations larger for modular ({label})"
        if not {"modular", "global"} <= shares.keys():
            out.append(Claim(section, claim, "p < 0.05"))
            continue
        m, g = _clean(shares["modular"][which]), _clean(shares["global"][which])
        verdict, p = _larger(m, g)
        out.append(Claim(section, claim, "p < 0.05", _pair(m, g), _n(m, g), p, verdict))
    return out


def claims(runs: list[RunData], transfer_rows: list[dict]) -> list[Claim]:
    """Every headline claim of the paper, in its order, checked against `runs` and the transfer rows."""
    return (_coopt_claims(runs) + _fixed_claims(runs) + _joint_claims(runs) + _transfer_claims(runs, transfer_rows)
            + _mutation_claims(runs))


COLUMNS = ("section", "claim", "paper", "voxtai", "n", "p", "verdict", "note")


def write_claims(rows: list[Claim], out: Path) -> tuple[Path, Path]:
    """claims.md (a table to read) and claims.csv (the same cells) in `out`."""
    cells = [[r.section, r.claim, r.paper, r.voxtai, r.n, _p(r.p), r.verdict, r.note] for r in rows]
    csv_path, md_path = write_table(out, "claims", COLUMNS, cells)
    lines = ["# The paper's claims against this study", "",
             "Modular vs global unless the claim says otherwise. p: two-sided Wilcoxon rank-sum "
             f"(scipy.stats.ranksums; Spearman for the distance trend); a verdict needs p < {ALPHA}. "
             "\"not shown\" means this study's numbers do not establish the claim. A claim of no difference "
             "(\"comparable\") holds only when two one-sided Welch t-tests (TOST) place the means within "
             f"{EQUIVALENCE:.0%} of their pooled mean at p < {ALPHA}; a large rank-sum p alone is reported as "
             "\"no difference found\".", "",
             "| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(c.replace("|", "/") for c in row) + " |" for row in cells]
    md_path.write_text("\n".join(lines) + "\n")
    return md_path, csv_path
