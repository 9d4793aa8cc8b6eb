"""``ebmbd reproduce table2``: the paper's Table II on the UVMS task, with Fig. 7b and a video.

Runs MBD and EB-MBD (``ebmbd.envs.uvms.methods()``) on the same seeds, seed
chunk by seed chunk and alternating the methods, so an interrupted run has
comparable counts for both. Each finished trajectory is written atomically to
``DIR/records/`` (``--resume`` continues where a run stopped). Then it writes
``table2.json`` and ``table2.md`` (mean cost, success %, failure modes,
runtime per trajectory, the paper's figures beside ours),
``table2_wrist_paths.png`` (every wrist path of both methods around the box,
top and side views, like Fig. 7b), ``table2_iterates.png`` (the wrist path of
the iterate over one solve of each method, Fig. 7b proper) and
``table2_best_eb-mbd.gif`` (the best EB-MBD trajectory, rendered offscreen).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ebmbd.experiments import arguments, common, executor
from ebmbd.solver import solve

PAPER = {  # Table II of the paper (GPU): mean cost, success %, runtime (s)
    "mbd": (427.25, 22.0, 50.0),
    "eb-mbd": (362.94, 48.0, 53.0),
}
LABELS = {"mbd": "MBD", "eb-mbd": "EB-MBD"}
ORDER = ["mbd", "eb-mbd"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--trajectories", type=int, default=50, help="seeds per method (default 50)")
    p.add_argument("--chunk", type=int, default=2, help="seeds solved per vectorised batch (default 2)")
    p.add_argument("--methods", default=",".join(ORDER), help="comma-separated subset of " + ",".join(ORDER))
    p.add_argument("--backend", default="mujoco", help="rollout backend: mujoco (CPU, default) or mjx (GPU)")
    p.add_argument("--horizon", type=int, default=None, help="override the horizon H (default: Table II's)")
    p.add_argument(
        "--samples", type=int, default=None, help="override samples per step (default: Table II's)"
    )
    p.add_argument("--steps", type=int, default=None, help="override diffusion steps (default: Table II's)")
    p.add_argument(
        "--clearance",
        choices=("analytic", "mujoco", "analytic-generic"),
        default="analytic",
        help="g: analytic (hand-written UVMS problem, default), mujoco (ebmbd.MujocoProblem, "
        "MuJoCo distance sensors) or analytic-generic (ebmbd.MujocoProblem with the analytic "
        "clearance as its constraint)",
    )
    p.add_argument("--no-extras", action="store_true", help="skip the iterate figure and the video")
    arguments.add_run_arguments(p)
    arguments.add_executor_arguments(p)


REQUIRED = ("method", "seed", "cost", "margin", "feasible", "success", "outcome", "final_distance")
REQUIRED += ("runtime_s", "states", "wrist")


def outcome(success: bool, margin: float, inside: bool) -> str:
    """Classify a trajectory: success, collided (g < 0 somewhere) or stuck outside (feasible, wrist out)."""
    if success:
        return "success"
    if not margin >= 0:
        return "collided"
    return "stuck outside" if not inside else "other"


def _record(res, method: str, i: int) -> dict:
    r = res[i]
    success = bool(r.success)
    margin = float(r.margin)
    inside = bool(success or (r.extras["final_inside"]))
    return {
        "method": method,
        "seed": int(r.seed),
        "cost": float(r.cost),
        "margin": margin,
        "feasible": bool(r.feasible),
        "success": success,
        "outcome": outcome(success, margin, inside),
        "status": int(r.status),
        "final_distance": float(r.extras["final_distance"]),
        "runtime_s": float(r.runtime_s),
        "actions": r.actions,
        "states": r.states,
        "wrist": r.extras["wrist"],
        "clearance": r.extras["clearance"],
        "alive_fraction": r.history.alive_fraction,
    }


def _problem(args):
    from ebmbd.envs import uvms

    kwargs = {} if args.horizon is None else {"horizon": args.horizon}
    clearance = getattr(args, "clearance", "analytic")
    if clearance == "analytic-generic":
        return uvms.generic_problem(backend=args.backend, clearance="analytic", **kwargs)
    return uvms.problem(backend=args.backend, clearance=clearance, **kwargs)


def _methods(args) -> dict:
    from ebmbd.envs import uvms

    over = {k: v for k, v in (("num_samples", args.samples), ("num_steps", args.steps)) if v is not None}
    return {n: dataclasses.replace(m, **over) for n, m in uvms.methods().items()}


def settings(args, problem, method, seeds: list[int]) -> dict:
    """Everything a record depends on besides its seed (its fingerprint covers this)."""
    return {
        "method": common.method_settings(method),
        "problem": common.problem_settings(problem, backend=args.backend),
        "batch": max(1, min(args.chunk, len(seeds))),
    }


def run(
    rd: common.Run,
    problem,
    methods: dict,
    names: list[str],
    seeds: list[int],
    configs: dict,
    ex=None,
    factory=None,
) -> None:
    """Solve every (method, seed) without a valid record, chunk by chunk, alternating methods.

    ``ex``: the executor (:func:`executor.from_args`; None runs here); ``factory`` builds the
    problem in a Ray worker (the MuJoCo problem does not pickle).
    """
    todo = {n: rd.pending(n, seeds, configs[n], REQUIRED) for n in names}  # all checked up front
    total = len(names) * len(seeds)
    size = configs[names[0]]["batch"]
    jobs = []
    for part in common.chunks(seeds, size):
        for n in names:
            mine = [s for s in part if s in todo[n]]
            if not mine:
                continue
            record = functools.partial(_record_i, n)
            label = f"{n} seeds {mine[0]}..{mine[-1]}"
            jobs.append(
                executor.Job(n, configs[n], problem, methods[n], mine, size, record, factory, label=label)
            )
    with tqdm(total=total, desc="table2", unit="traj") as bar:
        bar.update(total - sum(len(t) for t in todo.values()))
        executor.run_jobs(rd, jobs, ex, bar)


def _record_i(method: str, res, i: int) -> dict:
    return _record(res, method, i)


def summarise(recs: dict[str, list[dict]]) -> dict:
    rows = {}
    for name, rs in recs.items():
        if not rs:
            continue
        cost = [common.to_float(r["cost"]) for r in rs]
        outcomes = [r["outcome"] for r in rs]
        rows[name] = {
            "trajectories": len(rs),
            "mean_cost": float(np.mean(cost)),
            "mean_cost_ci95": common.mean_ci(cost)[1],
            "success_pct": 100.0 * float(np.mean([r["success"] for r in rs])),
            "success_ci95_pct": [
                100.0 * v for v in common.wilson_interval(sum(bool(r["success"]) for r in rs), len(rs))
            ],
            "collided_pct": 100.0 * outcomes.count("collided") / len(rs),
            "stuck_outside_pct": 100.0 * outcomes.count("stuck outside") / len(rs),
            "feasible_pct": 100.0 * float(np.mean([r["feasible"] for r in rs])),
            "mean_final_distance": float(np.mean([r["final_distance"] for r in rs])),
            "runtime_s": float(np.mean([r["runtime_s"] for r in rs])),
            "paper": dict(zip(("mean_cost", "success_pct", "runtime_s"), PAPER[name], strict=True)),
        }
    return rows


def markdown(rows: dict) -> str:
    header = [
        "Algorithm",
        "N",
        "Mean cost (paper)",
        "Success % [95 % CI] (paper)",
        "Collided %",
        "Stuck outside %",
        "Mean final wrist distance (m)",
        "Runtime s/traj, 2-core CPU (paper, GPU)",
    ]
    body = []
    for name in ORDER:
        if name not in rows:
            continue
        r = rows[name]
        pc, ps, pt = PAPER[name]  # the success interval is Wilson's (common.wilson_interval)
        body.append(
            [
                LABELS[name],
                r["trajectories"],
                f"{r['mean_cost']:.1f} ± {r['mean_cost_ci95']:.1f} ({pc})",
                "{:.0f} [{:.0f}–{:.0f}] ({:.0f})".format(r["success_pct"], *r["success_ci95_pct"], ps),
                f"{r['collided_pct']:.0f}",
                f"{r['stuck_outside_pct']:.0f}",
                f"{r['mean_final_distance']:.3f}",
                f"{r['runtime_s']:.1f} ({pt:.0f})",
            ]
        )
    return common.markdown_table(header, body)


def _box_outline(ax, geo, plane: tuple[int, int]) -> None:
    from matplotlib.patches import Rectangle

    i, j = plane
    for c, h in zip(geo.wall_centre, geo.wall_half, strict=True):
        ax.add_patch(
            Rectangle((c[i] - h[i], c[j] - h[j]), 2 * h[i], 2 * h[j], color="tab:orange", alpha=0.35, lw=0)
        )
    ax.plot(geo.target[i], geo.target[j], "g*", ms=12, label="target")


def wrist_figure(path: Path, geo, panels: dict[str, list[tuple[np.ndarray, bool]]], title: str) -> None:
    """Wrist paths (list of (path (T, 3), success)) per panel, top (x-y) and side (x-z) views."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(panels), figsize=(6 * len(panels), 9), squeeze=False)
    for col, (label, paths) in enumerate(panels.items()):
        for row, (plane, names) in enumerate((((0, 1), "xy"), ((0, 2), "xz"))):
            ax = axes[row, col]
            _box_outline(ax, geo, plane)
            for p, c, lw in paths:
                ax.plot(p[:, plane[0]], p[:, plane[1]], color=c, lw=lw, alpha=0.8)
                ax.plot(p[-1, plane[0]], p[-1, plane[1]], "o", color=c, ms=3)
            ax.set_aspect("equal")
            ax.set_xlabel(f"{names[0]} (m)")
            ax.set_ylabel(f"{names[1]} (m)")
            ax.set_title(f"{label} ({'top' if row == 0 else 'side'} view)")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def figures(out: Path, problem, recs: dict[str, list[dict]]) -> None:
    panels = {}
    for n, rs in recs.items():
        if not rs:
            continue
        pct = 100 * np.mean([r["success"] for r in rs])
        panels[f"{LABELS[n]}: {len(rs)} trajectories, {pct:.0f}% success"] = [
            (np.asarray(r["wrist"]), "tab:green" if r["success"] else "tab:red", 1.0) for r in rs
        ]
    if panels:
        wrist_figure(
            out / "table2_wrist_paths.png",
            problem.geometry,
            panels,
            "Final wrist paths (green: success, red: failure)",
        )


def iterates_figure(out: Path, problem, methods: dict, names: list[str], seed: int = 0) -> None:
    """Fig. 7b: the iterate's wrist path over one solve of each method (redder, thicker: later)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import colormaps

    panels = {}
    cmap = colormaps["Reds"]
    for n in names:
        res = solve(problem, methods[n], seed=seed, diagnostics=True)
        its = np.asarray(res.history.iterates)
        pick = np.unique(np.linspace(0, len(its) - 1, 12).astype(int))
        sens, _ = problem.backend.rollout(problem.actions(its[pick]))
        from ebmbd.envs.uvms import task

        wrists = np.asarray(task.sensor(sens, problem.geometry, "wrist_pos"))
        frac = pick / max(1, len(its) - 1)
        panels[f"{LABELS[n]} (seed {seed})"] = [
            (w, cmap(0.25 + 0.75 * f), 0.5 + 2.5 * f) for w, f in zip(wrists, frac, strict=True)
        ]
    wrist_figure(
        out / "table2_iterates.png", problem.geometry, panels, "Wrist path of the iterate during one solve"
    )


def best_video(out: Path, problem, recs: list[dict]) -> Path | None:
    """Render the lowest-cost successful EB-MBD trajectory (lowest cost overall if none succeeded)."""
    if not recs:
        return None
    from ebmbd.envs.uvms import render

    ok = [r for r in recs if r["success"]] or recs
    best = min(ok, key=lambda r: common.to_float(r["cost"]))
    model = problem.info["model"]
    fps = 1.0 / problem.info["timestep"]
    return render.save_animation(
        model,
        np.asarray(best["states"]),
        out / "table2_best_eb-mbd.gif",
        fps=fps,
        stride=2,
        width=480,
        height=360,
    )


def main(args: argparse.Namespace) -> int:
    names = common.parse_names(args.methods, ORDER, "--methods")
    for flag in ("trajectories", "chunk", "horizon", "samples", "steps"):
        v = getattr(args, flag)
        if v is not None and v <= 0:
            raise ValueError(f"--{flag} must be positive, got {v}")
    from ebmbd.backends import BACKENDS

    if args.backend not in BACKENDS:  # before --out is created: a rejected run leaves nothing behind
        raise ValueError(f"unknown backend {args.backend!r}; choose one of: {', '.join(BACKENDS)}")
    ex = executor.from_args(args)
    problem = _problem(args)
    methods = _methods(args)
    seeds = list(range(args.trajectories))
    configs = {n: settings(args, problem, methods[n], seeds) for n in names}
    with common.open_run(
        args.out, "table2", force=args.force, resume=args.resume, recompute_stale=args.recompute_stale
    ) as r:
        out = r.out
        run(r, problem, methods, names, seeds, configs, ex, functools.partial(_problem, args))
        recs = r.load({n: seeds for n in names})
        rows = summarise(recs)
        md = markdown(rows)
        written = _write_outputs(args, out, problem, methods, names, recs, rows, md)
    print(md)
    print(f"wrote {', '.join(written)} in {out}")
    return 0


def _write_outputs(args, out: Path, problem, methods: dict, names: list[str], recs, rows, md) -> list[str]:
    settings = {
        "problem": {
            "backend": args.backend,
            "clearance": getattr(args, "clearance", "analytic"),
            "horizon": problem.horizon,
            "timestep_s": problem.info["timestep"],
            "control_weights": problem.control_weights,
            "action_scale": problem.action_scale,
        },
        "methods": {n: json.loads(json.dumps(dataclasses.asdict(methods[n]), default=str)) for n in names},
    }
    common.write_json_atomic(out / "table2.json", {"settings": settings, "rows": rows})
    common.write_text_atomic(out / "table2.md", md)
    figures(out, problem, recs)
    written = ["table2.json", "table2.md", "table2_wrist_paths.png"]
    if not args.no_extras:
        iterates_figure(out, problem, methods, names)
        written.append("table2_iterates.png")
        video = best_video(out, problem, recs.get("eb-mbd", []))
        if video is not None:
            written.append(video.name)
    return written
