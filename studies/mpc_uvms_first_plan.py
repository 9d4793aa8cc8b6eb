"""UVMS closed loop: does the lowest-cost of K cold first plans enter the box, in the model?

For each seed, the first plan of ``ebmbd reproduce mpc --task uvms`` (made at rest from
the plant's first measurement, in still water; with ``--hold-steps N`` after the N steps
of the hold, in the estimated current, as the controller makes it) is solved K times with
the keys the controller's ``first_restarts`` uses. Each candidate is rolled out in the
model and the script prints its cost J, margin, whether the wrist ends inside the box
(at the plan's last state x_H, in the model's current) and the current estimate's error,
then the fraction of seeds whose lowest-cost feasible candidate among the first k ends
inside (in the model, and executed blind on the plant from the same state), for
k = 1, 2, 4, ... K. The box test is read here, for the measurement only; the
controller's choice reads J and g alone.

    PYTHONPATH=src python studies/mpc_uvms_first_plan.py --first-seed 100 --seeds 10 --restarts 8 \
        [reproduce mpc flags, e.g. --margin 0.015]

``--records DIR`` instead reads the records of a ``reproduce mpc --task uvms`` run and
prints, per episode, the executed wrist's smallest and final distance to the target
(forward kinematics of the recorded qpos), the first plan's candidates (J, ``!`` when
infeasible) and the pick, the outcome, and the replan in force at a first collision:

    PYTHONPATH=src python studies/mpc_uvms_first_plan.py --records DIR --method eb-mbd
"""

from __future__ import annotations

import argparse
import json
import sys

import jax
import numpy as np

from ebmbd import mpc
from ebmbd.envs.uvms import task as uvms_task
from ebmbd.experiments import mpc as exp


def _blind(plant, actions) -> tuple[bool, float]:
    """(wrist inside at the end, min true clearance) of ``actions`` executed blind on ``plant``,
    which is then put back in its state."""
    import mujoco

    m, d = plant.model, plant.data
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    saved = np.zeros(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, saved, spec)
    clear = [plant.clearance()]
    for a in actions:
        plant.step(a)
        clear.append(plant.clearance())
    inside = plant.wrist_inside()
    mujoco.mj_setState(m, d, saved, spec)
    plant._set_wind()
    mujoco.mj_forward(m, d)
    return inside, float(min(clear))


def candidates(cfg: dict, seed: int, restarts: int) -> list[dict]:
    task, plant = exp.make_task(cfg, seed)
    ctl = exp.controller(cfg, "eb-mbd", task)
    ctl.compile((plant.data.qpos.copy(), plant.data.qvel.copy()))
    task.reset()
    hold = int(cfg.get("hold_steps", 0))
    zero_action = task.action(np.zeros(task.decision_shape[1:], np.float32))
    for t in range(hold):  # the controller's hold: measure, then the hold action
        task.params(plant.measure(), t)
        plant.step(zero_action)
        task.observe(zero_action)
    params = task.params(plant.measure(), hold)  # the first plan's measurement (and current estimate)
    wind = np.asarray(params["wind"], np.float64)
    base_key = jax.random.PRNGKey(int(seed))
    zero = np.zeros(tuple(task.decision_shape), np.float32)
    geo = task.base.geometry
    rows = []
    for i in range(restarts):
        key = jax.random.fold_in(base_key, 0 if i == 0 else mpc._RESTART_KEY + i)
        res, wall = ctl._solve("first", params, zero, key)
        u = np.asarray(task.base.actions(res["decision"]))[None]
        (sens,) = task.rollout.host(params["state0"], u, False, wind)  # in the model's current
        sens = sens.astype(np.float32)
        inside = np.asarray(uvms_task.wrist_inside(sens, geo))[0]
        wrist = np.asarray(uvms_task.sensor(sens, geo, "wrist_pos"))[0]
        blind = _blind(plant, [task.action(r) for r in np.asarray(res["decision"])])
        rows.append(
            {
                "cost": float(res["cost"]),
                "margin": float(res["margin"]),
                "feasible": bool(res["feasible"]) and float(res["margin"]) >= 0,
                "inside_end": bool(inside[-1]),
                "inside_any": bool(inside.any()),
                "final_distance": float(np.linalg.norm(wrist[-1] - geo.target)),
                "wall_s": wall,
                "wind_error": float(np.linalg.norm(wind - plant.wind(plant.data.time))),
                "plant_inside_end": blind[0],
                "plant_min_clearance": blind[1],
            }
        )
    return rows


def pick(rows: list[dict]) -> dict:
    ok = [r for r in rows if r["feasible"]]
    return min(ok, key=lambda r: r["cost"]) if ok else max(rows, key=lambda r: r["margin"])


def executed(out: str, method: str) -> int:
    """Per-episode wrist distances of a run's records (see the module doc)."""
    from pathlib import Path

    import mujoco

    from ebmbd.envs import uvms

    model = uvms.load_model()
    data = mujoco.MjData(model)
    geo = uvms_task.task_geometry(model)
    paths = sorted(Path(out, "records").glob(f"{method}__seed*.json"))
    for path in paths:
        r = json.loads(path.read_text())
        dist = []
        for q in r["qpos"]:
            data.qpos[:] = q
            mujoco.mj_forward(model, data)
            sens = data.sensordata[None, None].astype(np.float32)
            wrist = np.asarray(uvms_task.sensor(sens, geo, "wrist_pos"))[0, 0]
            dist.append(float(np.linalg.norm(wrist - geo.target)))
        clear = [float(c) for c in r["clearance"]]
        hit = ""
        if min(clear) < 0:
            k = next(i for i, c in enumerate(clear) if c < 0)
            before = [t for t in r["ticks"] if t["t"] <= k and t["status"] != "follow"]
            last = f"{before[-1]['status']} at t = {before[-1]['t']}" if before else "none"
            hit = f"; first collision at step {k} (last replan: {last})"
        statuses = [t["status"] for t in r["ticks"] if t["status"] not in ("follow", "hold")]
        counts = " ".join(f"{k} {statuses.count(k)}" for k in dict.fromkeys(statuses))
        cands = " ".join(f"{c[0]:.0f}{'' if c[2] else '!'}" for c in r.get("first_candidates", []))
        print(
            f"seed {r['seed']:3d}: wrist-target min {min(dist):.3f} m at step {int(np.argmin(dist))}, "
            f"final {dist[-1]:.3f} m; reached {r['reached']:d} collided {r['collided']:d} "
            f"min clearance {r['min_clearance']:+.4f}; first J [{cands}] pick {r.get('first_pick', 0)}; "
            f"replans: {counts}{hit}"
        )
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--restarts", type=int, default=8)
    ap.add_argument("--json", help="write every candidate here")
    ap.add_argument("--records", help="a reproduce mpc --task uvms run directory (see the module doc)")
    ap.add_argument("--method", default="eb-mbd", help="with --records: the method's records")
    args, rest = ap.parse_known_args(argv)
    if args.records:
        return executed(args.records, args.method)
    p = argparse.ArgumentParser()
    exp.add_arguments(p)
    rargs = p.parse_args(["--out", "unused", *rest])
    cfg = exp.settings(rargs)
    seeds = range(rargs.first_seed, rargs.first_seed + rargs.seeds)
    table = {}
    for s in seeds:
        rows = candidates(cfg, s, args.restarts)
        table[s] = rows
        for i, r in enumerate(rows):
            print(
                f"seed {s} key {i}: J {r['cost']:9.2f}  margin {r['margin']:+.4f}  "
                f"feasible {r['feasible']:d}  "
                f"inside(x_H) {r['inside_end']:d}  inside(any) {r['inside_any']:d}  "
                f"|wrist-target| {r['final_distance']:.3f} m  |ŵ - w| {r['wind_error']:.3f} m/s  "
                f"plant, blind: inside(x_H) {r['plant_inside_end']:d} min g {r['plant_min_clearance']:+.3f}  "
                f"{r['wall_s']:.1f} s (shared)",
                flush=True,
            )
    all_rows = [r for rows in table.values() for r in rows]
    print(f"single solves: {sum(r['inside_end'] for r in all_rows)}/{len(all_rows)} end inside")
    k = 1
    while k <= args.restarts:
        hits = sum(pick(rows[:k])["inside_end"] for rows in table.values())
        blind = sum(pick(rows[:k])["plant_inside_end"] for rows in table.values())
        print(
            f"lowest-cost feasible of the first {k}: {hits}/{len(table)} seeds end inside "
            f"(executed blind on the plant: {blind}/{len(table)})"
        )
        k *= 2
    ins = [r["cost"] for r in all_rows if r["inside_end"]]
    outs = [r["cost"] for r in all_rows if not r["inside_end"]]
    if ins and outs:
        print(f"median J: inside {np.median(ins):.2f}, outside {np.median(outs):.2f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({str(s): rows for s, rows in table.items()}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
