"""MuJoCo's distances against the analytic UVMS clearance inside contact, per entry and cutoff.

Random decisions (N(0, 1) per entry, as the first diffusion step draws them) are rolled out
once; on every state the four entries of g (hull vs the box's shell, each arm capsule vs the
nine walls) are computed three ways: the analytic ``task.clearance``, the generic problem's
distance sensors (cutoff ``model.stat.extent``), and ``mujoco.mj_geomDistance`` on the
state's qpos with several ``distmax`` values. Printed per entry: how many states are inside
contact by the analytic g, how many of them MuJoCo reads as clear (g >= 0: a wrong sign),
and the median |difference| inside.

    python studies/uvms_inside_contact.py --rollouts 48 --horizon 100
"""

from __future__ import annotations

import argparse

import jax.numpy as jnp
import mujoco
import numpy as np

from ebmbd.envs import uvms
from ebmbd.envs.uvms import generic, task


def entry_geoms(model: mujoco.MjModel) -> list[list[tuple[int, int]]]:
    """The geom-id pairs of each constraint entry of ``generic.CLEARANCE``."""

    def gid(name):
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)

    out = []
    for a, b in generic.CLEARANCE:
        bs = b if isinstance(b, list) else [b]
        out.append([(gid(a), gid(x)) for x in bs])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rollouts", type=int, default=48)
    ap.add_argument("--horizon", type=int, default=100)
    ap.add_argument("--distmax", default="0.01,0.05,0.2,1.0", help="comma-separated mj_geomDistance distmax (m)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    h = args.horizon
    hand = uvms.problem(horizon=h)
    mj = uvms.problem(horizon=h, clearance="mujoco")
    y = jnp.asarray(np.random.default_rng(args.seed).normal(size=(args.rollouts, h, 11)), jnp.float32)
    g_an = np.asarray(task.clearance(hand.backend.sensordata(hand.actions(y)), hand.geometry))
    g_sensor = np.asarray(mj.constraints_of(mj.backend.sensordata(mj.actions(y))))
    qpos = np.stack([np.asarray(mj.outputs(y[i])["states"]) for i in range(args.rollouts)])
    model = mj.model
    data = mujoco.MjData(model)
    pairs = entry_geoms(model)
    dmax = [float(v) for v in args.distmax.split(",")]
    g_mj = np.empty((len(dmax), *g_an.shape))
    for r in range(qpos.shape[0]):
        for t in range(qpos.shape[1]):
            data.qpos[:] = qpos[r, t]
            mujoco.mj_kinematics(model, data)
            mujoco.mj_collision(model, data)  # not needed by mj_geomDistance; keeps data consistent
            for k, entry in enumerate(pairs):
                for m, dm in enumerate(dmax):
                    g_mj[m, r, t, k] = min(mujoco.mj_geomDistance(model, data, i, j, dm, None) for i, j in entry)
    inside = g_an < 0
    print(f"{args.rollouts} rollouts x {h + 1} states; sensor cutoff {model.sensor_cutoff.max():.3f} m")
    print("entry | states inside (analytic g < 0) | source | read clear (g >= 0) | median |diff| inside (mm)")
    for k, name in enumerate(task.CONSTRAINT_NAMES):
        n = int(inside[..., k].sum())
        srcs = [("sensor", g_sensor)] + [(f"mj_geomDistance distmax {dm:g}", g_mj[m]) for m, dm in enumerate(dmax)]
        for label, g in srcs:
            if n == 0:
                print(f"{name} | 0 | {label} | - | -")
                continue
            sel = inside[..., k]
            clear = int((g[..., k][sel] >= 0).sum())
            diff = 1000 * np.median(np.abs(g[..., k][sel] - g_an[..., k][sel]))
            print(f"{name} | {n} | {label} | {clear} | {diff:.2f}")
    out = (g_an > 1e-4) & (g_sensor > 1e-4)
    print(f"outside contact: max |sensor - analytic| {np.abs(g_sensor[out] - g_an[out]).max():.2e} m")
    feas_an = g_an.min(axis=(1, 2)) >= 0
    for label, g in [("sensor", g_sensor)] + [(f"distmax {dm:g}", g_mj[m]) for m, dm in enumerate(dmax)]:
        same = np.mean((g.min(axis=(1, 2)) >= 0) == feas_an)
        print(f"rollout feasibility agrees with the analytic one ({label}): {100 * same:.0f} %")


if __name__ == "__main__":
    main()
