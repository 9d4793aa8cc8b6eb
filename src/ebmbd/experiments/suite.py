"""``ebmbd reproduce suite``: every method on the generalisation suite's task families.

Runs MBD, EB-MBD with the paper's schedule, the default EB-MBD, MPPI and CEM on the
tasks of :mod:`ebmbd.envs.families` (tune or test seeds), one solve per task (solver
seed = task seed). One compiled solve serves all the tasks of a family: the tasks'
arrays are stacked and the solver's loop (``ebmbd.solver.run``, the loop ``ebmbd.solve``
runs) is vmapped over them, so the cost of compiling does not grow with the seeds.

Per family and method it reports feasible % and arrived % (feasible and
‖p_H - p_r‖ <= the family's threshold) with 95 % Wilson intervals, the cost
relative to the best feasible plan any method found on that task (median over
tasks where the method is feasible), and the runtime per task. Feasibility is
recomputed in NumPy (float64) from the returned actions by
:mod:`ebmbd.envs.families_check`, independently of the JAX evaluator; the record
keeps both, and the table counts a plan as feasible only where both agree.

One JSON record per (family, method, task seed) under ``OUT/records/``; ``--resume``
skips recorded ones. Writes ``suite.json``, ``suite.md`` and ``suite.png``.
"""

from __future__ import annotations

import argparse
import math
import time
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ebmbd.envs import families as F
from ebmbd.experiments import arguments, common
from ebmbd.noise import GENERATORS

METHODS = ("mbd", "eb-mbd-paper", "eb-mbd", "mppi", "cem")
#: Reference solvers, run only when named in ``--methods``: they enter "cost / best".
REFERENCES = ("shooting-nlp", "eb-mbd-10x")
#: Measured candidates for the default, run only when named in ``--methods``.
CANDIDATES = (
    "eb-mbd-smooth-half",
    "eb-mbd-binding",
    "eb-mbd-floor-linear",
    "eb-mbd-law-floor",
    "eb-mbd-white",
)
LABELS = {
    "mbd": "MBD",
    "eb-mbd-paper": "EB-MBD (paper schedule)",
    "eb-mbd": "EB-MBD (default)",
    "mppi": "MPPI",
    "cem": "CEM",
    "shooting-nlp": "SLSQP shooting, 4 starts",
    "eb-mbd-10x": "EB-MBD (default), 10x samples",
    "eb-mbd-smooth-half": "EB-MBD (half smooth noise)",
    "eb-mbd-binding": "EB-MBD (calibrated where the constraint binds)",
    "eb-mbd-floor-linear": "EB-MBD (spread floor, linear close where the first samples are clear)",
    "eb-mbd-law-floor": "EB-MBD (the paper's offset law in sample units as a gated floor)",
    "eb-mbd-white": "EB-MBD (default, white noise only)",
}


def methods(num_samples: int, num_steps: int) -> dict:
    """The suite's methods at ``num_samples`` x ``num_steps``; ``"eb-mbd"`` is ``EBMBD`` with its defaults.

    The references: ``"shooting-nlp"`` (:class:`ebmbd.methods.shooting.ShootingNLP`, SLSQP
    on the decision with JAX gradients from 4 random starts) and ``"eb-mbd-10x"`` (the
    default EB-MBD with 10 times the samples).
    """
    from ebmbd.barriers import AdaptiveBarrier
    from ebmbd.methods import CEM, EBMBD, MBD, MPPI
    from ebmbd.methods.shooting import ShootingNLP
    from ebmbd.presets import PAPER_2D_BARRIER

    size = dict(num_samples=num_samples, num_steps=num_steps)
    return {
        "mbd": MBD(**size, temperature=0.01),
        "eb-mbd-paper": EBMBD(**size, temperature=0.01, barrier=PAPER_2D_BARRIER),
        "eb-mbd": EBMBD(**size),
        "mppi": MPPI(**size),
        "cem": CEM(**size),
        "shooting-nlp": ShootingNLP(starts=4),
        "eb-mbd-10x": EBMBD(num_samples=10 * num_samples, num_steps=num_steps),
        # half the samples with noise smoothed over 10 steps (docs/suite.md)
        "eb-mbd-smooth-half": EBMBD(**size, noise_correlation=10.0, correlated_fraction=0.5),
        # c_max calibrated at the first step where the constraint binds (AdaptiveBarrier docstring)
        "eb-mbd-binding": EBMBD(**size, barrier=AdaptiveBarrier(calibrate="binding")),
        # c_max = sigma_g and a linear closing cap where every first sample is feasible
        "eb-mbd-floor-linear": EBMBD(**size, barrier=AdaptiveBarrier(spread_floor=1.0, linear_close="floor")),
        # the offset never below 2 sigma_g (1 - p^0.3) while >= 20 % of the samples are feasible
        "eb-mbd-law-floor": EBMBD(**size, barrier=AdaptiveBarrier(law_floor=2.0)),
        # the default without its smooth samples: white noise only
        "eb-mbd-white": EBMBD(**size, noise_correlation=0.0),
    }


# ---------------------------------------------------------------------------
# batched solves over tasks
# ---------------------------------------------------------------------------


def _params(task: F.Task) -> dict:
    """The arrays that differ between tasks of one family (scale variants included)."""
    p = task.problem
    scales = {"cost_scale": p.cost_scale, "constraint_scale": p.constraint_scale}
    if task.kind == "2d":
        return {"x0": p.x0, "target": p.target, "circles": p.circles, "boxes": p.boxes, **scales}
    return {"anchor": p.anchor, "balls": p.balls, **scales}


def _rebuild(template, params):
    import dataclasses

    return dataclasses.replace(template, **params)


_COMPILED: dict = {}


def solve_tasks(tasks: list[F.Task], method, batch: int) -> list[dict]:
    """Solve each task once (solver seed = task seed), ``batch`` tasks per vmapped call.

    Every task must come from one family (same shapes). Returns one dict per task with
    ``decision``, ``cost``, ``margin``, ``feasible``, ``status``, ``states``/``actions``
    (2D) or ``x`` (black-box) and ``runtime_s`` (the batch's wall time over its tasks,
    compilation excluded).
    """
    from ebmbd.methods.shooting import ShootingNLP
    from ebmbd.solver import _keys, run

    template = tasks[0].problem
    key = (tasks[0].family.partition(" / ")[0], method, batch)
    if isinstance(method, ShootingNLP):
        return _solve_tasks_shooting(tasks, method, key)

    def one(params, k):
        out = run(_rebuild(template, params), method, k)
        out.pop("history")
        return out

    results = []
    for part in common.chunks(tasks, batch):
        padded = part + [part[-1]] * (batch - len(part))
        params = jax.tree.map(lambda *a: jnp.asarray(np.stack(a), jnp.float32), *[_params(t) for t in padded])
        keys = _keys([t.seed for t in padded])
        fn = _COMPILED.get(key)
        if fn is None:  # compiled ahead of time, so runtime_s excludes compilation
            fn = jax.jit(jax.vmap(one)).lower(params, keys).compile()
            _COMPILED[key] = fn
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(params, keys))
        dt = (time.perf_counter() - t0) / len(part)
        out = jax.tree.map(np.asarray, out)
        for i in range(len(part)):
            r = {k: v[i] for k, v in out.items() if k != "outputs"}
            r.update({k: v[i] for k, v in out["outputs"].items()})
            r["runtime_s"] = dt
            results.append(r)
    return results


def _solve_tasks_shooting(tasks: list[F.Task], method, key) -> list[dict]:
    """``ShootingNLP`` on each task in turn; its functions compiled once per family, arrays as arguments."""
    from ebmbd.methods.shooting import shooting_functions
    from ebmbd.result import STATUS_INFEASIBLE, STATUS_ITERATE

    template = tasks[0].problem
    fns = _COMPILED.get(key)
    if fns is None:
        fns = shooting_functions(
            lambda params, d: _rebuild(template, params).evaluate(d),
            lambda params, y: _rebuild(template, params).outputs(y),
        )
        _COMPILED[key] = fns
    results = []
    for t in tasks:
        params = jax.tree.map(lambda a: jnp.asarray(a, jnp.float32), _params(t))
        bound = tuple(partial(f, params) for f in fns)
        r = method.solve_with(bound, tuple(template.decision_shape), t.seed)
        out = {k: np.asarray(v) for k, v in r.items() if k not in ("outputs",)}
        out.update({k: np.asarray(v) for k, v in r["outputs"].items()})
        out["status"] = STATUS_ITERATE if r["feasible"] else STATUS_INFEASIBLE
        results.append(out)
    return results


# ---------------------------------------------------------------------------
# the command
# ---------------------------------------------------------------------------

QUICK = {"seeds": 3, "blackbox": ("blackbox-balls/d8",)}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--split", choices=("tune", "test"), default="test", help="seed half (default test)")
    p.add_argument("--seeds", type=int, default=10, help="tasks per family (default 10)")
    p.add_argument("--samples", type=int, default=350, help="samples per step (default 350)")
    p.add_argument("--steps", type=int, default=100, help="steps (default 100)")
    p.add_argument(
        "--methods",
        default=",".join(METHODS),
        help=f"comma-separated subset of {','.join(METHODS)} (default: all), the references "
        f"{','.join(REFERENCES)} and the candidates {','.join(CANDIDATES)}",
    )
    p.add_argument("--families", default=None, help="comma-separated base families (default: all)")
    p.add_argument("--no-variants", action="store_true", help="skip the cost and constraint scale variants")
    p.add_argument(
        "--variants-for",
        default=None,
        help="methods run on the scale variants (default: every method; --quick: eb-mbd only)",
    )
    p.add_argument("--quick", action="store_true", help="3 tasks per family, one black-box family (< 10 min)")
    p.add_argument(
        "--noise",
        choices=GENERATORS,
        default=None,
        help="run every sampling method with this noise generator (default: each method's own)",
    )
    p.add_argument(
        "--white",
        action="store_true",
        help="run every EB-MBD that mixes in smooth noise (the default) with white noise only",
    )
    p.add_argument(
        "--summary-only",
        action="store_true",
        help="with --resume: tabulate the records in --out, solve nothing",
    )
    arguments.add_run_arguments(p, resume_help="continue an interrupted run in --out", recompute_stale=False)


def _group(family: str, method: str) -> str:
    safe = "".join(c if c.isalnum() or c in "-." else "_" for c in family)
    return f"{safe}__{method}"


def base_families(args) -> list[str]:
    names = F.family_names(scale_variants=False)
    if args.families:
        chosen = [f.strip() for f in args.families.split(",") if f.strip()]
        unknown = [f for f in chosen if f not in names]
        if unknown:
            raise ValueError(f"unknown famil(ies) {unknown}; choose from {', '.join(names)}")
        return chosen
    if args.quick:
        return [f for f in names if not f.startswith("blackbox")] + list(QUICK["blackbox"])
    return names


def _record(task: F.Task, method: str, r: dict) -> dict:
    from ebmbd.envs import families_check

    ok_np, margin_np = families_check.feasible(task, r)
    rec = {
        "family": task.family,
        "method": method,
        "seed": task.seed,
        "split": task.split,
        "cost": float(r["cost"]),
        "margin": float(r["margin"]),
        "feasible_jax": bool(r["feasible"]),
        "feasible_numpy": ok_np,
        "margin_numpy": margin_np,
        "status": int(r["status"]),
        "runtime_s": float(r["runtime_s"]),
    }
    if task.kind == "2d":
        rec["final_distance"] = families_check.final_distance(task, r["actions"])
        rec["threshold"] = task.threshold
        rec["states"] = np.asarray(r["states"])[:, :2]
    return rec


def _settings(args, seeds, meths: dict) -> dict:
    """What every record of a run depends on besides its family, method name and seed.

    It holds each method's full configuration, the package version and the results revision
    (``common.RESULTS_REVISION``), so that a resume never reuses the records of another
    default (a method's settings changed by an upgrade or an edit, or the same settings that
    the code now turns into other numbers) under the same method name.
    """
    settings = {"split": args.split, "seeds": seeds, "samples": args.samples, "steps": args.steps}
    if getattr(args, "noise", None) is not None:
        settings["noise"] = args.noise
    if getattr(args, "white", False):
        settings["white"] = True
    settings["version"] = common._version()
    settings["results_revision"] = common.RESULTS_REVISION
    settings["methods"] = {k: common.method_settings(m) for k, m in meths.items()}
    return settings


def _differences(old: dict, new: dict) -> str:
    """The settings that differ between two runs, named (a method by its name)."""
    keys = [k for k in sorted(set(old) | set(new)) if old.get(k) != new.get(k)]
    out = []
    for k in keys:
        a, b = old.get(k), new.get(k)
        if k == "methods" and isinstance(a, dict) and isinstance(b, dict):
            changed = [m for m in sorted(set(a) | set(b)) if a.get(m) != b.get(m)]
            out.append(f"the configuration of {', '.join(changed)}")
        elif a is None:
            out.append(f"{k} (not recorded by the earlier run)")
        else:
            out.append(f"{k} ({a!r} then, {b!r} now)")
    return "; ".join(out)


def with_noise(method, noise: str | None):
    """``method`` with its sampling noise drawn by ``noise`` (unchanged for None or a direct solver)."""
    import dataclasses

    if noise is None or not hasattr(method, "noise"):
        return method
    return dataclasses.replace(method, noise=noise)


def with_white(method, white: bool = True):
    """``method`` with white sampling noise only, where it mixes white and smooth noise
    (``correlated_fraction="adaptive"``, the default EB-MBD's); unchanged otherwise."""
    import dataclasses

    if not white or getattr(method, "correlated_fraction", None) != "adaptive":
        return method
    return dataclasses.replace(method, noise_correlation=0.0, correlated_fraction=1.0)


def main(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    names = [m.strip() for m in args.methods.split(",") if m.strip()]
    known = METHODS + REFERENCES + CANDIDATES
    unknown = [m for m in names if m not in known]
    if unknown:
        raise ValueError(f"unknown method(s) {unknown}; choose from {', '.join(known)}")
    for nm in ("seeds", "samples", "steps"):
        if getattr(args, nm) <= 0:
            raise ValueError(f"--{nm} must be positive, got {getattr(args, nm)}")
    if args.summary_only and not args.resume:
        raise ValueError("--summary-only reads an earlier run's records: pass --resume as well")
    count = QUICK["seeds"] if args.quick else args.seeds
    seeds = F.split_seeds(args.split, count)
    bases = base_families(args)
    out = common.prepare_out_dir(args.out, force=args.force, resume=args.resume)
    meths = {
        k: with_white(with_noise(m, getattr(args, "noise", None)), getattr(args, "white", False))
        for k, m in methods(args.samples, args.steps).items()
    }
    settings = _settings(args, seeds, meths)
    spath = out / "settings.json"
    if args.resume and spath.exists():
        import json

        old = json.loads(spath.read_text())
        new = common._jsonable(settings)
        if old != new:
            raise common.RunDirError(
                f"--resume with other settings than {spath}: {_differences(old, new)}; its records "
                "would not be this run's. Use a new --out"
            )
    common.write_json_atomic(spath, settings)
    variants = [""] if args.no_variants else ["", *(f" / {v}" for v in F.SCALE_VARIANTS)]
    if args.variants_for is not None:
        with_variants = {m.strip() for m in args.variants_for.split(",") if m.strip()}
    else:
        with_variants = {"eb-mbd"} if args.quick else set(names)
    plan = [(b, [b + v for v in variants]) for b in bases]

    def families_of(fams, m):
        return fams if m in with_variants else fams[:1]

    total = sum(len(families_of(fams, m)) * len(seeds) for _, fams in plan for m in names)
    with tqdm(total=total, desc="suite", unit="task", disable=args.summary_only) as bar:
        for base, fams in plan:
            if args.summary_only:
                break
            tasks = {f: [F.make_task(f, s) for s in seeds] for f in fams}
            for m in names:
                mine = families_of(fams, m)
                todo = [
                    t for f in mine for t in tasks[f] if common.pending_seeds(out, _group(f, m), [t.seed])
                ]
                bar.update(len(mine) * len(seeds) - len(todo))
                if not todo:
                    continue
                bar.set_postfix_str(f"{base} {m}")
                for t, r in zip(todo, solve_tasks(todo, meths[m], len(mine) * len(seeds)), strict=True):
                    path = common.record_path(out, _group(t.family, m), t.seed)
                    common.write_json_atomic(path, _record(t, m, r))
                bar.update(len(todo))
    fams = [f for _, fs in plan for f in fs]
    rows = summarise(out, fams, names, seeds)
    rows = {f: r for f, r in rows.items() if r}
    md = markdown(rows, fams, names)
    common.write_json_atomic(out / "suite.json", {"settings": settings, "rows": rows})
    common.write_text_atomic(out / "suite.md", md)
    figure(out, rows, [b for b in bases], names)
    print(md)
    print(f"wrote {out / 'suite.json'}, {out / 'suite.md'} and {out / 'suite.png'}")
    return 0


def summarise(out: Path, fams: list[str], names: list[str], seeds: list[int]) -> dict:
    """rows[family][method] with feasible/arrived % and Wilson intervals, relative cost and runtime."""
    recs = {(f, m): [common.load_record(out, _group(f, m), s) for s in seeds] for f in fams for m in names}
    rows: dict = {}
    for f in fams:
        best = {}
        for s_i, s in enumerate(seeds):
            costs = [
                common.to_float(recs[f, m][s_i]["cost"])
                for m in names
                if recs[f, m][s_i] is not None and _feasible(recs[f, m][s_i])
            ]
            best[s] = min(costs) if costs else math.nan
        rows[f] = {}
        for m in names:
            rs = [r for r in recs[f, m] if r is not None]
            if not rs:
                continue
            n = len(rs)
            feas = [_feasible(r) for r in rs]
            arrived = [_arrived(r) for r in rs]
            rel = [common.to_float(r["cost"]) / best[r["seed"]] for ok, r in zip(feas, rs, strict=True) if ok]
            row = {
                "tasks": n,
                "feasible_pct": 100.0 * sum(feas) / n,
                "feasible_ci95": [100 * v for v in common.wilson_interval(sum(feas), n)],
                "dishonest": sum(r["feasible_jax"] and not r["feasible_numpy"] for r in rs),
                "runtime_s": float(np.mean([r["runtime_s"] for r in rs])),
                "relative_cost_median": float(np.median(rel)) if rel else math.nan,
            }
            if "final_distance" in rs[0]:
                row["arrived_pct"] = 100.0 * sum(arrived) / n
                row["arrived_ci95"] = [100 * v for v in common.wilson_interval(sum(arrived), n)]
                row["final_distance_median"] = float(np.median([r["final_distance"] for r in rs]))
            rows[f][m] = row
    return rows


def _feasible(rec: dict) -> bool:
    """Feasible by the solver's own evaluation and by the independent NumPy recomputation."""
    return bool(rec["feasible_jax"] and rec["feasible_numpy"])


def _arrived(rec: dict) -> bool:
    """Feasible (:func:`_feasible`) and ‖p_H - p_r‖ <= the family's threshold (2D tasks only)."""
    distance = rec.get("final_distance")
    return _feasible(rec) and distance is not None and distance <= rec["threshold"]


def _pct(v, ci) -> str:
    return f"{v:.0f} [{ci[0]:.0f}, {ci[1]:.0f}]"


def markdown(rows: dict, fams: list[str], names: list[str]) -> str:
    header = ["Family", "Method", "n", "Feasible % [95 % CI]", "Arrived % [95 % CI]", "Cost / best (median)",
              "s / task"]  # fmt: skip
    body = []
    for f in fams:
        for m in names:
            r = rows.get(f, {}).get(m)
            if r is None:
                continue
            arrived = _pct(r["arrived_pct"], r["arrived_ci95"]) if "arrived_pct" in r else "-"
            body.append([f, LABELS[m], r["tasks"], _pct(r["feasible_pct"], r["feasible_ci95"]), arrived,
                         f"{r['relative_cost_median']:.2f}", f"{r['runtime_s']:.2f}"])  # fmt: skip
    dishonest = sum(r.get("dishonest", 0) for fr in rows.values() for r in fr.values())
    note = (f"\nPlans reported feasible by the solver but infeasible by the NumPy recomputation: {dishonest} "
            "(counted infeasible above).\n")  # fmt: skip
    return common.markdown_table(header, body) + note


def figure(out: Path, rows: dict, fams: list[str], names: list[str]) -> None:
    """Feasible % and arrived % (95 % Wilson intervals) per base family and method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fams = [f for f in fams if f in rows]
    fig, axes = plt.subplots(2, 1, figsize=(max(8, 1.6 * len(fams)), 7), sharex=True)
    width = 0.8 / len(names)
    for ax, key in zip(axes, ("feasible", "arrived"), strict=True):
        for j, m in enumerate(names):
            xs, ys, lo, hi = [], [], [], []
            for i, f in enumerate(fams):
                r = rows[f].get(m)
                if r is None or f"{key}_pct" not in r:
                    continue
                xs.append(i + (j - (len(names) - 1) / 2) * width)
                ys.append(r[f"{key}_pct"])
                # max(0, .): a Wilson bound at 100 % can round to just below 100
                lo.append(max(0.0, r[f"{key}_pct"] - r[f"{key}_ci95"][0]))
                hi.append(max(0.0, r[f"{key}_ci95"][1] - r[f"{key}_pct"]))
            ax.bar(xs, ys, width, yerr=[lo, hi], capsize=2, label=LABELS[m])
        ax.set_ylabel(f"{key} %")
        ax.set_ylim(0, 105)
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(fontsize=8, ncol=len(names))
    axes[1].set_xticks(range(len(fams)))
    axes[1].set_xticklabels([f.replace("/", "/\n", 1) for f in fams], fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "suite.png", dpi=110)
    plt.close(fig)
