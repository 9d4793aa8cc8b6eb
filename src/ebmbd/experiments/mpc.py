"""Closed-loop control: planners as receding-horizon controllers in a world that is not their model.

``ebmbd reproduce mpc --task uvms`` (default) runs one episode per seed and method on
the UVMS task in a water current (``--current`` m/s plus gusts), with ±10 % thruster
gain errors and sensor noise (``ebmbd.envs.uvms.closed_loop``);
``--task 2d`` runs the 2D task with moving obstacles and a drift
(``ebmbd.envs.moving2d``). Methods, all replanning every ``--replan-every`` steps
with warm starts of ``--warm-steps`` reverse steps (same samples per step):

* ``eb-mbd``: EB-MBD MPC with the shield (a new plan replaces the executed one
  only if feasible from the measured state, else the backup's remainder is kept;
  when neither is feasible, a feasibility-restoration solve proposes a third);
* ``mbd``: MBD MPC; ``mppi``: MPPI with a collision penalty; ``cem``: CEM,
  feasible-first (these adopt every new plan, as MPC libraries do);
* ``open-loop``: the first EB-MBD plan executed blind.

Every first plan is the method's full cold solve, made before the episode starts
(EB-MBD's is restored at rest if it is not feasible); with ``--first-restarts K`` it is
the feasible one of lowest model cost of K cold solves with different keys. With
``--hold-steps N`` each episode starts with N steps of the hold action (zero thrust, the
arm still) while the current is estimated; the first plan is then made from the measured
state in the estimated current (the hold is part of the episode's ``--episode-steps``).
Each episode is written atomically to ``DIR/records/<method>__seed<k>.json``
(executed states ``qpos``, ``success``, ``collided``, ``min_clearance``, the
clearance over time and the tick log without wall times; deterministic, so a
resumed run gives identical records) and its wall times to
``DIR/timing/<method>__seed<k>.json``. ``DIR/summary.json`` and ``DIR/summary.md``
then give per method the success and collision rates, min clearance, real-time
factor (simulated s / wall s of the loop after the first plan) and replan rate, and
``DIR/clearance.png`` the true clearance over time.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from ebmbd.experiments import arguments, common

METHODS = ("eb-mbd", "mbd", "mppi", "cem", "open-loop")
SHIELDED = ("eb-mbd", "open-loop")


def add_arguments(p: argparse.ArgumentParser) -> None:
    arguments.add_run_arguments(p, resume_help="continue an interrupted run in --out", recompute_stale=False)
    p.add_argument("--task", default="uvms", choices=("uvms", "2d"), help="uvms (default) or 2d")
    p.add_argument("--seeds", type=int, default=30, help="episodes per method (default 30)")
    p.add_argument("--first-seed", type=int, default=0, help="first seed (default 0)")
    p.add_argument("--methods", default=",".join(METHODS), help="subset of " + ",".join(METHODS))
    p.add_argument("--current", type=float, default=0.1, help="UVMS: current speed in m/s (default 0.1)")
    p.add_argument("--gain-error", type=float, default=0.1, help="UVMS: thruster gain error (default 0.1)")
    p.add_argument("--drift", type=float, default=0.02, help="2D: drift per step (default 0.02)")
    p.add_argument("--replan-every", type=int, default=None, help="steps between replans (uvms 10, 2d 2)")
    p.add_argument("--warm-steps", type=int, default=None, help="steps of a warm replan (uvms 3, 2d 20)")
    p.add_argument("--samples", type=int, default=None, help="samples per replan step (uvms 64, 2d 256)")
    p.add_argument("--steps", type=int, default=None, help="reverse steps of a cold solve (uvms 60, 2d 100)")
    p.add_argument("--horizon", type=int, default=None, help="plan horizon H (uvms 100, 2d 40)")
    p.add_argument("--episode-steps", type=int, default=None, help="steps per episode (uvms 150, 2d 80)")
    p.add_argument("--margin", type=float, default=None, help="tightening δ (uvms 0.005 m, 2d 0.1)")
    p.add_argument("--warm-from", type=float, default=None, help="progress a warm replan starts at (0.5)")
    p.add_argument(
        "--recovery-steps", type=int, default=None, help="steps of in-loop cold solves (uvms 3, 2d --steps)"
    )
    p.add_argument(
        "--first-samples", type=int, default=None, help="samples of the first plan (uvms 128, 2d --samples)"
    )
    p.add_argument(
        "--first-steps", type=int, default=None, help="steps of the first plan (uvms 60, 2d --steps)"
    )
    p.add_argument(
        "--first-restarts",
        type=int,
        default=None,
        help="cold solves of the first plan; the feasible one of lowest cost is kept (uvms 16, 2d 1)",
    )
    p.add_argument(
        "--restore-warm",
        type=int,
        default=None,
        help="1: restorations also solve warm from the failed plan, the cheapest feasible runs (default 0)",
    )
    p.add_argument(
        "--estimate-current",
        type=int,
        default=None,
        help="uvms: 1 plans in the estimated current, 0 in still water",
    )
    p.add_argument(
        "--keep-better", type=int, default=None, help="uvms: 1 keeps the executed plan when cheaper (shield)"
    )
    p.add_argument(
        "--hold-steps",
        type=int,
        default=None,
        help="steps of the hold (zero action, measuring) before the first plan, in the episode (default 0)",
    )
    p.add_argument(
        "--track",
        type=int,
        default=None,
        help="uvms: 1 (default) executes every closed-loop plan through a tracking law (time-varying LQR)",
    )
    p.add_argument(
        "--keep-feasible",
        type=int,
        default=None,
        help="1: the shield keeps the executed plan while it stays feasible (default 0)",
    )
    p.add_argument(
        "--check-margin",
        type=float,
        default=None,
        help="uvms, with --track 1: tightening of the tracked backup's check in m (default --margin / 2)",
    )
    p.add_argument("--realtime", action="store_true", help="delay plans by their wall time")


DEFAULTS = {
    "uvms": dict(
        replan_every=10,
        warm_steps=3,
        warm_from=0.5,
        samples=64,
        steps=60,
        horizon=100,
        episode_steps=150,
        margin=0.005,
        recovery_steps=3,
        first_samples=128,
        first_steps=60,
        first_restarts=16,
        restore_warm=0,
        estimate_current=1,
        keep_better=1,
        hold_steps=0,
        track=1,
        keep_feasible=0,
        check_margin=None,  # None: half of --margin
    ),
    "2d": dict(
        replan_every=2,
        warm_steps=20,
        warm_from=0.5,
        samples=256,
        steps=100,
        horizon=40,
        episode_steps=80,
        margin=0.1,
        recovery_steps=None,  # None: the cold solve's --steps
        first_samples=None,  # None: --samples
        first_steps=None,  # None: --steps
        first_restarts=1,
        restore_warm=0,
        hold_steps=0,
        track=0,
        keep_feasible=0,
    ),
}
# the tightening δ_j = δ min(1, j / ramp) must exceed the drift that can accumulate
# before the next measurement: 2D, ramp = replan_every = 2, δ_j = 0.05 j >= j (0.02 + 3σ√2)
MARGIN_RAMP = {"uvms": 10, "2d": 2}
TOLERANCE_2D = 0.5


def settings(args) -> dict:
    """The run's configuration: the task defaults with the command line's overrides."""
    cfg = dict(DEFAULTS[args.task])
    for k in cfg:
        v = getattr(args, k, None)
        if v is not None:
            cfg[k] = v
    for k, like in (("recovery_steps", "steps"), ("first_samples", "samples"), ("first_steps", "steps")):
        if cfg[k] is None:
            cfg[k] = cfg[like]
    ints = ("replan_every", "warm_steps", "samples", "steps", "horizon", "episode_steps")
    for k in (*ints, "recovery_steps", "first_samples", "first_steps", "first_restarts"):
        if isinstance(cfg[k], bool) or not isinstance(cfg[k], int) or cfg[k] < 1:
            raise ValueError(f"--{k.replace('_', '-')} must be a positive integer, got {cfg[k]!r}")
    hold = cfg["hold_steps"]
    if isinstance(hold, bool) or not isinstance(hold, int) or not 0 <= hold < cfg["episode_steps"]:
        raise ValueError(
            f"--hold-steps must be an integer in [0, --episode-steps = {cfg['episode_steps']}), got {hold!r}"
        )
    for k in ("track", "keep_feasible"):
        if cfg[k] not in (0, 1) or isinstance(cfg[k], bool):
            raise ValueError(f"--{k.replace('_', '-')} must be 0 or 1, got {cfg[k]!r}")
    if args.task == "uvms" and cfg["check_margin"] is None:
        cfg["check_margin"] = cfg["margin"] / 2
    if cfg.get("check_margin") is not None and not 0 <= cfg["check_margin"] <= cfg["margin"]:
        bound = cfg["margin"]
        raise ValueError(f"--check-margin must be in [0, --margin = {bound}], got {cfg['check_margin']}")
    if cfg["track"] and args.task != "uvms":
        raise ValueError("--track 1 needs a task with a tracking law: only --task uvms has one")
    if cfg["warm_steps"] > cfg["steps"]:
        raise ValueError(f"--warm-steps ({cfg['warm_steps']}) must be <= --steps ({cfg['steps']})")
    if cfg["recovery_steps"] > cfg["steps"]:
        raise ValueError(f"--recovery-steps ({cfg['recovery_steps']}) must be <= --steps ({cfg['steps']})")
    if not (math.isfinite(cfg["warm_from"]) and 0 <= cfg["warm_from"] < 1):
        raise ValueError(f"--warm-from must be in [0, 1), got {cfg['warm_from']}")
    if not (math.isfinite(cfg["margin"]) and cfg["margin"] >= 0):
        raise ValueError(f"--margin must be a number >= 0, got {cfg['margin']}")
    cfg.update(task=args.task, realtime=bool(args.realtime))
    if args.task == "uvms":
        if not (math.isfinite(args.current) and args.current >= 0):
            raise ValueError(f"--current must be a speed >= 0 in m/s, got {args.current}")
        if not 0 <= args.gain_error < 1:
            raise ValueError(f"--gain-error must be in [0, 1), got {args.gain_error}")
        cfg.update(current=args.current, gain_error=args.gain_error)
    else:
        if not (math.isfinite(args.drift) and args.drift >= 0):
            raise ValueError(f"--drift must be a number >= 0, got {args.drift}")
        cfg.update(drift=args.drift)
    return cfg


def planners(cfg: dict, first: bool = False) -> dict:
    """The method of each closed-loop row, at the run's replan budget (``first``: the first plan's)."""
    from ebmbd.methods import CEM, MPPI

    if first:
        budget = dict(num_samples=cfg["first_samples"], num_steps=cfg["first_steps"])
    else:
        budget = dict(num_samples=cfg["samples"], num_steps=cfg["steps"])
    if cfg["task"] == "uvms":
        from ebmbd.envs import uvms

        base = uvms.methods()
        eb, mbd = (dataclasses.replace(base[k], **budget) for k in ("eb-mbd", "mbd"))
        extra = dict(temperature=eb.temperature, output_rule="lowest-cost", noise="hash")
    else:
        from ebmbd.envs import obstacles2d

        base = obstacles2d.methods()
        eb, mbd = (dataclasses.replace(base[k], **budget) for k in ("eb-mbd", "mbd"))
        extra = dict(temperature=eb.temperature)
    return {
        "eb-mbd": eb,
        "mbd": mbd,
        "mppi": MPPI(**budget, **extra, constraint_mode="penalty"),
        "cem": CEM(
            **budget, output_rule=extra.get("output_rule", "iterate"), noise=extra.get("noise", "threefry")
        ),
        "open-loop": eb,
    }


def make_task(cfg: dict, seed: int):
    """(task, plant) of one episode."""
    ramp = MARGIN_RAMP[cfg["task"]]
    if cfg["task"] == "uvms":
        from ebmbd.envs.uvms import closed_loop

        estimate = bool(cfg["estimate_current"])
        task = _uvms_task(cfg["horizon"], cfg["margin"], ramp, estimate, cfg.get("check_margin"))
        plant = closed_loop.Plant(current=cfg["current"], gain_error=cfg["gain_error"], seed=seed)
        return task, plant
    from ebmbd.envs import moving2d

    duration = cfg["episode_steps"] + cfg["horizon"]
    sc = moving2d.scene(seed, duration=duration)
    task = moving2d.Task(sc, horizon=cfg["horizon"], margin=cfg["margin"], margin_ramp=ramp)
    plant = moving2d.Plant(sc, drift=moving2d.random_drift(seed, cfg["drift"]), drift_noise=0.005, seed=seed)
    return task, plant


_UVMS_TASKS: dict = {}


def _uvms_task(horizon, margin, ramp, estimate, check_margin=None):
    """One UVMS task per configuration and process (its rollout pool is reused by every episode)."""
    from ebmbd.envs.uvms import closed_loop

    key = (horizon, margin, ramp, estimate, check_margin)
    if key not in _UVMS_TASKS:
        _UVMS_TASKS[key] = closed_loop.Task(
            horizon=horizon,
            margin=margin,
            margin_ramp=ramp,
            estimate_current=estimate,
            check_margin=check_margin,
        )
    return _UVMS_TASKS[key]


def controller(cfg: dict, name: str, task):
    from ebmbd.mpc import Controller

    method = planners(cfg)[name]
    first = planners(cfg, first=True)[name]
    return Controller(
        task,
        method,
        initial_method=None if first == method else first,
        recovery_steps=cfg["recovery_steps"],
        keep_better=bool(cfg.get("keep_better", 0)),
        keep_feasible=bool(cfg.get("keep_feasible", 0)),
        first_restarts=cfg.get("first_restarts", 1),
        restore_from="both" if cfg.get("restore_warm", 0) else "noise",
        hold_steps=cfg.get("hold_steps", 0),
        track=bool(cfg.get("track", 0)) and name != "open-loop",
        replan_every=cfg["replan_every"],
        warm_steps=cfg["warm_steps"],
        warm_from=cfg.get("warm_from", 0.5),
        shield=name in SHIELDED,
        realtime=cfg["realtime"],
        open_loop=name == "open-loop",
    )


def episode(cfg: dict, name: str, seed: int, progress=None) -> tuple[dict, dict, object]:
    """Run one episode; returns (record, timing, episode)."""
    from ebmbd.mpc import tick_dicts

    task, plant = make_task(cfg, seed)
    ctl = controller(cfg, name, task)
    # compile every piece first (cached per process), on the true state: timings exclude compilation
    if cfg["task"] == "uvms":
        ctl.compile((plant.data.qpos.copy(), plant.data.qvel.copy()))
        plant.clearance(), plant.wrist_inside()  # the plant's true-clearance check, compiled once
    else:
        ctl.compile(plant.state())
    ep = ctl.run(plant, cfg["episode_steps"], seed=seed, progress=progress)
    if cfg["task"] == "uvms":
        reached = plant.wrist_inside()
        final_distance = None
    else:
        final_distance = float(np.linalg.norm(ep.states[-1] - task.scene.target))
        reached = final_distance <= TOLERANCE_2D
    ticks = tick_dicts(ep)
    for t in ticks:
        t.pop("solve_s")
    record = {
        "method": name,
        "seed": int(seed),
        "task": cfg["task"],
        "qpos": ep.states,
        "success": bool(reached and not ep.collided),
        "reached": bool(reached),
        "collided": ep.collided,
        "min_clearance": ep.min_clearance,
        "clearance": ep.clearance,
        "final_distance": final_distance,
        "first_feasible": ep.first_feasible,
        "replans": ep.replans,
        "cold_replans": ep.cold_replans,
        "restorations": ep.restorations,
        "backups": ep.backups,
        "unsafe": ep.unsafe,
        "evaluations": ep.evaluations,
        "first_evaluations": ep.first_evaluations,
        "first_candidates": [list(c) for c in ep.first_candidates],
        "first_pick": ep.first_pick,
        "hold_steps": ep.hold_steps,
        "tracked": ep.tracked,
        "ticks": ticks,
    }
    timing = {
        "first_solve_s": ep.first_solve_s,
        "hold_wall_s": ep.hold_wall_s,
        "loop_wall_s": ep.loop_wall_s,
        "replan_wall_s": ep.replan_wall_s,
        "simulated_s": ep.simulated_s,
        "real_time_factor": ep.real_time_factor,
        "replan_hz": ep.replan_hz,
        "solve_s": [t.solve_s for t in ep.ticks],
    }
    return record, timing, ep


def timing_path(out: Path, name: str, seed: int) -> Path:
    return out / "timing" / common.record_path(out, name, seed).name


def summarise(out: Path, cfg: dict, names, seeds) -> dict:
    """Per-method figures from the records and timing files alone."""
    rows = {}
    for name in names:
        recs = [common.load_record(out, name, s) for s in seeds]
        recs = [r for r in recs if r is not None]
        if not recs:
            continue
        times = []
        for r in recs:
            p = timing_path(out, name, r["seed"])
            if p.exists():
                times.append(json.loads(p.read_text()))
        sim = sum(t["simulated_s"] for t in times)
        wall = sum(t["loop_wall_s"] for t in times)
        replans = sum(r["replans"] for r in recs if timing_path(out, name, r["seed"]).exists())
        replan_wall = sum(t["replan_wall_s"] for t in times)
        n = len(recs)
        succ = sum(r["success"] for r in recs)
        lo, hi = common.wilson_interval(succ, n)
        rows[name] = {
            "episodes": n,
            "success_rate": succ / n,
            "success_ci95": [lo, hi],
            "collision_rate": sum(r["collided"] for r in recs) / n,
            "reach_rate": sum(r["reached"] for r in recs) / n,
            "min_clearance": min(common.to_float(r["min_clearance"]) for r in recs),
            "median_min_clearance": float(np.median([common.to_float(r["min_clearance"]) for r in recs])),
            "real_time_factor": sim / wall if wall > 0 else None,
            "replan_hz": replans / replan_wall if replan_wall > 0 else None,
            "backups": sum(r["backups"] for r in recs),
            "unsafe_replans": sum(r["unsafe"] for r in recs),
            "restorations": sum(r.get("restorations", 0) for r in recs),
            "cold_replans": sum(r["cold_replans"] for r in recs),
            "replans": sum(r["replans"] for r in recs),
            "evaluations_per_replan": (
                sum(r["evaluations"] for r in recs) / max(1, sum(r["replans"] for r in recs))
            ),
            "first_plan_evaluations": recs[0]["first_evaluations"],
            "shield": name in SHIELDED and name != "open-loop",
        }
    summary = {"config": cfg, "seeds": [int(s) for s in seeds], "methods": rows}
    common.write_json_atomic(out / "summary.json", summary)
    header = ["method", "episodes", "success %", "collisions %", "min clearance", "RTF", "replan Hz"]
    header.append("backups")
    table = [
        [
            name,
            r["episodes"],
            f"{100 * r['success_rate']:.0f}",
            f"{100 * r['collision_rate']:.0f}",
            f"{r['min_clearance']:.4f}",
            "-" if r["real_time_factor"] is None else f"{r['real_time_factor']:.2f}",
            "-" if r["replan_hz"] is None else f"{r['replan_hz']:.1f}",
            r["backups"],
        ]
        for name, r in rows.items()
    ]
    common.write_text_atomic(out / "summary.md", common.markdown_table(header, table))
    return summary


def clearance_figure(out: Path, cfg: dict, names, seeds, path: Path) -> Path | None:
    """True clearance over time of every episode, one panel per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [n for n in names if any(common.load_record(out, n, s) for s in seeds)]
    if not names:
        return None
    dt = 0.03 if cfg["task"] == "uvms" else 1.0
    fig, axes = plt.subplots(1, len(names), figsize=(3.2 * len(names), 3.0), sharey=True, squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        for s in seeds:
            r = common.load_record(out, name, s)
            if r is None:
                continue
            c = np.array([common.to_float(v) for v in r["clearance"]])
            colour = "tab:red" if r["collided"] else "tab:blue"
            ax.plot(np.arange(c.size) * dt, c, color=colour, lw=0.7, alpha=0.6)
        ax.axhline(0, color="black", lw=0.8)
        ax.set_title(name)
        ax.set_xlabel("time (s)" if cfg["task"] == "uvms" else "control step")
    axes[0][0].set_ylabel("true clearance g" + (" (m)" if cfg["task"] == "uvms" else ""))
    if cfg["task"] == "uvms":
        axes[0][0].set_ylim(-0.05, 0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def saved_config(cfg: dict) -> dict:
    """``DIR/config.json``: the run's settings, the package version and every planner's full
    configuration (replans and first plan), so that a resume never reuses the episodes of an
    edited or upgraded method under the same name."""
    plans = {k: planners(cfg, first=k == "first") for k in ("replan", "first")}
    return dict(
        cfg,
        version=common._version(),
        planners={k: {n: common.method_settings(m) for n, m in v.items()} for k, v in plans.items()},
    )


def main(args) -> int:
    from tqdm import tqdm

    cfg = settings(args)
    names = [n.strip() for n in args.methods.split(",") if n.strip()]
    bad = [n for n in names if n not in METHODS]
    if bad or not names:
        raise ValueError(f"--methods: unknown {bad}; choose from {','.join(METHODS)}")
    if args.seeds < 1:
        raise ValueError(f"--seeds must be a positive integer, got {args.seeds}")
    out = common.prepare_out_dir(args.out, force=args.force, resume=args.resume)
    (out / "timing").mkdir(exist_ok=True)
    config_path = out / "config.json"
    saved = saved_config(cfg)
    if config_path.exists() and args.resume:
        previous = json.loads(config_path.read_text())
        if previous != json.loads(json.dumps(saved)):
            changed = sorted(k for k in set(previous) | set(saved) if previous.get(k) != saved.get(k))
            raise ValueError(
                f"--resume: {config_path} was written with other settings (they differ in "
                f"{', '.join(changed)}); use a new --out"
            )
    common.write_json_atomic(config_path, saved)
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    todo = [(n, s) for s in seeds for n in names if common.load_record(out, n, s) is None]
    for name, seed in tqdm(todo, desc="episodes", unit="ep"):
        record, timing, _ = episode(cfg, name, seed)
        common.write_json_atomic(timing_path(out, name, seed), timing)
        common.write_json_atomic(common.record_path(out, name, seed), record)
    summary = summarise(out, cfg, names, seeds)
    clearance_figure(out, cfg, names, seeds, out / "clearance.png")
    print((out / "summary.md").read_text())
    print(f"wrote {out / 'summary.json'}")
    return 0 if summary["methods"] else 1


def add_episode_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``ebmbd mpc TASK``: one episode of one method."""
    p.add_argument("task", choices=("uvms", "2d"), help="uvms or 2d")
    p.add_argument("--method", default="eb-mbd", help="one of " + ",".join(METHODS) + " (default eb-mbd)")
    p.add_argument("--seed", type=int, default=0, help="episode seed (default 0)")
    p.add_argument("--current", type=float, default=0.1, help="UVMS: current speed in m/s (default 0.1)")
    p.add_argument("--gain-error", type=float, default=0.1, help="UVMS: thruster gain error (default 0.1)")
    p.add_argument("--drift", type=float, default=0.02, help="2D: drift per step (default 0.02)")
    for k in DEFAULTS["uvms"]:
        kind = float if k in ("margin", "warm_from", "check_margin") else int
        p.add_argument("--" + k.replace("_", "-"), type=kind, default=None)
    p.add_argument("--realtime", action="store_true", help="delay each plan by its wall time")
    p.add_argument("--video", help="UVMS: write a GIF (or .mp4) of the executed episode here")
    p.add_argument("--plot", help="write a PNG of the true clearance over time here")
    p.add_argument("--log", help="write the per-tick log as JSON here")


def run_one(args) -> int:
    """``ebmbd mpc TASK``: one episode with a progress bar; optional GIF, plot and tick log."""
    from tqdm import tqdm

    if args.method not in METHODS:
        raise ValueError(f"--method: unknown {args.method!r}; choose one of {','.join(METHODS)}")
    if args.video and args.task != "uvms":
        raise ValueError("--video is available for the uvms task; use --plot for 2d")
    cfg = settings(args)
    bar = tqdm(total=cfg["episode_steps"], desc=f"{args.method} seed {args.seed}", unit="step")
    bar.set_postfix_str("first plan (and compilation)")
    record, timing, ep = episode(cfg, args.method, args.seed, progress=lambda t: bar.update(1))
    bar.close()
    rtf = timing["real_time_factor"]
    print(
        f"success {record['success']}  collided {record['collided']}  min clearance "
        f"{record['min_clearance']:.4f}  replans {record['replans']} (backups {record['backups']}, "
        f"unsafe {record['unsafe']}, cold {record['cold_replans']})  real-time factor {rtf:.2f}  "
        f"replan {timing['replan_hz']:.1f} Hz (the machine's load included)"
    )
    if args.log:
        log = [dict(t, solve_s=s) for t, s in zip(record["ticks"], timing["solve_s"], strict=True)]
        common.write_json_atomic(args.log, log)
        print(f"wrote {args.log}")
    if args.video:
        from ebmbd.envs import uvms
        from ebmbd.envs.uvms.render import save_animation

        path = save_animation(uvms.load_model(), np.asarray(ep.states), args.video, fps=1 / 0.03, stride=2)
        print(f"wrote {path}")
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        dt = 0.03 if args.task == "uvms" else 1.0
        fig, ax = plt.subplots(figsize=(5, 3))
        ax.plot(np.arange(ep.clearance.size) * dt, ep.clearance)
        ax.axhline(0, color="black", lw=0.8)
        ax.set_xlabel("time (s)" if args.task == "uvms" else "control step")
        ax.set_ylabel("true clearance")
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)
        plt.close(fig)
        print(f"wrote {args.plot}")
    return 0
