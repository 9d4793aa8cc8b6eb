"""Plotting for ``ebmbd reproduce figures``: pictures from the records the computations write.

Only matplotlib code lives here; :mod:`ebmbd.experiments.figures` computes and records.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ebmbd.experiments import common

DPI = 100


def _arr(v) -> np.ndarray:
    """A JSON list back to floats (``common`` writes ±inf as strings and NaN as null)."""
    a = np.asarray(v, dtype=object)
    return np.vectorize(common.to_float, otypes=[float])(a) if a.size else np.zeros(a.shape)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_kappa(out: Path, recs: dict, table: dict, S: int, n_seeds: int) -> None:
    """Fig. 5: dead and violating samples per step, and final cost against κ; writes kappa_sweep.png."""
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    names = [n for n in recs if n != "mbd"]
    cmap = plt.get_cmap("plasma")
    steps = np.arange(S)
    for i, n in enumerate(names):
        col = cmap(0.85 * i / max(len(names) - 1, 1))
        axes[0].plot(steps, _arr(recs[n]["dead_pct"]), color=col, label=f"κ = {n.split('=')[1]}")
        axes[1].plot(steps, _arr(recs[n]["violating_pct"]), color=col)
    if "mbd" in recs:
        for ax, key in ((axes[0], "dead_pct"), (axes[1], "violating_pct")):
            ax.plot(steps, _arr(recs["mbd"][key]), "k--", lw=1, label="MBD")
    axes[0].set_title("dead samples: g + c_s ≤ 0 (zero weight)", fontsize=9)
    axes[1].set_title("constraint-violating samples: g < 0", fontsize=9)
    for ax in axes[:2]:
        ax.set_xlabel("reverse diffusion step k")
        ax.set_ylabel("% of samples")
        ax.set_ylim(-3, 103)
        ax.grid(alpha=0.25)
    axes[0].legend(fontsize=7)
    ks = [table[n]["kappa"] for n in names]
    mc = [table[n]["final_cost_mean"] for n in names]
    ci = [table[n]["final_cost_ci95"] for n in names]
    feas = [table[n]["feasible_pct"] for n in names]
    axes[2].errorbar(
        ks, mc, yerr=np.nan_to_num(ci), fmt="o-", color="tab:blue", capsize=3, label="EB-MBD ± 95% CI"
    )
    twin = axes[2].twinx()
    twin.plot(ks, feas, "s:", color="tab:green", ms=4)
    twin.set_ylabel("feasible outputs (%)", color="tab:green")
    twin.set_ylim(-3, 103)
    if "mbd" in table:
        axes[2].axhline(table["mbd"]["final_cost_mean"], color="k", ls="--", lw=1, label="MBD")
        axes[2].legend(fontsize=7)
    axes[2].set_xscale("log")
    axes[2].set_xlabel("κ")
    axes[2].set_ylabel("mean final cost")
    axes[2].set_title("final cost against κ", fontsize=9)
    axes[2].grid(alpha=0.25)
    fig.suptitle(f"Fig. 5: κ sweep, μ = 10, 2D task, target (3, 5), mean of {n_seeds} seeds", fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "kappa_sweep.png", dpi=DPI)
    plt.close(fig)


def plot_bound(out: Path, results: dict, consts: dict, n_seeds: int, t: dict) -> None:
    """Theorem 1 against measurement, for the linear task ``t``; writes bound.png."""
    plt = _plt()
    fig, axes = plt.subplots(2, len(results), figsize=(6 * len(results), 6.6), sharex=True, squeeze=False)
    for j, (kap, r) in enumerate(results.items()):
        ax = axes[0, j]
        steps = np.arange(len(r["alive_mean"]))
        ax.fill_between(steps, _arr(r["alive_q05"]), _arr(r["alive_q95"]), color="tab:blue", alpha=0.2)
        ax.plot(
            steps, _arr(r["alive_mean"]), color="tab:blue", label="measured alive fraction (mean, 5-95 %)"
        )
        ax.plot(steps, _arr(r["exact_mean"]), color="tab:cyan", ls=":", label="exact P(alive) at the iterate")
        ax.plot(steps, _arr(r["lemma1_mean"]), color="tab:green", ls="--", label="Lemma 1 at the iterate")
        ax.plot(steps, _arr(r["theorem1"]), color="tab:red", lw=2, label="Theorem 1 (paper, x_s = x*)")
        ax.plot(
            steps,
            _arr(r["theorem1_weighted_mean"]),
            color="tab:orange",
            lw=1.5,
            ls="-.",
            label="Theorem 1 (weighted mean = x*)",
        )
        ax.set_ylim(-0.02, 1.02)
        ax.set_ylabel("P(sample alive)")
        ax.set_title(
            f"κ = {kap}: pooled measurement significantly below Theorem 1 at "
            f"{len(r['pooled_violated_steps'])} steps {r['pooled_violated_steps'][:6]}",
            fontsize=9,
        )
        ax.grid(alpha=0.25)
        if j == 0:
            ax.legend(fontsize=7, loc="lower left")
        ax = axes[1, j]
        ax.semilogy(
            steps,
            _arr(r["layer_mean"]),
            color="tab:blue",
            label="g(x_s) + c_{s+1} at the iterate, mean over seeds",
        )
        ax.semilogy(steps, _arr(r["layer_min"]), color="tab:blue", ls=":", label="min over seeds")
        ax.axhline(t["mu"] / consts["L_J"], color="tab:red", label="μ/L_J (Theorem 1's boundary layer)")
        ax.set_xlabel("reverse diffusion step k")
        ax.set_ylabel("distance to relaxed boundary")
        ax.set_title("Assumption 3 check: the proof needs g(x_s) + c_{s+1} ≥ μ/L_J", fontsize=9)
        ax.grid(alpha=0.25, which="both")
        if j == 0:
            ax.legend(fontsize=7)
    fig.suptitle(
        f"Theorem 1 vs measurement: g = wᵀx + b, J = L wᵀx + ε/2‖x⊥‖², d = {t['dim']}, μ = {t['mu']}, "
        f"L_J = {consts['L_J']:.3f}, R = {consts['R']:.3f}, {n_seeds} seeds × 200 samples",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(out / "bound.png", dpi=DPI)
    plt.close(fig)
