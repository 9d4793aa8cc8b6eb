"""``ebmbd sweep``: a grid or a random search over method settings on a task family's tune seeds.

A *family* (:class:`ebmbd.envs.families.Family`) is a set of tasks indexed by a task seed, with
the task seeds and solve seeds kept for tuning, and the base methods; the families live with the
tasks, in :data:`ebmbd.envs.families.FAMILIES` (add one with ``register_family``):

* ``random-field``: random circle fields (:func:`ebmbd.envs.random_field.problem`, point
  dynamics); tune tasks: field seeds 0-9, solve seeds 0-3.
* ``random-field-unicycle``: the same fields with unicycle dynamics.
* ``uvms``: the UVMS task (one task); tune seeds 50-69 (``reproduce table2`` reports 0-49);
  methods ``uvms.methods()`` and ``eb-mbd-adaptive`` (its EB-MBD with ``AdaptiveBarrier()``).
* every generated family of the generalisation suite (:func:`ebmbd.envs.families.family_names`,
  e.g. ``circles-sparse/point/authors``): tune tasks the tune seeds 0, 2, ..., 18 (the suite
  reports the odd test seeds), solve seeds 0-3, methods ``ebmbd.envs.families.methods()``.

A trial is one setting: the base method (``--method``) with every ``--param PATH=V1,V2,...``
replaced (``PATH`` a field of the method, or of its barrier: ``barrier.kappa``); it solves every
tune task from every solve seed (one batch of the solve seeds per task) and reports
``feasible_pct`` (mean over solves), ``mean_cost``, ``mean_feasible_cost`` and
``success_pct`` (where the task reports success). The grid is the product of the ``--param``
lists; ``--search random --trials N`` draws N settings from them instead (Ray Tune's random
search, seeded by ``--search-seed``).

``--executor ray`` runs the trials with Ray Tune (one trial per setting, ``--task-cpus`` CPUs
each, a failed trial retried up to ``--max-retries`` times); ``--executor local`` runs the grid
here, one setting after another. Both give the same numbers for the same setting. Writes
``sweep.json`` (every trial, its per-solve results and the best setting by ``--metric``) and
``sweep.md`` (one row per trial, best first).

Each finished grid setting is also written as a record (``records/trial__seedNNNNN.json``, the
number its place in the grid, :meth:`common.Run.write`) as it finishes, so ``--resume`` solves
only the settings without a valid record: a record made with another family, base method, tasks,
seeds or setting is refused (or, with ``--recompute-stale``, recomputed), as in ``reproduce``.
The tables are made from the records alone. ``--search random`` draws inside Ray Tune and has no
``--resume``.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ebmbd.envs.families import FAMILIES, Family, family_names, register_family
from ebmbd.experiments import arguments, common, executor

__all__ = ["FAMILIES", "Family", "register_family", "add_arguments", "main"]

METRICS = {  # name: the direction that is better
    "feasible_pct": "max",
    "success_pct": "max",
    "mean_cost": "min",
    "mean_feasible_cost": "min",
}


# -- arguments ---------------------------------------------------------------------------------------


def _value(text: str):
    t = text.strip()
    for kind in (int, float):
        try:
            return kind(t)
        except ValueError:
            pass
    if t.lower() in ("true", "false"):
        return t.lower() == "true"
    if t.lower() == "none":
        return None
    return t


def parse_param(text: str) -> tuple[str, list]:
    """``PATH=V1,V2,...`` as (PATH, [values]) (numbers, true/false, none, else text)."""
    path, sep, values = str(text).partition("=")
    vals = [_value(v) for v in values.split(",") if v.strip()]
    if not sep or not path.strip() or not vals:
        raise ValueError(f"--param {text!r}: expected PATH=V1,V2,..., e.g. --param barrier.kappa=0.1,0.31,1")
    return path.strip(), vals


def apply_settings(method, setting: dict):
    """``method`` with each ``PATH: value`` of ``setting`` replaced (``barrier.kappa``: a nested field)."""
    for path, value in setting.items():
        method = _replace(method, path.split("."), value, path)
    return method


def _replace(obj, parts: list[str], value, path: str):
    if not dataclasses.is_dataclass(obj):
        raise ValueError(f"--param {path}: {type(obj).__name__} has no settings to replace")
    names = [f.name for f in dataclasses.fields(obj)]
    head = parts[0]
    if head not in names:
        raise ValueError(
            f"--param {path}: {type(obj).__name__} has no field {head!r}; fields: {', '.join(names)}"
        )
    new = value if len(parts) == 1 else _replace(getattr(obj, head), parts[1:], value, path)
    return dataclasses.replace(obj, **{head: new})


def _seed_range(text: str) -> tuple[int, ...]:
    a, sep, b = str(text).partition(":")
    try:
        lo, hi = (int(a), int(b)) if sep else (0, int(a))
    except ValueError:
        raise ValueError(f"--seeds {text!r}: expected START:END or a count, e.g. --seeds 0:4") from None
    if lo < 0 or hi <= lo:
        raise ValueError(f"--seeds {text!r}: expected 0 <= START < END")
    return tuple(range(lo, hi))


def add_arguments(p: argparse.ArgumentParser) -> None:
    generated = set(family_names())
    builtin = [f for f in FAMILIES.values() if f.name not in generated]
    p.add_argument(
        "--family",
        default="random-field",
        help="task family: "
        + "; ".join(f"{f.name} ({f.description})" for f in builtin)
        + "; or a generated family of ebmbd.envs.families, e.g. circles-sparse/point/authors",
    )
    p.add_argument("--method", default="eb-mbd", help="base method of the family (default eb-mbd)")
    p.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="PATH=V1,V2,...",
        help="a setting and its values, e.g. barrier.kappa=0.1,0.31,1 (repeat for a grid)",
    )
    p.add_argument("--tasks", type=int, default=None, help="tune on the family's first N tune tasks")
    p.add_argument("--seeds", default=None, help="solve seeds per task, START:END (default: the family's)")
    p.add_argument("--samples", type=int, default=None, help="override num_samples of every setting")
    p.add_argument("--steps", type=int, default=None, help="override num_steps of every setting")
    p.add_argument("--metric", default="feasible_pct", choices=list(METRICS), help="what ranks the trials")
    p.add_argument("--search", default="grid", choices=("grid", "random"), help="grid (default) or random")
    p.add_argument("--trials", type=int, default=None, help="--search random: settings to draw")
    p.add_argument("--search-seed", type=int, default=0, help="--search random: its seed (default 0)")
    arguments.add_run_arguments(p, "continue an interrupted sweep in --out (--search grid)")
    arguments.add_executor_arguments(p)


@dataclasses.dataclass(frozen=True)
class Spec:
    """What every trial shares: the family, the base method, the tune tasks and seeds."""

    family: str
    build: Callable[[int], Any]
    method: Any
    tasks: tuple[int, ...]
    seeds: tuple[int, ...]


def _spec(args) -> tuple[Spec, list[tuple[str, list]]]:
    if args.family not in FAMILIES:
        raise ValueError(f"unknown --family {args.family!r}; choose from {', '.join(FAMILIES)}")
    fam = FAMILIES[args.family]
    methods = fam.methods()
    if args.method not in methods:
        raise ValueError(f"unknown --method {args.method!r} for {fam.name}; choose from {', '.join(methods)}")
    params = [parse_param(t) for t in args.param]
    if not params:
        raise ValueError("nothing to sweep: give at least one --param PATH=V1,V2,...")
    names = [n for n, _ in params]
    if len(set(names)) != len(names):
        raise ValueError(f"--param names a setting twice: {names}")
    for flag in ("tasks", "samples", "steps", "trials"):
        v = getattr(args, flag)
        if v is not None and v <= 0:
            raise ValueError(f"--{flag} must be positive, got {v}")
    if args.search == "random" and args.trials is None:
        raise ValueError("--search random needs --trials N")
    if args.search == "random" and args.executor != "ray":
        raise ValueError("--search random runs on Ray Tune: add --executor ray (or use --search grid)")
    if args.search == "random" and getattr(args, "resume", False):
        raise ValueError("--resume applies to --search grid only; rerun the random search with --force")
    tasks = fam.tune_tasks if args.tasks is None else fam.tune_tasks[: args.tasks]
    if args.tasks is not None and args.tasks > len(fam.tune_tasks):
        raise ValueError(f"--tasks {args.tasks}: {fam.name} has {len(fam.tune_tasks)} tune tasks")
    seeds = fam.tune_seeds if args.seeds is None else _seed_range(args.seeds)
    base = methods[args.method]
    over = {k: v for k, v in (("num_samples", args.samples), ("num_steps", args.steps)) if v is not None}
    base = dataclasses.replace(base, **over)
    for combo in itertools.product(*(v for _, v in params)):  # every setting builds, before any solve
        apply_settings(base, dict(zip(names, combo, strict=True)))
    return Spec(fam.name, fam.build, base, tuple(tasks), tuple(seeds)), params


# -- one trial ----------------------------------------------------------------------------------------


def evaluate(setting: dict, spec: Spec) -> dict:
    """Solve every tune task from every solve seed with ``setting``; the trial's metrics and solves."""
    method = apply_settings(spec.method, setting)
    solves = []
    for task in spec.tasks:
        problem = spec.build(task)
        res = common.solve_chunk(problem, method, list(spec.seeds), len(spec.seeds))
        for i, seed in enumerate(spec.seeds):
            r = res[i]
            row = {
                "task": int(task),
                "seed": int(seed),
                "cost": float(r.cost),
                "feasible": bool(r.feasible),
                "margin": float(r.margin),
            }
            if "success" in r.extras:
                row["success"] = bool(np.asarray(r.extras["success"]))
            solves.append(row)
    return {**summarise(solves), "solves": solves}


def summarise(solves: list[dict]) -> dict:
    cost = np.array([s["cost"] for s in solves], dtype=float)
    feas = np.array([s["feasible"] for s in solves], dtype=bool)
    out = {
        "n": len(solves),
        "feasible_pct": 100.0 * float(feas.mean()),
        "mean_cost": float(cost.mean()),
        "mean_feasible_cost": float(cost[feas].mean()) if feas.any() else math.nan,
    }
    if all("success" in s for s in solves):
        out["success_pct"] = 100.0 * float(np.mean([s["success"] for s in solves]))
    return out


def _config_setting(config: dict, names: list[str], settings: list[dict]) -> dict:
    """The setting of a Tune trial: ``k`` a grid place, or ``p0, p1, ...`` the values drawn."""
    if "k" in config:
        return settings[config["k"]]
    return {n: config[f"p{k}"] for k, n in enumerate(names)}


def _tune_trial(config: dict, spec: Spec, names: list[str], settings: list[dict]) -> None:
    from ray import tune

    setting = _config_setting(config, names, settings)
    m = evaluate(setting, spec)
    tune.report({**{k: v for k, v in m.items() if k != "solves"}, "solves_json": json.dumps(m["solves"])})


# -- trial records ----------------------------------------------------------------------------------------

TRIAL_GROUP = "trial"
TRIAL_KEYS = ("n", "feasible_pct", "mean_cost", "mean_feasible_cost", "success_pct")


def grid_settings(params) -> list[dict]:
    """Every setting of the ``--param`` lists, in grid order (the last ``--param`` varies fastest)."""
    names = [n for n, _ in params]
    return [dict(zip(names, c, strict=True)) for c in itertools.product(*(v for _, v in params))]


def trial_settings(spec: Spec, setting: dict) -> dict:
    """What the record of one trial depends on (its fingerprint covers this)."""
    return {
        "family": spec.family,
        "method": common.method_settings(apply_settings(spec.method, setting)),
        "setting": setting,
        "tasks": list(spec.tasks),
        "seeds": list(spec.seeds),
    }


def _from_record(rec: dict) -> dict:
    """A trial as :func:`evaluate` gives it, from its record (JSON's null and "inf" back to floats)."""
    t = {k: v for k, v in rec.items() if k != "meta"}
    for k in TRIAL_KEYS:
        if k in t and k != "n":
            t[k] = common.to_float(t[k])
    return t


# -- running the trials ---------------------------------------------------------------------------------


def _local(
    spec: Spec, params, run: common.Run | None = None, todo: Sequence[int] | None = None
) -> list[dict]:
    """The grid's trials, one after another here; with ``run``, only ``todo`` (grid places) are
    solved, each written as a record when it finishes."""
    from tqdm import tqdm

    settings = grid_settings(params)
    todo = range(len(settings)) if todo is None else todo
    trials = []
    for k in tqdm(todo, desc="sweep", unit="trial"):
        setting = settings[k]
        trial = {"setting": setting, **evaluate(setting, spec)}
        if run is not None:
            run.write(TRIAL_GROUP, k, trial_settings(spec, setting), trial)
        trials.append(trial)
    return trials


def _ray(
    spec: Spec, params, args, out: Path, run: common.Run | None = None, todo: Sequence[int] | None = None
) -> list[dict]:
    ex = executor.from_args(args)
    executor.ensure_ray(ex)
    from ray import tune

    names = [n for n, _ in params]
    callbacks = []
    if args.search == "grid" and todo is not None:
        # only the grid places still to solve; each trial's record is written on the driver as
        # the trial completes (a Tune callback), so a killed driver keeps the finished ones
        space = {"k": tune.grid_search(list(todo))}
        tcfg = tune.TuneConfig(num_samples=1)
        if run is not None:
            callbacks.append(_record_trials(run, spec, grid_settings(params)))
    elif args.search == "grid":
        space = {f"p{k}": tune.grid_search(v) for k, (_, v) in enumerate(params)}
        tcfg = tune.TuneConfig(num_samples=1)
    else:
        from ray.tune.search.basic_variant import BasicVariantGenerator

        space = {f"p{k}": tune.choice(v) for k, (_, v) in enumerate(params)}
        tcfg = tune.TuneConfig(
            num_samples=args.trials, search_alg=BasicVariantGenerator(random_state=args.search_seed)
        )
    resources = {"cpu": ex.task_cpus, "gpu": ex.task_gpus}
    trainable = tune.with_resources(
        tune.with_parameters(_tune_trial, spec=spec, names=names, settings=grid_settings(params)), resources
    )
    tuner = tune.Tuner(
        trainable,
        param_space=space,
        tune_config=tcfg,
        run_config=tune.RunConfig(
            name="tune",
            storage_path=str((out / "tune").resolve()),
            verbose=1,
            failure_config=tune.FailureConfig(max_failures=ex.max_retries),
            callbacks=callbacks,
        ),
    )
    grid = tuner.fit()
    trials = []
    for r in grid:
        if r.error is not None:
            raise _cause(r.error)
        trials.append(_tune_result(r.config, dict(r.metrics), names, grid_settings(params)))
    order = {tuple(c): i for i, c in enumerate(itertools.product(*(v for _, v in params)))}
    trials.sort(key=lambda t: order.get(tuple(t["setting"][n] for n in names), len(order)))
    return trials


def _tune_result(config: dict, m: dict, names: list[str], settings: list[dict]) -> dict:
    """A finished Tune trial as :func:`evaluate` gives it (with its setting)."""
    return {
        "setting": _config_setting(config, names, settings),
        **{k: m[k] for k in TRIAL_KEYS if k in m},
        "solves": json.loads(m["solves_json"]),
    }


def _record_trials(run: common.Run, spec: Spec, settings: list[dict]):
    """A Tune callback that writes each completed grid trial as a record, on the driver."""
    from ray import tune

    class RecordTrials(tune.Callback):
        def on_trial_complete(self, iteration, trials, trial, **info):
            m = trial.last_result or {}
            if "solves_json" not in m:
                return  # failed: Tune retries it or the driver raises its error
            k = trial.config["k"]
            t = _tune_result(trial.config, m, [], settings)
            run.write(TRIAL_GROUP, k, trial_settings(spec, settings[k]), t)

    return RecordTrials()


def _cause(error: BaseException) -> BaseException:
    """The trial's own exception behind Tune's and Ray's wrappers."""
    seen = 0
    while seen < 5:
        inner = getattr(error, "cause", None) or error.__cause__
        if inner is None or not isinstance(inner, BaseException):
            break
        error, seen = inner, seen + 1
    if isinstance(error, ValueError | TypeError):
        return error
    return RuntimeError(f"a sweep trial failed: {type(error).__name__}: {str(error).strip()[:300]}")


def rank(trials: Sequence[dict], metric: str) -> list[dict]:
    """Trials best first by ``metric`` (NaN last), ties kept in grid order."""
    sign = -1.0 if METRICS[metric] == "max" else 1.0

    def key(t):
        v = t.get(metric, math.nan)
        return (not math.isfinite(v), sign * v if math.isfinite(v) else 0.0)

    return sorted(trials, key=key)


def markdown(trials: Sequence[dict], names: list[str], metric: str) -> str:
    success = all("success_pct" in t for t in trials)
    header = [*names, "N", "Feasible %", "Mean cost", "Mean feasible cost"]
    header += ["Success %"] if success else []
    body = []
    for t in rank(trials, metric):
        row = [t["setting"][n] for n in names]
        row += [t["n"], f"{t['feasible_pct']:.1f}", f"{t['mean_cost']:.1f}"]
        row.append("n/a" if not math.isfinite(t["mean_feasible_cost"]) else f"{t['mean_feasible_cost']:.1f}")
        if success:
            row.append(f"{t['success_pct']:.1f}")
        body.append(row)
    return common.markdown_table(header, body)


def main(args: argparse.Namespace) -> int:
    spec, params = _spec(args)
    ex = executor.from_args(args)
    names = [n for n, _ in params]
    resume = bool(getattr(args, "resume", False))
    with common.open_run(
        args.out,
        "sweep",
        force=args.force,
        resume=resume,
        recompute_stale=bool(getattr(args, "recompute_stale", False)),
    ) as run:
        out = run.out
        if args.search == "grid":
            settings = grid_settings(params)
            todo = [
                k
                for k, s in enumerate(settings)
                if run.pending(TRIAL_GROUP, [k], trial_settings(spec, s), ("setting", "solves"))
            ]
            if todo and ex.kind == "local":
                _local(spec, params, run, todo)
            elif todo:
                for t in _ray(spec, params, args, out, run, todo):  # what the callback missed, if any
                    k = settings.index(t["setting"])
                    if not common.record_path(out, TRIAL_GROUP, k).exists():
                        run.write(TRIAL_GROUP, k, trial_settings(spec, t["setting"]), t)
            recs = run.load({TRIAL_GROUP: range(len(settings))})[TRIAL_GROUP]
            trials = [_from_record(r) for r in recs]
        else:
            trials = _ray(spec, params, args, out)
        best = rank(trials, args.metric)[0]
        md = markdown(trials, names, args.metric)
        data = {
            "family": spec.family,
            "method": common.method_settings(spec.method),
            "params": dict(params),
            "tasks": list(spec.tasks),
            "seeds": list(spec.seeds),
            "metric": args.metric,
            "search": args.search,
            "trials": trials,
            "best": {"setting": best["setting"], args.metric: best.get(args.metric)},
        }
        common.write_json_atomic(out / "sweep.json", data)
        common.write_text_atomic(out / "sweep.md", md)
    print(md)
    print(f"best by {args.metric}: {best['setting']}")
    print(f"wrote {out / 'sweep.json'} and {out / 'sweep.md'}")
    return 0
