"""``ebmbd reproduce comparison``: every method on the 2D tasks, a random field, a unicycle and UVMS.

Tasks (``--tasks``):

* ``2d-r0.45``, ``2d-r0.8``, ``2d-r1.0``: the paper's 2D map with circle radius 0.45, 0.8, 1.0
  (at 1.0 neighbouring circles touch; free space is joined only at those points).
* ``field``: a random field of 30 circles, radii U(0.3, 1.0), field seed ``--field-seed``
  (:mod:`ebmbd.envs.random_field`), the paper's point dynamics.
* ``field-unicycle``: the same field with unicycle dynamics.
* ``uvms``: the UVMS task (MuJoCo backend), when ``ebmbd.envs.uvms`` imports; only
  methods that run on host problems (not DirectNLP).

Methods (``--methods``): MBD, EB-MBD with the paper's fixed schedule, the library's default
EB-MBD (``EBMBD(num_samples=N, num_steps=S)``, only the budget's size taken), EB-MBD with
:class:`~ebmbd.barriers.AdaptiveBarrier` (min and sum aggregation; the sum variant
runs on the per-circle vector constraint), MPPI (infinite and penalty constraint
cost), constrained CEM, and the direct NLP (IPOPT) with the exact dynamics from a
straight line, from an EB-MBD solution, and the single-integrator relaxation.
Every sampling method uses the Table I budget (350 samples, 100 iterations) on
the circle tasks and the UVMS budget of :func:`ebmbd.envs.uvms.methods` on UVMS.

Writes one record per trajectory (resumable), then ``comparison.json``,
``comparison.md`` and ``comparison.png`` (mean cost and feasible % per task and
method, with 95 % confidence intervals over seeds).
"""

from __future__ import annotations

import argparse
import functools
import importlib
import math
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ebmbd.experiments import arguments, common, executor

CIRCLE_TASKS = ["2d-r0.45", "2d-r0.8", "2d-r1.0", "field", "field-unicycle"]
TASKS = CIRCLE_TASKS + ["uvms"]
METHODS = [
    "mbd",
    "eb-mbd",
    "eb-mbd-default",
    "eb-mbd-adaptive",
    "eb-mbd-adaptive-sum",
    "mppi",
    "mppi-penalty",
    "cem",
    "direct-nlp",
    "direct-nlp-warm",
    "direct-nlp-si",
]
LABELS = {
    "mbd": "MBD",
    "eb-mbd": "EB-MBD (fixed schedule)",
    "eb-mbd-default": "EB-MBD (default)",
    "eb-mbd-adaptive": "EB-MBD (adaptive, min)",
    "eb-mbd-adaptive-sum": "EB-MBD (adaptive, sum of logs)",
    "mppi": "MPPI (infinite cost)",
    "mppi-penalty": "MPPI (penalty)",
    "cem": "CEM (feasible-first)",
    "direct-nlp": "DirectNLP (exact, straight init)",
    "direct-nlp-warm": "DirectNLP (exact, EB-MBD init)",
    "direct-nlp-si": "DirectNLP (single-integrator relaxation)",
}
NLP = {"direct-nlp", "direct-nlp-warm", "direct-nlp-si"}
VECTOR = {"eb-mbd-adaptive-sum"}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seeds", type=int, default=50, help="seeds per sampling method and task (default 50)")
    p.add_argument(
        "--nlp-seeds", type=int, default=3, help="seeds per DirectNLP variant and task (default 3)"
    )
    p.add_argument("--uvms-seeds", type=int, default=5, help="seeds per method on UVMS (default 5; 0 skips)")
    p.add_argument("--field-seed", type=int, default=0, help="seed of the random obstacle field (default 0)")
    p.add_argument("--tasks", default=",".join(TASKS), help="comma-separated subset of " + ",".join(TASKS))
    p.add_argument(
        "--methods", default=",".join(METHODS), help="comma-separated subset of " + ",".join(METHODS)
    )
    p.add_argument("--chunk", type=int, default=25, help="seeds solved per vectorised batch (default 25)")
    arguments.add_run_arguments(p)
    arguments.add_executor_arguments(p)


REQUIRED = ("task", "method", "seed", "cost", "margin", "feasible", "runtime_s")


def build_problem(task: str, field_seed: int, vector: bool = False):
    """The problem of ``task``; ``vector`` asks for per-circle constraint entries."""
    from ebmbd.envs import obstacles2d, random_field

    if task.startswith("2d-r"):
        return obstacles2d.problem(radius=float(task[4:]), vector_constraint=vector)
    if task == "field":
        return random_field.problem(seed=field_seed, vector_constraint=vector)
    if task == "field-unicycle":
        return random_field.problem(seed=field_seed, dynamics="unicycle", vector_constraint=vector)
    if task == "uvms":
        return importlib.import_module("ebmbd.envs.uvms").problem(backend="mujoco")
    raise ValueError(f"unknown task {task!r}; choose from {', '.join(TASKS)}")


def build_method(name: str, task: str):
    """The preset ``name`` for ``task`` (no per-task tuning; on UVMS Table II budget, rule and noise)."""
    from ebmbd import presets

    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}; choose from {', '.join(METHODS)}")
    if task == "uvms":
        uvms = importlib.import_module("ebmbd.envs.uvms").methods()
        if name in uvms:
            return uvms[name]
        # every method gets Table II's budget, output rule and noise generator
        return presets.method(name, **presets.budget_of(uvms["eb-mbd"]))
    return presets.method(name, **presets.TABLE1_BUDGET)


def supported(name: str, task: str) -> bool:
    if task == "uvms":
        return name not in NLP and name not in VECTOR
    if name == "direct-nlp-si":
        return task != "field-unicycle"
    return True


def _record(res, i: int, task: str, name: str) -> dict:
    r = res[i]
    rec = {
        "task": task,
        "method": name,
        "seed": int(r.seed),
        "cost": float(r.cost),
        "margin": float(r.margin),
        "feasible": bool(r.feasible),
        "status": int(r.status),
        "message": str(r.message),
        "runtime_s": float(r.runtime_s),
    }
    if "success" in r.extras:
        rec["success"] = bool(np.asarray(r.extras["success"]))
    if "ipopt_status" in r.extras:
        rec["ipopt_status"] = str(r.extras["ipopt_status"])
    if r.states is not None and task != "uvms":
        rec["states"] = np.asarray(r.states)[:, :2]
    return rec


def group_name(task: str, name: str) -> str:
    return f"{task}__{name}"


@functools.cache
def _problem(task: str, field_seed: int, vector: bool):
    return build_problem(task, field_seed, vector)


def settings(task: str, name: str, seeds: list[int], chunk: int, field_seed: int) -> dict:
    """Everything a record of (task, method) depends on besides its seed (its fingerprint covers this).

    Building the problem and method here (cheap) lets the fingerprint hold their full
    configuration; the field seed is named explicitly since only the field tasks use it.
    """
    problem = _problem(task, field_seed, name in VECTOR)
    method = build_method(name, task)
    extra = {"task": task, "vector_constraint": name in VECTOR}
    if task.startswith("field"):
        extra["field_seed"] = field_seed
    return {
        "method": common.method_settings(method),
        "problem": common.problem_settings(problem, **extra),
        "batch": 1 if name in NLP else max(1, min(chunk, len(seeds))),
    }


def job(task: str, name: str, todo: list[int], config: dict, field_seed: int) -> executor.Job:
    """The seeds in ``todo`` of (task, method) as an executor job (a Ray worker builds the problem)."""
    problem = _problem(task, field_seed, name in VECTOR)
    factory = functools.partial(build_problem, task, field_seed, name in VECTOR)
    return executor.Job(
        group_name(task, name),
        config,
        problem,
        build_method(name, task),
        todo,
        config["batch"],
        functools.partial(_record_of, task, name),
        factory,
        label=f"{task} {name}",
    )


def _record_of(task: str, name: str, res, i: int) -> dict:
    return _record(res, i, task, name)


def run_group(
    run: common.Run, task: str, name: str, todo: list[int], config: dict, field_seed: int, bar, ex=None
) -> None:
    if not todo:
        return
    executor.run_jobs(run, [job(task, name, todo, config, field_seed)], ex, bar)


def _pct_ci(flags) -> tuple[float, float]:
    m, h = common.mean_ci([100.0 * float(f) for f in flags])
    return m, (0.0 if len(flags) > 1 and math.isnan(h) else h)


def summarise(records: dict[str, list[dict]], plan: dict[tuple[str, str], list[int]]) -> dict:
    rows: dict = {}
    for task, name in plan:
        recs = records[group_name(task, name)]
        if not recs:
            continue
        cost = [common.to_float(r["cost"]) for r in recs]
        feas = [r["feasible"] for r in recs]
        fc = [c for c, f in zip(cost, feas, strict=True) if f]
        runtimes = [r["runtime_s"] for r in recs]
        row = {
            "n": len(recs),
            "mean_cost": common.mean_ci(cost)[0],
            "mean_cost_ci95": common.mean_ci(cost)[1],
            "mean_cost_feasible": common.mean_ci(fc)[0] if fc else math.nan,
            "feasible_pct": _pct_ci(feas)[0],
            "feasible_pct_ci95": _pct_ci(feas)[1],
            "margin_median": float(np.median([common.to_float(r["margin"]) for r in recs])),
            "runtime_s": common.mean_ci(runtimes)[0],
            # batched solves record the batch's time per seed: with one batch there is no spread
            "runtime_s_ci95": common.mean_ci(runtimes)[1] if len(set(runtimes)) > 1 else math.nan,
        }
        if all("success" in r for r in recs):
            row["success_pct"], row["success_pct_ci95"] = _pct_ci([r["success"] for r in recs])
        if any("ipopt_status" in r for r in recs):
            statuses = [r.get("ipopt_status", "?") for r in recs]
            row["ipopt_status"] = {s: statuses.count(s) for s in sorted(set(statuses))}
        rows.setdefault(task, {})[name] = row
    return rows


def _fmt(v: float, h: float, digits: int = 1) -> str:
    if not math.isfinite(v):
        return "n/a"
    return f"{v:.{digits}f}" + ("" if not math.isfinite(h) else f" ± {h:.{digits}f}")


def markdown(rows: dict) -> str:
    parts = []
    for task, by_method in rows.items():
        header = ["Method", "N", "Mean cost", "Feasible %"]
        uvms = any("success_pct" in r for r in by_method.values())
        if uvms:
            header.append("Success %")
        header += ["Margin median", "Runtime s/solve", "Notes"]
        body = []
        for name in METHODS:
            if name not in by_method:
                continue
            r = by_method[name]
            line = [
                LABELS[name],
                r["n"],
                _fmt(r["mean_cost"], r["mean_cost_ci95"]),
                _fmt(r["feasible_pct"], r["feasible_pct_ci95"], 0),
            ]
            if uvms:
                line.append(_fmt(r.get("success_pct", math.nan), r.get("success_pct_ci95", math.nan), 0))
            notes = ""
            if "ipopt_status" in r:
                notes = "IPOPT: " + ", ".join(f"{k} ×{v}" for k, v in r["ipopt_status"].items())
            line += [f"{r['margin_median']:.3f}", _fmt(r["runtime_s"], r["runtime_s_ci95"], 3), notes]
            body.append(line)
        parts.append(f"### {task}\n\n" + common.markdown_table(header, body))
    return "\n".join(parts)


def figure(rows: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(rows)
    names = [m for m in METHODS if any(m in rows[t] for t in tasks)]
    fig, axes = plt.subplots(2, 1, figsize=(max(8, 1.6 * len(tasks) * len(names) / 4), 7), sharex=True)
    width = 0.8 / max(len(names), 1)
    x = np.arange(len(tasks))
    palette = list(plt.get_cmap("tab10").colors) + ["black", "gold", "navy", "lime"]  # > 10 methods
    for j, n in enumerate(names):
        cost = [rows[t].get(n, {}).get("mean_cost", np.nan) for t in tasks]
        cost_h = [rows[t].get(n, {}).get("mean_cost_ci95", np.nan) for t in tasks]
        feas = [rows[t].get(n, {}).get("feasible_pct", np.nan) for t in tasks]
        feas_h = [rows[t].get(n, {}).get("feasible_pct_ci95", np.nan) for t in tasks]
        pos = x - 0.4 + width * (j + 0.5)
        color = palette[j % len(palette)]
        axes[0].bar(pos, cost, width, yerr=np.nan_to_num(cost_h), label=LABELS[n], capsize=2, color=color)
        axes[1].bar(pos, feas, width, yerr=np.nan_to_num(feas_h), capsize=2, color=color)
    axes[0].set_ylabel("mean cost (95 % CI)")
    axes[0].set_yscale("log")
    axes[1].set_ylabel("feasible % (95 % CI)")
    axes[1].set_ylim(0, 105)
    axes[1].set_xticks(x, tasks)
    axes[0].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _uvms_available() -> bool:
    try:
        importlib.import_module("ebmbd.envs.uvms")
    except Exception:  # noqa: BLE001 - any import failure means the task is unavailable here
        return False
    return True


def _names(text: str, allowed: list[str], what: str) -> list[str]:
    return common.parse_names(text, allowed, f"--{what}")


def main(args: argparse.Namespace) -> int:
    tasks = _names(args.tasks, TASKS, "tasks")
    names = _names(args.methods, METHODS, "methods")
    for flag in ("seeds", "chunk"):
        if getattr(args, flag) <= 0:
            raise ValueError(f"--{flag} must be positive, got {getattr(args, flag)}")
    for flag in ("nlp_seeds", "uvms_seeds", "field_seed"):
        if getattr(args, flag) < 0:
            raise ValueError(f"--{flag.replace('_', '-')} must be >= 0, got {getattr(args, flag)}")
    if "uvms" in tasks and (args.uvms_seeds == 0 or not _uvms_available()):
        print(
            "skipping uvms: "
            + ("--uvms-seeds 0" if args.uvms_seeds == 0 else "ebmbd.envs.uvms not importable")
        )
        tasks.remove("uvms")
    plan: dict[tuple[str, str], list[int]] = {}
    for task in tasks:
        for n in names:
            if not supported(n, task):
                continue
            count = args.nlp_seeds if n in NLP else (args.uvms_seeds if task == "uvms" else args.seeds)
            if count:
                plan[(task, n)] = list(range(count))
    if not plan:
        raise ValueError(
            "nothing to run: no chosen method supports the chosen tasks with a positive seed count"
        )
    ex = executor.from_args(args)
    configs = {key: settings(*key, seeds, args.chunk, args.field_seed) for key, seeds in plan.items()}
    with common.open_run(
        args.out, "comparison", force=args.force, resume=args.resume, recompute_stale=args.recompute_stale
    ) as run:
        out = run.out
        todo = {
            key: run.pending(group_name(*key), seeds, configs[key], REQUIRED) for key, seeds in plan.items()
        }
        total = sum(len(s) for s in plan.values())
        with tqdm(total=total, desc="comparison", unit="solve") as bar:
            bar.update(total - sum(len(t) for t in todo.values()))
            jobs = [job(*key, todo[key], configs[key], args.field_seed) for key in plan if todo[key]]
            executor.run_jobs(run, jobs, ex, bar)
        records = run.load({group_name(*key): seeds for key, seeds in plan.items()})
        rows = summarise(records, plan)
        md = markdown(rows)
        _write_outputs(args, out, tasks, names, rows, md)
    print(md)
    print(f"wrote {out / 'comparison.json'}, {out / 'comparison.md'} and {out / 'comparison.png'}")
    return 0


def _write_outputs(args, out: Path, tasks, names, rows, md) -> None:
    settings = {
        "seeds": args.seeds,
        "nlp_seeds": args.nlp_seeds,
        "uvms_seeds": args.uvms_seeds,
        "field_seed": args.field_seed,
        "tasks": tasks,
        "methods": names,
    }
    common.write_json_atomic(out / "comparison.json", {"settings": settings, "rows": rows})
    common.write_text_atomic(out / "comparison.md", md)
    figure(rows, out / "comparison.png")
