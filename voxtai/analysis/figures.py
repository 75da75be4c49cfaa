"""The paper's figures (method spec §8) from whichever results are present; PNG and PDF, headless."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from voxtai.analysis.results import RunData, by_controller  # noqa: E402
from voxtai.analysis.stats import (CONTROLLERS, body_shares, bootstrap_ci, curve_ci, ranksum_p,  # noqa: E402
                          transfer_groups)

COLOURS = {"modular": "tab:blue", "global": "tab:red"}
MAX_POINTS = 500  # generations drawn per curve (CIs of long runs are bootstrapped on this grid)


def _save(fig, out: Path, name: str) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / f"{name}.png", out / f"{name}.pdf"]
    for p in paths:
        fig.savefig(p, dpi=150, bbox_inches="tight")
    plt.close(fig)
    return paths


def _curves(ax, curves: dict[str, np.ndarray], title: str) -> None:
    for controller in CONTROLLERS:
        if controller not in curves:
            continue
        c = curves[controller]
        gens = np.unique(np.linspace(0, c.shape[1] - 1, min(MAX_POINTS, c.shape[1])).astype(int))
        mean, lo, hi = curve_ci(c[:, gens])
        ax.plot(gens, mean, color=COLOURS[controller], label=f"{controller} (n = {len(c)})")
        ax.fill_between(gens, lo, hi, color=COLOURS[controller], alpha=0.25, linewidth=0)
    ax.set_title(title)
    ax.set_xlabel("generation")
    ax.set_ylabel("best fitness")
    ax.legend(loc="lower right", fontsize=8)


def _boxes(ax, data: list, names: list[str]) -> None:
    parts = ax.boxplot(data, patch_artist=True)
    for patch, c in zip(parts["boxes"], names):
        patch.set_facecolor(COLOURS[c])
        patch.set_alpha(0.5)
    ax.set_xticks(range(1, len(names) + 1), names)


def fig3(runs: list[RunData], out: Path) -> list[Path]:
    """The curves, and the champions' box plot in a panel beside them on the same fitness axis
    (an inset would hide the curves wherever they happen to run)."""
    curves = by_controller(runs, "coopt")
    if not curves:
        return []
    fig, (ax, box) = plt.subplots(1, 2, figsize=(7.5, 4), sharey=True, gridspec_kw={"width_ratios": [4, 1]})
    _curves(ax, curves, "Co-optimisation: best fitness (mean, 95 % bootstrap CI)")
    present = [c for c in CONTROLLERS if c in curves]
    last = min(curves[c].shape[1] for c in present) - 1  # a carried study's runs may differ in length
    _boxes(box, [curves[c][:, last] for c in present], present)
    box.set_title(f"champions, gen {last}", fontsize=8)
    box.tick_params(labelsize=7)
    return _save(fig, out, "fig3_coopt")


def fig6(runs: list[RunData], out: Path) -> list[Path]:
    bodies = sorted({r.group.split(":", 1)[1] for r in runs if r.group.startswith("fixed:")})
    if not bodies:
        return []
    fig, axes = plt.subplots(1, len(bodies), figsize=(4 * len(bodies), 3.5), squeeze=False)
    for ax, body in zip(axes[0], bodies):
        _curves(ax, by_controller(runs, f"fixed:{body}"), body)
    fig.suptitle("Fixed morphologies: best fitness (mean, 95 % bootstrap CI)")
    fig.tight_layout()
    return _save(fig, out, "fig6_fixed")


def fig7(runs: list[RunData], out: Path) -> list[Path]:
    curves = by_controller(runs, "joint")
    if not curves:
        return []
    fig, ax = plt.subplots(figsize=(6, 4))
    _curves(ax, curves, "Joint training on four bodies: min-over-bodies fitness")
    return _save(fig, out, "fig7_joint")


def _transfer_panels(groups: dict, names: list[str], out: Path, stem: str, title: str) -> list[Path]:
    fig, axes = plt.subplots(1, len(names), figsize=(4 * len(names), 3.5), squeeze=False)
    for ax, name in zip(axes[0], names):
        distances = sorted(d for (g, d) in groups if g == name)
        marks = []
        for shot, style, offset in (("zero", ":", -0.12), ("one", "-", 0.12)):
            for k, controller in enumerate(CONTROLLERS):
                means, errs = [], [[], []]
                for d in distances:
                    values = groups[(name, d)][0 if shot == "zero" else 1].get(controller, np.array([]))
                    values = values[np.isfinite(values)]
                    m = float(values.mean()) if len(values) else np.nan
                    lo, hi = bootstrap_ci(values) if len(values) else (np.nan, np.nan)
                    means.append(m)
                    errs[0].append(m - lo)
                    errs[1].append(hi - m)
                x = np.array(distances) + offset + (k - 0.5) * 0.06
                ax.errorbar(x, means, yerr=errs, linestyle=style, marker="o", markersize=3,
                            color=COLOURS[controller], label=f"{controller}, {shot}-shot", capsize=2)
        for d in distances:
            zero, one = groups[(name, d)]
            if any(ranksum_p(s.get("modular", []), s.get("global", [])) < 0.05 for s in (zero, one)):
                marks.append(d)
        top = ax.secondary_xaxis("top")
        top.set_xticks(marks, ["*"] * len(marks))
        ax.axhline(0, color="grey", linewidth=0.5)
        ax.set_xticks(distances)
        ax.set_title(name)
        ax.set_xlabel("distance (# body mutations)")
        ax.set_ylabel("relative change in fitness")
    axes[0][0].legend(fontsize=6)
    fig.suptitle(title + " (* = modular vs global, rank-sum p < 0.05)")
    fig.tight_layout()
    return _save(fig, out, stem)


def fig8_9(runs: list[RunData], transfer_rows: list[dict], out: Path) -> list[Path]:
    groups = transfer_groups(transfer_rows, runs)
    names = sorted({g for g, _ in groups})
    written = []
    fixed = [n for n in names if n.startswith("fixed:")]
    coopt = sorted([n for n in names if n.startswith("coopt gen")], key=lambda n: int(n.split()[-1]))
    if fixed:
        written += _transfer_panels(groups, fixed, out, "fig8_transfer_fixed",
                                    "Transfer of fixed-morphology champions")
    if coopt:
        written += _transfer_panels(groups, coopt, out, "fig9_transfer_coopt",
                                    "Transfer of co-optimised bests by generation")
    return written


def fig10(runs: list[RunData], out: Path) -> list[Path]:
    coopt = [r for r in runs if r.group == "coopt" and r.genealogy]
    if not coopt:
        return []
    shares = {c: ([], []) for c in CONTROLLERS}
    for run in coopt:
        lineage, population = body_shares(run)
        shares[run.config.controller][0].extend(lineage[np.isfinite(lineage)])
        shares[run.config.controller][1].extend(population[np.isfinite(population)])
    present = [c for c in CONTROLLERS if shares[c][0] or shares[c][1]]
    fig, axes = plt.subplots(1, 2, figsize=(7, 3.5))
    for ax, which, title in ((axes[0], 0, "(a) champion lineages"), (axes[1], 1, "(b) whole populations")):
        data = [shares[c][which] for c in present]
        _boxes(ax, data, present)
        p = ranksum_p(*data) if len(data) == 2 else float("nan")
        ax.set_title(f"{title}\nrank-sum p = {p:.3g}" if np.isfinite(p) else title)
        ax.set_ylabel("BODY share of successful mutations")
        ax.set_ylim(-0.05, 1.05)
    fig.tight_layout()
    return _save(fig, out, "fig10_mutations")


def all_figures(runs: list[RunData], transfer_rows: list[dict], out: Path) -> list[Path]:
    return (fig3(runs, out) + fig6(runs, out) + fig7(runs, out) + fig8_9(runs, transfer_rows, out)
            + fig10(runs, out))
