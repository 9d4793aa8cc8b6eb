"""``ebmbd reproduce figures``: the paper's barrier-analysis figures (Fig. 2, 3, 5, 7b) and Theorem 1.

Each figure writes a PNG and the data behind it (JSON, and CSV for curves) to ``--out``:

* ``degradation`` (Fig. 2): MBD on the 2D task, obstacle radius 0.45 against 0.8.
* ``mountain`` (Fig. 3): relaxed constraint g + c_s, cost Ĵ and normalised density for |x| ≤ 1.
* ``kappa`` (Fig. 5): dead and constraint-violating samples against diffusion step for
  several κ (μ = 10, 200 samples, 100 steps, H = 70, 15 seeds), and final cost against κ.
* ``bound``: Theorem 1's and Lemma 1's bounds against the measured alive fraction on a
  linear-constraint task where the assumptions of §IV-D hold (Assumption 3 approximately).
* ``iterates`` (like Fig. 7b): the iterate's trajectory every k steps, MBD and EB-MBD.

Expensive results are kept as records under ``DIR/records/``; ``--resume`` reuses them.

This module computes and records only: each figure's function returns a :class:`Computed`, its
summary and the inputs of its picture, which :mod:`ebmbd.experiments.figure_plots` draws.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ebmbd.experiments import arguments, common, executor, figure_plots

_arr = common.floats

FIGURES = ("degradation", "mountain", "kappa", "bound", "iterates")
KAPPAS = (0.05, 0.5, 1.0, 1.5, 2.0, 10.0)
TABLE_STEPS = (25, 50, 75, 90, 99)


# -- arguments ---------------------------------------------------------------------


# per-step series of the bound figure, in CSV column order
BOUND_COLUMNS = (
    "alive_mean",
    "exact_mean",
    "lemma1_mean",
    "theorem1",
    "theorem1_weighted_mean",
    "layer_mean",
    "layer_min",
    "offset",
    "sigma",
)


def _csv_floats(text: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
    if not vals or any(not (math.isfinite(v) and v > 0) for v in vals):
        raise argparse.ArgumentTypeError(f"expected positive numbers, got {text!r}")
    return vals


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--only",
        default=",".join(FIGURES),
        help="comma-separated subset of " + ",".join(FIGURES) + " (default: all)",
    )
    arguments.add_run_arguments(
        p, resume_help="reuse the records already in --out; refuses records made otherwise"
    )
    arguments.add_executor_arguments(p)
    p.add_argument("--trajectories", type=int, default=50, help="degradation: seeds per radius (50)")
    p.add_argument("--kappas", type=_csv_floats, default=KAPPAS, help="kappa: the κ values (paper's six)")
    p.add_argument("--kappa-seeds", type=int, default=15, help="kappa: seeds per κ (15)")
    p.add_argument("--kappa-samples", type=int, default=200, help="kappa: samples per step (200)")
    p.add_argument("--kappa-steps", type=int, default=100, help="kappa: diffusion steps (100)")
    p.add_argument("--bound-seeds", type=int, default=20, help="bound: seeds per schedule (20)")
    p.add_argument("--bound-steps", type=int, default=100, help="bound: diffusion steps (100)")
    p.add_argument("--every", type=int, default=10, help="iterates: plot the iterate every k steps (10)")
    p.add_argument("--iterates-seed", type=int, default=0, help="iterates: the seed (0)")


def _check_args(args) -> list[str]:
    names = [n.strip() for n in str(args.only).split(",") if n.strip()]
    unknown = [n for n in names if n not in FIGURES]
    if unknown or not names:
        raise ValueError(f"--only: unknown figure(s) {unknown}; choose from {', '.join(FIGURES)}")
    for name in (
        "trajectories",
        "kappa_seeds",
        "kappa_samples",
        "kappa_steps",
        "bound_seeds",
        "bound_steps",
        "every",
    ):
        v = getattr(args, name)
        if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
            raise ValueError(f"--{name.replace('_', '-')} must be a positive integer, got {v!r}")
    if args.kappa_steps < 2 or args.bound_steps < 2:
        raise ValueError("--kappa-steps and --bound-steps must be at least 2")
    if args.iterates_seed < 0:
        raise ValueError(f"--iterates-seed must be >= 0, got {args.iterates_seed}")
    return names


# -- records -------------------------------------------------------------------------


class Computed(NamedTuple):
    """What one figure's computation returns.

    Attributes:
        data: the summary written to the figure's JSON (and printed by the command).
        picture: keyword arguments of the figure's ``figure_plots.plot_*`` function.
    """

    data: dict
    picture: dict


def _solve_group(
    run: common.Run,
    group: str,
    config: dict,
    problem,
    method,
    seeds,
    record,
    required,
    diagnostics: bool = False,
    ex=None,
) -> list[dict]:
    """Per-seed records of ``group``: solve the seeds without a valid one as one batch of
    ``len(seeds)`` (the batch size is in ``config``) with the executor ``ex`` (None: here),
    then load them all (none may be missing)."""
    todo = run.pending(group, seeds, config, required)
    if todo:
        job = executor.Job(group, config, problem, method, todo, len(seeds), record, diagnostics=diagnostics)
        executor.run_jobs(run, [job], ex)
    return run.load({group: seeds})[group]


def _write_csv(path: Path, header: list[str], rows) -> None:
    lines = [",".join(header)]
    for r in rows:
        lines.append(",".join(_fmt(v) for v in r))
    common.write_text_atomic(path, "\n".join(lines) + "\n")


def _fmt(v) -> str:
    if isinstance(v, float | np.floating):
        return repr(float(v)) if math.isfinite(v) else str(float(v))
    return str(v)


# -- (a) degradation, Fig. 2 ------------------------------------------------------------


def degradation(run: common.Run, args) -> Computed:
    """MBD (Table I settings) on the 2D map with obstacle radius 0.45 against 0.8, one record per seed."""
    from ebmbd.envs import obstacles2d

    out = run.out

    method = obstacles2d.methods()["mbd"]
    seeds = list(range(args.trajectories))
    panels = {}
    summary = {}
    for radius in (0.45, 0.8):
        problem = obstacles2d.problem(radius=radius)
        config = {
            "method": common.method_settings(method),
            "problem": common.problem_settings(problem, radius=radius),
            "batch": len(seeds),
        }

        def record(res, i, problem=problem):
            r = res[i]
            return {
                "seed": int(r.seed),
                "cost": float(r.cost),
                "final_distance": float(obstacles2d.final_distance(r.states, problem.info["target"])),
                "feasible": bool(r.feasible),
                "margin": float(r.margin),
                "states": r.states,
                "runtime_s": float(r.runtime_s),
                "compile_s": float(res.compile_s),
            }

        recs = _solve_group(
            run,
            f"degradation__r{radius}",
            config,
            problem,
            method,
            seeds,
            record,
            ("seed", "cost", "final_distance", "feasible", "margin", "states"),
            ex=args,
        )
        rec = {
            k: [r[k] for r in recs]
            for k in ("seed", "cost", "final_distance", "feasible", "margin", "states")
        }
        rec["seeds"] = rec.pop("seed")
        cost, fd = _arr(rec["cost"]), _arr(rec["final_distance"])
        feas = np.asarray(rec["feasible"], bool)
        summary[str(radius)] = {
            "trajectories": len(cost),
            "mean_cost": float(np.mean(cost)),
            "mean_final_distance": float(np.mean(fd)),
            "feasible_pct": 100.0 * float(np.mean(feas)),
            "reached_pct": 100.0 * float(np.mean(fd < 0.5)),
        }
        s = summary[str(radius)]
        title = (
            f"MBD, radius {radius}: cost {s['mean_cost']:.0f}, final dist {s['mean_final_distance']:.2f}, "
            f"{s['feasible_pct']:.0f}% feasible"
        )
        panels[title] = {
            "radius": radius,
            "paths": [np.asarray(p) for p in rec["states"]],
            "feasible": list(feas),
        }
        rows = zip(rec["seeds"], cost, fd, feas.astype(int), _arr(rec["margin"]), strict=True)
        _write_csv(
            out / f"degradation_r{radius}.csv",
            ["seed", "cost", "final_distance", "feasible", "margin"],
            rows,
        )
    data = {"settings": _method_settings(method), "rows": summary}
    common.write_json_atomic(out / "degradation.json", data)
    return Computed(data, {"panels": panels, "trajectories": args.trajectories})


# -- (b) mountain plot, Fig. 3 ------------------------------------------------------------


MOUNTAIN = {"c_max": 1.0, "kappa": 1.0, "mu": 0.3, "temperature": 0.3, "x_goal": 1.6, "num_steps": 100}


def mountain_data(progress=(0.0, 0.5, 0.8, 0.95, 1.0), grid=601) -> dict:
    """g(x) = 1 - |x| (|x| ≤ 1), J(x) = ½(x - x_goal)², b = -μ log(g + c_s): curves at several s.

    Returns x, and per progress p: c_s, g + c_s, Ĵ = J + b (inf where dead) and the density
    exp(-Ĵ/λ) normalised to integrate to 1 on the grid. Uses :func:`ebmbd.barriers.barrier_cost`
    and :class:`ebmbd.EmergingBarrier`'s offset law, exactly as the solver does.
    """
    import jax.numpy as jnp

    from ebmbd.barriers import EmergingBarrier, barrier_cost

    cfg = MOUNTAIN
    barrier = EmergingBarrier(c_max=cfg["c_max"], kappa=cfg["kappa"], mu=cfg["mu"])
    x = np.linspace(-2.5, 2.5, grid)
    g = 1.0 - np.abs(x)
    j = 0.5 * (x - cfg["x_goal"]) ** 2
    S = cfg["num_steps"]
    curves = []
    for p in progress:
        k = int(round(p * (S - 1)))
        c = float(barrier.offset(k, S))
        b = np.asarray(barrier_cost(jnp.asarray(g[:, None]), c, barrier.mu), dtype=np.float64)
        j_hat = j + b
        logits = np.where(np.isfinite(j_hat), -j_hat / cfg["temperature"], -np.inf)
        dens = np.exp(logits - np.max(logits))
        dens /= np.trapezoid(dens, x)
        curves.append(
            {"progress": k / (S - 1), "k": k, "offset": c, "relaxed": g + c, "j_hat": j_hat, "density": dens}
        )
    return {"settings": dict(cfg), "x": x, "g": g, "J": j, "curves": curves}


def mountain(run: common.Run, args) -> Computed:
    out = run.out
    data = mountain_data()
    common.write_json_atomic(out / "mountain.json", data)
    x = np.asarray(data["x"])
    rows = []
    for c in data["curves"]:
        for xi, r, jh, d in zip(x, c["relaxed"], c["j_hat"], c["density"], strict=True):
            rows.append([c["progress"], c["offset"], xi, r, jh, d])
    _write_csv(out / "mountain.csv", ["progress", "offset", "x", "g_plus_c", "j_hat", "density"], rows)
    summary = {"settings": data["settings"], "offsets": [c["offset"] for c in data["curves"]]}
    return Computed(summary, {"data": data})


# -- (c) κ sweep, Fig. 5 ------------------------------------------------------------------


def kappa_methods(kappas, num_samples: int, num_steps: int) -> dict:
    """The authors' κ-sweep configuration: μ = 10, c_max = 0.8, λ = 0.01; plus MBD."""
    from ebmbd.methods import EBMBD, MBD
    from ebmbd.presets import FIGURE_2D_BARRIER

    base = dict(num_samples=num_samples, num_steps=num_steps, temperature=0.01)
    out = {
        f"kappa={k:g}": EBMBD(**base, barrier=dataclasses.replace(FIGURE_2D_BARRIER, kappa=k)) for k in kappas
    }
    out["mbd"] = MBD(**base)
    return out


def kappa_sweep(run: common.Run, args) -> Computed:
    from ebmbd.envs import obstacles2d

    out = run.out
    problem = obstacles2d.problem(target=(3.0, 5.0), horizon=70)
    methods = kappa_methods(args.kappas, args.kappa_samples, args.kappa_steps)
    seeds = list(range(args.kappa_seeds))
    S = args.kappa_steps

    def record(res, i):
        r = res[i]
        return {
            "seed": int(r.seed),
            "alive_fraction": r.history.alive_fraction,
            "feasible_fraction": r.history.feasible_fraction,
            "offset": r.history.offset,
            "cost": float(r.cost),
            "feasible": bool(r.feasible),
            "iterate_feasible": bool(r.iterate_feasible),
            "runtime_s": float(r.runtime_s),
            "compile_s": float(res.compile_s),
        }

    recs = {}
    for name, method in methods.items():
        config = {
            "method": common.method_settings(method),
            "problem": common.problem_settings(problem),
            "batch": len(seeds),
        }
        per_seed = _solve_group(
            run,
            f"kappa__{name}",
            config,
            problem,
            method,
            seeds,
            record,
            ("alive_fraction", "feasible_fraction", "offset", "cost", "feasible"),
            ex=args,
        )
        alive = np.stack([_arr(r["alive_fraction"]) for r in per_seed])
        feas_frac = np.stack([_arr(r["feasible_fraction"]) for r in per_seed])
        recs[name] = {
            "seeds": seeds,
            "dead_pct": list(100 * (1 - alive.mean(0))),
            "violating_pct": list(100 * (1 - feas_frac.mean(0))),
            "cost": [r["cost"] for r in per_seed],
            "feasible": [r["feasible"] for r in per_seed],
            "offset": per_seed[0]["offset"],
        }
    steps = [k for k in TABLE_STEPS if k < S] or [S - 1]
    table = {}
    for name, r in recs.items():
        cost = _arr(r["cost"])
        dead, viol = _arr(r["dead_pct"]), _arr(r["violating_pct"])
        table[name] = {
            "kappa": None if name == "mbd" else float(name.split("=")[1]),
            "dead_pct": {str(k): float(dead[k]) for k in steps},
            "violating_pct": {str(k): float(viol[k]) for k in steps},
            "final_cost_mean": float(np.mean(cost)),
            "final_cost_ci95": common.mean_ci(cost)[1],
            "feasible_pct": 100.0 * float(np.mean(r["feasible"])),
        }
    rows = []
    for name, r in recs.items():
        for k, (d, v, c) in enumerate(
            zip(_arr(r["dead_pct"]), _arr(r["violating_pct"]), r["offset"], strict=True)
        ):
            rows.append([name, k, d, v, common.to_float(c)])
    _write_csv(out / "kappa_sweep.csv", ["config", "step", "dead_pct", "violating_pct", "offset"], rows)
    settings = {
        "target": [3.0, 5.0],
        "horizon": 70,
        "seeds": len(seeds),
        "methods": {n: _method_settings(m) for n, m in methods.items()},
    }
    data = {"settings": settings, "table_steps": steps, "rows": table}
    common.write_json_atomic(out / "kappa_sweep.json", data)
    common.write_text_atomic(out / "kappa_sweep.md", kappa_markdown(table, steps))
    return Computed(data, {"recs": recs, "table": table, "S": S, "n_seeds": len(seeds)})


def kappa_markdown(table: dict, steps) -> str:
    header = ["config"] + [f"dead k={k}" for k in steps] + [f"viol. k={k}" for k in steps]
    header += ["final cost (±95% CI)", "feasible"]
    body = []
    for name, r in table.items():
        body.append(
            [name]
            + [f"{r['dead_pct'][str(k)]:.0f} %" for k in steps]
            + [f"{r['violating_pct'][str(k)]:.0f} %" for k in steps]
            + [f"{r['final_cost_mean']:.1f} ± {r['final_cost_ci95']:.1f}", f"{r['feasible_pct']:.0f} %"]
        )
    return common.markdown_table(header, body)


# -- (d) Theorem 1 against measurement ------------------------------------------------------


BOUND_TASK = {"dim": 4, "b": 1.0, "L": 1.0, "eps": 0.1, "mu": 0.02, "temperature": 0.01, "c_max": 0.5}
BOUND_KAPPAS = (2.0, 6.0)


def bound_task():
    """Linear constraint g = wᵀx + b, ‖w‖ = 1, and J = L wᵀx + ε/2 ‖(I - wwᵀ)x‖².

    Every assumption of Theorem 1 holds exactly except Assumption 3 (the iterate sits at
    the minimiser of the previous step's Ĵ), which the run only approximates:
    ∇J = L w + ε(I - wwᵀ)x is ε-Lipschitz (M_J = ε), ‖∇J(0)‖ = L, and the minimiser of
    J + b(·, c) is x* = (μ/L - c - b) w, so ‖x*‖ ≤ R = b + c_max - μ/L (for b > μ/L) and
    L_J = L + εR. Returns (problem, w, constants).
    """
    import jax.numpy as jnp

    from ebmbd.problems import Problem

    t = BOUND_TASK
    d = t["dim"]
    w = np.ones(d) / math.sqrt(d)
    wj = jnp.asarray(w, jnp.float32)
    L, eps, b = t["L"], t["eps"], t["b"]

    def cost(x):
        par = wj @ x
        perp = x - par * wj
        return L * par + 0.5 * eps * jnp.sum(perp * perp)

    problem = Problem(cost=cost, constraint=lambda x: wj @ x + b, dim=d, name="linear-barrier-task")
    radius = b + t["c_max"] - t["mu"] / L
    from ebmbd.analysis import lipschitz_bound

    consts = {"R": radius, "L_J": lipschitz_bound(L, eps, radius), "M_J": eps, "grad_J_at_0": L}
    return problem, w, consts


BOUND_PER_SEED = ("alive", "exact", "lemma", "layer", "pv", "pl", "feasible", "cost")


def bound_figure(run: common.Run, args) -> Computed:
    from ebmbd import analysis as A
    from ebmbd.barriers import EmergingBarrier
    from ebmbd.methods import EBMBD

    out = run.out
    t = BOUND_TASK
    problem, w, consts = bound_task()
    seeds = list(range(args.bound_seeds))
    results = {}
    for kappa in BOUND_KAPPAS:
        method = EBMBD(
            num_samples=200,
            num_steps=args.bound_steps,
            temperature=t["temperature"],
            barrier=EmergingBarrier(c_max=t["c_max"], kappa=kappa, mu=t["mu"]),
        )
        s = A.step_schedule(method)
        th = A.theorem1_schedule(method, consts["L_J"], consts["R"])
        th_wm = A.theorem1_schedule(method, consts["L_J"], consts["R"], assumption="weighted_mean")
        n = method.num_samples
        batch_cache: dict = {}

        def per_batch(res, method=method, s=s, th=th, n=n):
            """Per-seed arrays of one batch, shape (seeds, S) (pv: (seeds, S - 1))."""
            from scipy.stats import binom

            x = A.sampling_iterates(problem, method, res)
            g = x @ w + t["b"]
            alive = np.asarray(res.history.alive_fraction, dtype=np.float64)
            lemma = A.lemma1_bound(x, g, s.offset, s.alpha_bar, batch_dims=2)
            layer = np.full_like(g, np.nan)
            layer[:, 1:] = g[:, 1:] + s.offset[None, :-1]  # g(x_s) + c_{s+1}
            return {
                "alive": alive,
                "exact": A.alive_probability_linear(x, w, t["b"], s.offset, s.alpha_bar),
                "lemma": lemma,
                "layer": layer,
                # one-sided binomial tests of "alive >= Theorem 1" / ">= Lemma 1" at every step
                "pv": binom.cdf(np.rint(alive[:, 1:] * n), n, th[None, 1:]),
                "pl": binom.cdf(np.rint(alive * n), n, lemma),
                "feasible": np.asarray(res.feasible),
                "cost": np.asarray(res.cost),
            }

        def record(res, i, per_batch=per_batch, batch_cache=batch_cache):
            if batch_cache.get("res") is not res:
                batch_cache.update(res=res, arrays=per_batch(res))
            arrays = batch_cache["arrays"]
            return {"seed": int(res.seed[i]), **{k: arrays[k][i] for k in BOUND_PER_SEED}}

        config = {
            "method": common.method_settings(method),
            "problem": {"task": dict(t), "constants": consts, "kappa": kappa},
            "batch": len(seeds),
        }
        per_seed = _solve_group(
            run,
            f"bound__kappa{kappa:g}",
            config,
            problem,
            method,
            seeds,
            record,
            BOUND_PER_SEED,
            diagnostics=True,
            ex=args,
        )
        a = {k: np.stack([_arr(r[k]) for r in per_seed]) for k in BOUND_PER_SEED}
        alive, layer, pv, pl = a["alive"], a["layer"], a["pv"], a["pl"]
        results[f"{kappa:g}"] = {
            "kappa": float(method.barrier.kappa),
            "alive_mean": alive.mean(0),
            "alive_q05": np.quantile(alive, 0.05, axis=0),
            "alive_q95": np.quantile(alive, 0.95, axis=0),
            "exact_mean": a["exact"].mean(0),
            "lemma1_mean": a["lemma"].mean(0),
            "theorem1": th,
            "theorem1_weighted_mean": th_wm,
            "layer_mean": np.concatenate([[np.nan], layer[:, 1:].mean(0)]),
            "layer_min": np.concatenate([[np.nan], layer[:, 1:].min(0)]),
            "offset": s.offset,
            "sigma": s.sigma,
            "frac_steps_below_theorem1": float(np.mean(pv < 1e-3)),
            "frac_steps_layer_below_mu_over_LJ": float(np.mean(layer[:, 1:] < t["mu"] / consts["L_J"])),
            "frac_steps_below_lemma1": float(np.mean(pl < 1e-3)),
            # Bonferroni over every (seed, step): family-wise level 1e-3
            "theorem1_rejected_bonferroni": int(np.sum(pv < 1e-3 / pv.size)),
            "lemma1_rejected_bonferroni": int(np.sum(pl < 1e-3 / pl.size)),
            "feasible_pct": 100.0 * float(np.mean(a["feasible"])),
            "cost_mean": float(np.mean(a["cost"])),
        }
        # the same JSON round trip as the records: ±inf as strings, NaN as null
        results[f"{kappa:g}"] = json.loads(json.dumps(common._jsonable(results[f"{kappa:g}"])))
    rows = []
    for kap, r in results.items():
        for k in range(args.bound_steps):
            rows.append([kap, k] + [common.to_float(r[key][k]) for key in BOUND_COLUMNS])
    _write_csv(
        out / "bound.csv",
        ["kappa", "step", *BOUND_COLUMNS],
        rows,
    )
    data = {"task": {**t, **consts}, "seeds": len(seeds), "steps": args.bound_steps}
    data["summary"] = {
        kap: {
            key: r[key]
            for key in (
                "frac_steps_below_theorem1",
                "frac_steps_layer_below_mu_over_LJ",
                "frac_steps_below_lemma1",
                "theorem1_rejected_bonferroni",
                "lemma1_rejected_bonferroni",
                "feasible_pct",
                "cost_mean",
            )
        }
        for kap, r in results.items()
    }
    from scipy.stats import binom

    for kap, r in results.items():
        # pooled over seeds: the bound depends on the schedule only, so the alive count of a
        # step summed over seeds is a sum of binomials with p ≥ bound if Theorem 1 holds
        n = 200 * len(seeds)
        pooled = np.rint(_arr(r["alive_mean"]) * n)
        th = _arr(r["theorem1"])
        pv = binom.cdf(pooled[1:], n, th[1:])
        below = [int(k) + 1 for k in np.flatnonzero(pv < 1e-3 / pv.size)]
        data["summary"][kap]["theorem1_pooled_violated_steps"] = below
        r["pooled_violated_steps"] = below
    common.write_json_atomic(out / "bound.json", data)
    return Computed(data, {"results": results, "consts": consts, "n_seeds": len(seeds), "t": BOUND_TASK})


# -- (e) intermediate iterates, like Fig. 7b --------------------------------------------------


def iterates_methods() -> dict:
    """The authors' figure settings: 440 samples, λ = 0.1, μ = 10, κ = 0.4."""
    from ebmbd.methods import EBMBD, MBD
    from ebmbd.presets import FIGURE_2D_BARRIER

    base = dict(num_samples=440, num_steps=100, temperature=0.1)
    return {"mbd": MBD(**base), "eb-mbd": EBMBD(**base, barrier=FIGURE_2D_BARRIER)}


def iterates(run: common.Run, args) -> Computed:
    import jax

    from ebmbd.envs import obstacles2d
    from ebmbd.solver import solve

    out = run.out

    problem = obstacles2d.problem(target=(3.0, 5.0))
    methods = iterates_methods()
    recs = {}
    for name in ("mbd", "eb-mbd"):
        method = methods[name]

        group, seed = f"iterates__{name}", args.iterates_seed
        config = {
            "method": common.method_settings(method),
            "problem": common.problem_settings(problem),
            "every": args.every,
        }
        required = ("steps", "states", "iterate_margin", "iterate_cost", "cost", "feasible")
        if run.pending(group, [seed], config, required):
            res = solve(problem, method, seed=seed, diagnostics=True)
            its = np.asarray(res.history.iterates)
            S = its.shape[0]
            ks = sorted(set(range(args.every - 1, S, args.every)) | {S - 1})
            states = jax.jit(jax.vmap(lambda y: problem.outputs(y)["states"]))(its[ks])
            rec = {
                "seed": seed,
                "steps": ks,
                "states": np.asarray(states),
                "iterate_margin": np.asarray(res.history.iterate_margin)[ks],
                "iterate_cost": np.asarray(res.history.iterate_cost)[ks],
                "returned_states": res.states,
                "cost": float(res.cost),
                "feasible": bool(res.feasible),
            }
            run.write(group, seed, config, rec)
        recs[name] = run.load({group: [seed]})[group][0]
    rows = []
    for name, r in recs.items():
        for k, m, c in zip(r["steps"], r["iterate_margin"], r["iterate_cost"], strict=True):
            rows.append([name, k, common.to_float(m), common.to_float(c)])
    _write_csv(out / "iterates.csv", ["method", "step", "iterate_margin", "iterate_cost"], rows)
    data = {
        "settings": {n: _method_settings(methods[n]) for n in recs},
        "seed": args.iterates_seed,
        "every": args.every,
        "rows": {
            n: {"steps": r["steps"], "cost": r["cost"], "feasible": r["feasible"]} for n, r in recs.items()
        },
    }
    common.write_json_atomic(out / "iterates.json", data)
    picture = {"recs": recs, "info": problem.info, "every": args.every, "seed": args.iterates_seed}
    return Computed(data, picture)


# -- driver ----------------------------------------------------------------------------------


def _method_settings(method) -> dict:
    return json.loads(json.dumps(dataclasses.asdict(method), default=str))


RUNNERS = {
    "degradation": degradation,
    "mountain": mountain,
    "kappa": kappa_sweep,
    "bound": bound_figure,
    "iterates": iterates,
}
PLOTS = {
    "degradation": figure_plots.plot_degradation,
    "mountain": figure_plots.plot_mountain,
    "kappa": figure_plots.plot_kappa,
    "bound": figure_plots.plot_bound,
    "iterates": figure_plots.plot_iterates,
}
OUTPUTS = {
    "degradation": "degradation.png",
    "mountain": "mountain.png",
    "kappa": "kappa_sweep.png",
    "bound": "bound.png",
    "iterates": "iterates.png",
}


def _fmt_value(v) -> str:
    return f"{v:.4g}" if isinstance(v, int | float) else str(v)


def main(args: argparse.Namespace) -> int:
    names = _check_args(args)
    executor.from_args(args)  # bad executor flags fail before anything compiles
    with common.open_run(
        args.out, "figures", force=args.force, resume=args.resume, recompute_stale=args.recompute_stale
    ) as run:
        return _run_figures(run, names, args)


def _run_figures(run: common.Run, names: list[str], args) -> int:
    out = run.out
    timings = {}
    for name in names:
        t0 = time.perf_counter()
        data, picture = RUNNERS[name](run, args)
        PLOTS[name](out, **picture)
        timings[name] = time.perf_counter() - t0
        print(f"{name}: wrote {out / OUTPUTS[name]} in {timings[name]:.1f} s")
        if name == "kappa":
            print(kappa_markdown(data["rows"], data["table_steps"]))
        if name == "degradation":
            for r, row in data["rows"].items():
                print(
                    f"  radius {r}: mean cost {row['mean_cost']:.1f}, final distance "
                    f"{row['mean_final_distance']:.3f}, feasible {row['feasible_pct']:.0f} %"
                )
        if name == "bound":
            for kap, row in data["summary"].items():
                print(f"  κ = {kap}: " + ", ".join(f"{k} {_fmt_value(v)}" for k, v in row.items()))
    common.write_json_atomic(out / "figures_timings.json", timings)
    return 0
