"""Matplotlib figures for the 2D task (headless, Agg backend)."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402


def draw_map(ax, circles: np.ndarray, start, target, xlim=(-3, 7.5), ylim=(-4, 6)) -> None:
    """Obstacles (red), start (triangle) and target (star) on ``ax``."""
    for cx, cy, r in np.asarray(circles):
        ax.add_patch(Circle((cx, cy), r, color="tab:red", alpha=0.55, lw=0, zorder=1))
    ax.scatter(*start, marker="^", s=70, color="black", zorder=5, label="start")
    ax.scatter(*target, marker="*", s=160, color="tab:blue", zorder=5, label="target")
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal", "box")
    ax.grid(alpha=0.25)


def draw_paths(ax, paths: Sequence[np.ndarray], feasible=None, alpha=0.35, lw=1.2, color=None) -> None:
    """Trajectories (each (T, 2)); feasible ones green, colliding ones orange unless ``color``."""
    for i, p in enumerate(paths):
        ok = True if feasible is None else bool(feasible[i])
        c = color or ("tab:green" if ok else "tab:orange")
        ax.plot(p[:, 0], p[:, 1], color=c, alpha=alpha, lw=lw, zorder=3)


def trajectory_figure(
    panels: dict[str, dict], circles, start, target, path: str, ncols: int | None = None, legend: bool = False
) -> None:
    """One panel per entry: ``{"title": {"paths": [...], "feasible": [...]}}``; saved to ``path``.

    ``legend=True`` adds a legend to every panel: feasible (green) and infeasible (orange)
    outputs, start and target.
    """
    n = len(panels)
    ncols = ncols or n
    nrows = int(np.ceil(n / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.2 * ncols, 4.2 * nrows), squeeze=False)
    for ax, (title, d) in zip(axes.flat, panels.items(), strict=False):
        draw_map(ax, circles, start, target)
        draw_paths(ax, d["paths"], d.get("feasible"), alpha=d.get("alpha", 0.35), lw=d.get("lw", 1.2))
        ax.set_title(title, fontsize=10)
        if legend:
            from matplotlib.lines import Line2D

            handles = [
                Line2D([], [], color="tab:green", lw=1.5, label="feasible output"),
                Line2D([], [], color="tab:orange", lw=1.5, label="infeasible output"),
                Line2D([], [], marker="^", color="black", ls="", label="start"),
                Line2D([], [], marker="*", color="tab:blue", ls="", ms=10, label="target"),
            ]
            ax.legend(handles=handles, loc="lower right", fontsize=7, framealpha=0.85)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def draw_boxes(ax, boxes: np.ndarray) -> None:
    """Rotated boxes (red), rows (cx, cy, half-width, half-height, angle in radians)."""
    from matplotlib.patches import Polygon

    for cx, cy, hx, hy, a in np.asarray(boxes).reshape(-1, 5):
        corners = np.array([(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)])
        rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        ax.add_patch(Polygon(corners @ rot.T + (cx, cy), color="tab:red", alpha=0.55, lw=0, zorder=1))
