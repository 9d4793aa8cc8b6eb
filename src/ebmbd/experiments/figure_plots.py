"""Plotting for ``ebmbd reproduce figures``: pictures from what the computations return.

Only matplotlib code lives here; :mod:`ebmbd.experiments.figures` computes and records. Each
``plot_*`` function takes the output folder and the data its computation returned for the
picture, and writes one PNG.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ebmbd.experiments import common

DPI = 100


_arr = common.floats


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _finish(plt, fig, path: Path, title: str, fontsize: float = 9) -> None:
    """Title ``fig``, lay it out, write it to ``path`` and close it."""
    fig.suptitle(title, fontsize=fontsize)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def plot_degradation(out: Path, panels: dict, trajectories: int) -> None:
    """Fig. 2: the paths of each radius on its map, feasible and not; writes degradation.png.

    ``panels`` maps a panel title to ``{"radius", "paths" (list of (H+1, 2)), "feasible"}``.
    """
    from ebmbd.envs.obstacles2d import grid_circles
    from ebmbd.plotting import draw_map, draw_paths

    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(9.6, 4.6))
    for ax, (title, d) in zip(axes, panels.items(), strict=True):
        draw_map(ax, grid_circles(d["radius"]), (-1.0, -2.0), (5.0, 3.0))
        draw_paths(ax, d["paths"], d["feasible"], alpha=0.35, lw=1.0)
        ax.set_title(title, fontsize=8)
    _finish(
        plt,
        fig,
        out / "degradation.png",
        f"Fig. 2: MBD degrades as obstacles grow ({trajectories} trajectories each)",
        fontsize=10,
    )


def plot_mountain(out: Path, data: dict) -> None:
    """Fig. 3: g + c_s, Ĵ and the normalised density at several progresses; writes mountain.png.

    ``data`` is :func:`ebmbd.experiments.figures.mountain_data`'s result.
    """
    x = np.asarray(data["x"])
    plt = _plt()
    fig, axes = plt.subplots(3, 1, figsize=(6.4, 7.2), sharex=True)
    cmap = plt.get_cmap("viridis")
    n = len(data["curves"])
    for i, c in enumerate(data["curves"]):
        col = cmap(i / max(n - 1, 1))
        lab = f"c_s = {c['offset']:.2f} (progress {c['progress']:.2f})"
        axes[0].plot(x, c["relaxed"], color=col, label=lab)
        jh = np.where(np.isfinite(c["j_hat"]), c["j_hat"], np.nan)
        axes[1].plot(x, jh, color=col)
        axes[2].plot(x, c["density"], color=col)
    axes[0].axhline(0, color="k", lw=0.8)
    axes[0].set_ylabel("g(x) + c_s")
    axes[0].legend(fontsize=7)
    axes[1].plot(x, data["J"], "k--", lw=0.8, label="J (no barrier)")
    axes[1].set_ylim(-1, 8)
    axes[1].set_ylabel("Ĵ = J + b(x, s)")
    axes[1].legend(fontsize=7)
    axes[2].set_ylabel("normalised density")
    axes[2].set_xlabel("x")
    for ax in axes:
        ax.axvspan(-1, 1, color="tab:green", alpha=0.08)
        ax.grid(alpha=0.25)
    s = data["settings"]
    _finish(
        plt,
        fig,
        out / "mountain.png",
        f"Fig. 3: |x| ≤ 1, J = ½(x - {s['x_goal']})², μ = {s['mu']}, λ = {s['temperature']}, "
        f"κ = {s['kappa']}",
        fontsize=9,
    )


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
    _finish(
        plt,
        fig,
        out / "kappa_sweep.png",
        f"Fig. 5: κ sweep, μ = 10, 2D task, target (3, 5), mean of {n_seeds} seeds",
        fontsize=10,
    )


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
    _finish(
        plt,
        fig,
        out / "bound.png",
        f"Theorem 1 vs measurement: g = wᵀx + b, J = L wᵀx + ε/2‖x⊥‖², d = {t['dim']}, μ = {t['mu']}, "
        f"L_J = {consts['L_J']:.3f}, R = {consts['R']:.3f}, {n_seeds} seeds × 200 samples",
        fontsize=9,
    )


def plot_iterates(out: Path, recs: dict, info: dict, every: int, seed: int) -> None:
    """Like Fig. 7b: the iterate's path every ``every`` steps, one panel per method; writes iterates.png.

    ``recs`` maps a method name to its record (``steps``, ``states`` (n, H+1, 2), ``cost``,
    ``feasible``); ``info`` is the 2D problem's ``info`` (circles, start, target).
    """
    from ebmbd.plotting import draw_map

    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.8))
    cmap = plt.get_cmap("Reds")
    for ax, (name, r) in zip(axes, recs.items(), strict=True):
        draw_map(ax, info["circles"], info["start"], info["target"])
        steps = r["steps"]
        S = steps[-1] + 1
        for k, st in zip(steps, r["states"], strict=True):
            st = np.asarray(st)
            f = (k + 1) / S
            ax.plot(st[:, 0], st[:, 1], color=cmap(0.25 + 0.75 * f), lw=0.4 + 2.2 * f, zorder=3)
        ax.set_title(
            f"{name}: iterate every {every} steps, seed {seed}; "
            f"final cost {r['cost']:.0f}, {'feasible' if r['feasible'] else 'infeasible'}",
            fontsize=8,
        )
    _finish(
        plt,
        fig,
        out / "iterates.png",
        "Intermediate iterates (like Fig. 7b), 2D task, target (3, 5), 440 samples, λ = 0.1: "
        "wider and redder towards the end",
        fontsize=9,
    )
