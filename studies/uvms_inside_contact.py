"""MuJoCo's distances against the analytic UVMS clearance inside contact, per entry and cutoff.

First the forearm's capsule at random poses across one wall (``--poses``): MuJoCo's value for
the box and for its mesh twin (``add_convex_twin``) against the analytic segment-box distance.
Then random decisions (N(0, 1) per entry, as the first diffusion step draws them) are rolled
out once; on every state the four entries of g (hull vs the box's shell, each arm capsule vs
the nine walls) are computed three ways: the analytic ``task.clearance``, the generic
problem's distance sensors (on the mesh twins, cutoff ``model.stat.extent``), and
``mujoco.mj_geomDistance`` on the boxes themselves with several ``distmax`` values. Printed
per entry: how many states are inside contact by the analytic g, how many of them MuJoCo
reads as clear (g >= 0: a wrong sign), and the median |difference| inside.

    python studies/uvms_inside_contact.py --rollouts 48 --horizon 100
"""

from __future__ import annotations

import argparse

import jax.numpy as jnp
import mujoco
import numpy as np

from ebmbd.envs import uvms
from ebmbd.envs.uvms import generic, task


def entry_geoms(model: mujoco.MjModel, twins: bool) -> list[list[tuple[int, int]]]:
    """The geom-id pairs of each constraint entry of ``generic.CLEARANCE``: the mesh twins of the
    boxes (``twins``, what the generic problem measures) or the boxes themselves."""

    def gid(name):
        return mujoco.mj_name2id(
            model, mujoco.mjtObj.mjOBJ_GEOM, name if twins else name.removesuffix("_convex")
        )

    out = []
    for a, b in generic.CLEARANCE:
        bs = b if isinstance(b, list) else [b]
        out.append([(gid(a), gid(x)) for x in bs])
    return out


def capsule_through_wall(n: int, seed: int) -> None:
    """The forearm's capsule at random poses across ``wall_back`` (1 cm thick): MuJoCo's
    capsule-box function and the box's mesh twin against the analytic segment-box distance."""
    from ebmbd.envs.mujoco_problem import add_convex_twin
    from ebmbd.envs.uvms import geometry

    base = uvms.load_model()
    r, hl = (float(v) for v in base.geom("forearm").size[:2])
    half = base.geom("wall_back").size.copy()
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(name="wall", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(half))
    add_convex_twin(spec, "wall")
    body = spec.worldbody.add_body(name="c", mocap=True)
    body.add_geom(name="cap", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[r, hl, 0], contype=0, conaffinity=0)
    m = spec.compile()
    d = mujoco.MjData(m)
    ids = [m.geom(x).id for x in ("cap", "wall", "wall_convex")]
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(n):
        p = rng.uniform(-(half + hl + r), half + hl + r)
        q = rng.normal(size=4)
        d.mocap_pos[0], d.mocap_quat[0] = p, q / np.linalg.norm(q)
        mujoco.mj_kinematics(m, d)
        ax = d.geom_xmat[ids[0]].reshape(3, 3)[:, 2]
        an = float(
            geometry.segment_box_distance(jnp.array(p - hl * ax), jnp.array(p + hl * ax), jnp.array(half))
        )
        rows.append([an - r] + [mujoco.mj_geomDistance(m, d, ids[0], j, 1.0, None) for j in ids[1:]])
    a = np.array(rows)
    ins = a[:, 0] < 0
    print(
        f"capsule (r {r} m, half length {hl} m) across a wall of half sizes {half}: "
        f"{n} poses, {ins.sum()} inside"
    )
    for k, label in ((1, "box (capsule-box function)"), (2, "mesh twin (GJK/EPA)")):
        e = a[ins, k] - a[ins, 0]
        print(
            f"  {label}: reads clear {int((a[ins, k] >= 0).sum())}, above the analytic value by > 0.1 mm "
            f"{int((e > 1e-4).sum())}, max |diff| inside {1000 * np.abs(e).max():.3f} mm, "
            f"max |diff| outside {1000 * np.abs(a[~ins, k] - a[~ins, 0]).max():.2e} mm"
        )


def hull_against_shell(n: int, seed: int) -> None:
    """The hull box at random poses around the shell box: MuJoCo's box-box value against the
    analytic ``box_box_distance`` (the hull's edges and the shell's corners: a lower bound of the
    true depth inside contact)."""
    from ebmbd.envs.uvms import geometry

    base = uvms.load_model()
    hh, sh = base.geom("hull").size.copy(), base.geom("shell").size.copy()
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(name="shell", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(sh))
    body = spec.worldbody.add_body(name="h", mocap=True)
    body.add_geom(name="hull", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(hh))
    m = spec.compile()
    d = mujoco.MjData(m)
    hull, shell = m.geom("hull").id, m.geom("shell").id
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(n):
        p = rng.uniform(-0.7, 0.7, 3)
        q = rng.normal(size=4)
        d.mocap_pos[0], d.mocap_quat[0] = p, q / np.linalg.norm(q)
        mujoco.mj_kinematics(m, d)
        rot = d.geom_xmat[hull].reshape(3, 3)
        c = [jnp.array(v) for v in p]
        r = [[jnp.array(rot[i, j]) for j in range(3)] for i in range(3)]
        an = float(geometry.box_box_distance_soa(c, r, hh, np.zeros(3), sh))
        rows.append((an, mujoco.mj_geomDistance(m, d, hull, shell, 2.0, None)))
    a = np.array(rows)
    ins, out = a[:, 0] < 0, a[:, 0] > 1e-4
    e = a[ins, 1] - a[ins, 0]
    clear, shallower = int((a[ins, 1] >= 0).sum()), int((e > 1e-4).sum())
    outside = 1000 * np.abs(a[out, 1] - a[out, 0]).max()
    print(
        f"hull box around the shell box: {n} poses, {ins.sum()} inside; MuJoCo reads clear {clear}, "
        f"shallower than the analytic value by > 0.1 mm {shallower}, deeper by up to "
        f"{-1000 * e.min():.1f} mm; max |diff| outside {outside:.2e} mm"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rollouts", type=int, default=48, help="0: the capsule-wall sweep only")
    ap.add_argument("--horizon", type=int, default=100)
    ap.add_argument(
        "--distmax", default="0.01,0.05,0.2,1.0", help="comma-separated mj_geomDistance distmax (m)"
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--poses", type=int, default=3000, help="capsule poses across the wall")
    args = ap.parse_args()
    capsule_through_wall(args.poses, args.seed)
    hull_against_shell(args.poses, args.seed)
    if args.rollouts <= 0:
        return
    h = args.horizon
    hand = uvms.problem(horizon=h)
    mj = uvms.problem(horizon=h, clearance="mujoco")
    y = jnp.asarray(np.random.default_rng(args.seed).normal(size=(args.rollouts, h, 11)), jnp.float32)
    g_an = np.asarray(task.clearance(hand.backend.sensordata(hand.actions(y)), hand.geometry))
    g_sensor = np.asarray(mj.constraints_of(mj.backend.sensordata(mj.actions(y))))
    qpos = np.stack([np.asarray(mj.outputs(y[i])["states"]) for i in range(args.rollouts)])
    model = mj.model
    data = mujoco.MjData(model)
    boxes = entry_geoms(model, twins=False)
    dmax = [float(v) for v in args.distmax.split(",")]
    g_mj = np.empty((len(dmax), *g_an.shape))
    for r in range(qpos.shape[0]):
        for t in range(qpos.shape[1]):
            data.qpos[:] = qpos[r, t]
            mujoco.mj_kinematics(model, data)
            for k, entry in enumerate(boxes):
                for m, dm in enumerate(dmax):
                    g_mj[m, r, t, k] = min(
                        mujoco.mj_geomDistance(model, data, i, j, dm, None) for i, j in entry
                    )
    inside = g_an < 0
    print(f"{args.rollouts} rollouts x {h + 1} states; sensor cutoff {model.sensor_cutoff.max():.3f} m")
    print("entry | states inside (analytic g < 0) | source | read clear (g >= 0) | median |diff| inside (mm)")
    for k, name in enumerate(task.CONSTRAINT_NAMES):
        n = int(inside[..., k].sum())
        srcs = [("sensor (mesh twins)", g_sensor)]
        srcs += [(f"boxes, mj_geomDistance distmax {dm:g}", g_mj[m]) for m, dm in enumerate(dmax)]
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
    for label, g in [("sensor", g_sensor)] + [
        (f"boxes, distmax {dm:g}", g_mj[m]) for m, dm in enumerate(dmax)
    ]:
        same = np.mean((g.min(axis=(1, 2)) >= 0) == feas_an)
        print(f"rollout feasibility agrees with the analytic one ({label}): {100 * same:.0f} %")


if __name__ == "__main__":
    main()
