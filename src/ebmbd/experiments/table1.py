"""``ebmbd reproduce table1``: the paper's Table I on the 2D task, with Fig. 4 and Fig. 6.

Runs MBD, EB-MBD, Projected MBD and DPCC-MBD at Table I settings, writes
one record per trajectory (resumable), then ``table1.json``, ``table1.md``,
``table1_distributions.png`` (every trajectory of MBD and EB-MBD over the
map, like Fig. 4), ``table1_all_methods.png`` (every trajectory per method)
and ``table1_typical.png`` (the median-cost trajectory per method, like Fig. 6).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ebmbd.envs import obstacles2d
from ebmbd.experiments import arguments, common, executor

PAPER = {  # Table I of the paper (RTX 3070): mean cost, mean final distance, runtime (s)
    "mbd": (514.6, 4.3590, 0.0382),
    "projected-mbd": (533.2, 4.8517, 49.6752),
    "dpcc-mbd": (479.5, 3.8221, 7.3621),
    "eb-mbd": (234.7, 0.2285, 0.0383),
}
LABELS = {
    "mbd": "MBD",
    "projected-mbd": "Projected MBD",
    "dpcc-mbd": "DPCC-MBD",
    "eb-mbd": "EB-MBD",
}
ORDER = ["mbd", "projected-mbd", "dpcc-mbd", "eb-mbd"]
PROJECTION = {"projected-mbd", "dpcc-mbd"}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--trajectories", type=int, default=50, help="seeds for MBD and EB-MBD (default 50)")
    p.add_argument(
        "--projection-trajectories",
        type=int,
        default=5,
        help="seeds for the slow projection baselines (default 5; 0 skips them)",
    )
    p.add_argument("--chunk", type=int, default=25, help="seeds solved per vectorised batch (default 25)")
    p.add_argument("--methods", default=",".join(ORDER), help="comma-separated subset of " + ",".join(ORDER))
    arguments.add_run_arguments(p)
    arguments.add_executor_arguments(p)


REQUIRED = ("method", "seed", "cost", "margin", "feasible", "final_distance", "runtime_s", "states")


def _record(res, problem, method: str, i: int) -> dict:
    r = res[i]
    return {
        "method": method,
        "seed": int(r.seed),
        "cost": float(r.cost),
        "margin": float(r.margin),
        "feasible": bool(r.feasible),
        "status": int(r.status),
        "final_distance": float(obstacles2d.final_distance(r.states, problem.info["target"])),
        "runtime_s": float(r.runtime_s),
        "actions": r.actions,
        "states": r.states,
        "alive_fraction": r.history.alive_fraction,
    }


def batch_size(name: str, seeds: list[int], chunk: int) -> int:
    """Seeds per vectorised solve: one for the projection baselines, else ``chunk`` (at most all seeds)."""
    return 1 if name in PROJECTION else max(1, min(chunk, len(seeds)))


def settings(problem, name: str, method, seeds: list[int], chunk: int) -> dict:
    """Everything a record of ``name`` depends on besides its seed (its fingerprint covers this)."""
    return {
        "method": common.method_settings(method),
        "problem": common.problem_settings(problem),
        "batch": batch_size(name, seeds, chunk),
    }


def job(problem, name: str, method, todo: list[int], size: int, config: dict) -> executor.Job:
    """The seeds in ``todo`` of ``name``, in vectorised chunks of ``size``, as an executor job."""
    return executor.Job(
        name, config, problem, method, todo, size, lambda res, i: _record(res, problem, name, i)
    )


def run_method(
    run: common.Run, problem, name: str, method, todo: list[int], size: int, config: dict, bar, ex=None
) -> None:
    """Solve the seeds in ``todo``, in vectorised chunks of ``size``, writing each record."""
    executor.run_jobs(run, [job(problem, name, method, todo, size, config)], ex, bar)


def summarise(recs_by_group: dict[str, list[dict]]) -> dict:
    rows = {}
    for name, recs in recs_by_group.items():
        if not recs:
            continue
        cost = [common.to_float(r["cost"]) for r in recs]
        fd = [r["final_distance"] for r in recs]
        margin = [common.to_float(r["margin"]) for r in recs]
        rows[name] = {
            "trajectories": len(recs),
            "mean_cost": float(np.mean(cost)),
            "mean_cost_ci95": common.mean_ci(cost)[1],
            "mean_final_distance": float(np.mean(fd)),
            "feasible_pct": 100.0 * float(np.mean([r["feasible"] for r in recs])),
            "margin_min": float(np.min(margin)),
            "margin_median": float(np.median(margin)),
            "runtime_s": float(np.mean([r["runtime_s"] for r in recs])),
            "paper": dict(zip(("mean_cost", "mean_final_distance", "runtime_s"), PAPER[name], strict=True)),
        }
    return rows


def markdown(rows: dict) -> str:
    header = [
        "Algorithm",
        "N",
        "Mean cost (paper)",
        "Mean final distance (paper)",
        "Feasible %",
        "Margin min / median",
        "Runtime s/traj (paper, RTX 3070)",
    ]
    body = []
    for name in ORDER:
        if name not in rows:
            continue
        r = rows[name]
        pc, pd, pt = PAPER[name]
        body.append(
            [
                LABELS[name],
                r["trajectories"],
                f"{r['mean_cost']:.1f} ({pc})",
                f"{r['mean_final_distance']:.4f} ({pd})",
                f"{r['feasible_pct']:.0f}",
                f"{r['margin_min']:.3f} / {r['margin_median']:.3f}",
                f"{r['runtime_s']:.4f} ({pt})",
            ]
        )
    return common.markdown_table(header, body)


def figures(out: Path, problem, recs: dict[str, list[dict]]) -> None:
    from ebmbd.plotting import trajectory_figure

    info = problem.info

    def panel(n, rs):
        paths = [np.asarray(r["states"]) for r in rs]
        feas = [r["feasible"] for r in rs]
        pct = 100 * np.mean(feas) if feas else 0
        return f"{LABELS[n]}: {len(rs)} trajectories, {pct:.0f}% feasible", {
            "paths": paths,
            "feasible": feas,
        }

    dist = dict(panel(n, recs[n]) for n in ("mbd", "eb-mbd") if recs.get(n))
    if dist:
        trajectory_figure(
            dist, info["circles"], info["start"], info["target"], str(out / "table1_distributions.png")
        )
    allm = dict(panel(n, recs[n]) for n in ORDER if recs.get(n))
    if allm:
        trajectory_figure(
            allm, info["circles"], info["start"], info["target"], str(out / "table1_all_methods.png")
        )
    typical = {}
    for n in ORDER:
        rs = recs.get(n)
        if not rs:
            continue
        costs = np.array([common.to_float(r["cost"]) for r in rs])
        r = rs[int(np.argsort(costs)[len(costs) // 2])]
        typical[f"{LABELS[n]} (median cost {common.to_float(r['cost']):.1f})"] = {
            "paths": [np.asarray(r["states"])],
            "feasible": [r["feasible"]],
            "alpha": 1.0,
            "lw": 2.0,
        }
    if typical:
        trajectory_figure(
            typical, info["circles"], info["start"], info["target"], str(out / "table1_typical.png")
        )


def main(args: argparse.Namespace) -> int:
    names = common.parse_names(args.methods, ORDER, "--methods")
    if args.trajectories <= 0:
        raise ValueError(f"--trajectories must be positive, got {args.trajectories}")
    if args.projection_trajectories < 0:
        raise ValueError(f"--projection-trajectories must be >= 0, got {args.projection_trajectories}")
    if args.chunk <= 0:
        raise ValueError(f"--chunk must be positive, got {args.chunk}")
    ex = executor.from_args(args)
    problem = obstacles2d.problem()
    methods = obstacles2d.methods()
    groups = {}
    for n in names:
        count = args.projection_trajectories if n in PROJECTION else args.trajectories
        if count:
            groups[n] = list(range(count))
    if not groups:
        raise ValueError("nothing to run: every chosen method has 0 trajectories")
    configs = {n: settings(problem, n, methods[n], seeds, args.chunk) for n, seeds in groups.items()}
    with common.open_run(
        args.out, "table1", force=args.force, resume=args.resume, recompute_stale=args.recompute_stale
    ) as run:
        out = run.out
        # check every existing record before solving anything
        todo = {n: run.pending(n, seeds, configs[n], REQUIRED) for n, seeds in groups.items()}
        total = sum(len(s) for s in groups.values())
        with tqdm(total=total, desc="table1", unit="traj") as bar:
            bar.update(total - sum(len(t) for t in todo.values()))
            jobs = [job(problem, n, methods[n], todo[n], configs[n]["batch"], configs[n]) for n in groups]
            executor.run_jobs(run, jobs, ex, bar)
        recs = run.load(groups)
        rows = summarise(recs)
        md = markdown(rows)
        common.write_json_atomic(out / "table1.json", {"settings": _settings(methods), "rows": rows})
        common.write_text_atomic(out / "table1.md", md)
        figures(out, problem, recs)
    print(md)
    print(f"wrote {out / 'table1.json'}, {out / 'table1.md'} and figures in {out}")
    return 0


def _settings(methods) -> dict:
    import dataclasses

    return {n: json.loads(json.dumps(dataclasses.asdict(m), default=str)) for n, m in methods.items()}
