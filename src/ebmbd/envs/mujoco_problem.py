"""``MujocoProblem``: any MuJoCo model as a constrained trajectory problem.

The user hands over an MJCF model, a horizon H, a stage cost and a terminal
cost on named sensor readings, and the pairs of geoms or bodies that must not
touch. The constraint entries g_k are computed by MuJoCo itself:

* **Clearance.** Each clearance entry is one constraint entry: MuJoCo's signed
  distance between two geoms (or between all geoms of two bodies), minimised
  over the states. It is measured by ``<distance>`` sensors
  (``mjSENS_GEOMDIST``, MuJoCo's ``mj_geomDistance``, its own collision
  functions) that this class adds to a copy of the model through
  ``mujoco.MjSpec``, one sensor per pair; so the native rollout returns the
  distances with the other sensor readings and no SDF is written by hand. A
  side of an entry may also be a list of names: the entry is then the minimum
  over every pair.
* **Cutoff.** A distance sensor reports the distance clipped to [-cutoff, cutoff]:
  beyond the cutoff MuJoCo stops measuring, and a penetration deeper than the
  cutoff also reads -cutoff. The default cutoff is ``model.stat.extent``
  (the size of the whole model), so distances are in practice never capped;
  a smaller one is cheaper (MuJoCo skips pairs whose bounding spheres are
  farther apart than the cutoff) and is harmless as long as it exceeds the
  barrier's largest relaxation c_max (the barrier then cannot tell how deep a
  sample goes past -cutoff).
* **Geom types.** MuJoCo measures every pair of sphere, capsule, ellipsoid,
  cylinder, box and mesh geoms, and any of these against a plane. It cannot
  measure a plane against a plane (no collision function: the sensor would
  return the cutoff), height fields (``hfield``) or SDF geoms; naming one is a
  ``ValueError``. Penetration values (g < 0) are MuJoCo's penetration depth
  for the pair; for a capsule whose axis lies deep inside a thin box MuJoCo's
  capsule-box function can report a positive value (measured on the UVMS
  model: a 0.02 m capsule through a 0.02 m wall). Motion is continuous, so a
  trajectory entering a wall passes through the shallow region, where the
  value is correct, unless one step jumps through the wall.
* **Limits.** ``joint_limits=True`` adds one entry per limited hinge or slide
  joint, min(q - lo, hi - q) in rad or m; ``velocity_limits`` (a number for
  every hinge/slide joint, or ``{joint name: limit}``) adds one entry per
  joint, limit - |q̇|. Both are read from ``jointpos`` / ``jointvel`` sensors
  added the same way.
* **Extra constraints.** ``constraint(s) -> scalar or (K,)``, a JAX function of
  the sensor readings at one state, adds K entries (feasible where >= 0).

Decisions y, shape (H, nu), map to controls by ``ctrl_map``. The default,
``"clip"``, sends a unit-variance decision across the actuator's ctrlrange:
u = mid + half_range · clip(y, -1, 1), with mid and half_range the centre and
half width of ``actuator_ctrlrange``; ``"tanh"`` uses tanh(y) instead of the
clip. An actuator without a ctrlrange gets u = y. A callable
``ctrl_map(y (..., H, nu)) -> u`` replaces the map; whatever it returns is
clipped to the ctrlrange, so ``res.actions`` always lies inside it.

Sensor readings arrive in ``s`` by name: ``s["name"]`` has shape (dim,), or ()
for a scalar sensor. Sensors without a name are not passed. To add a sensor
without editing the file, load it as a spec and pass the spec::

    spec = mujoco.MjSpec.from_file("robot.xml")
    spec.add_sensor(name="tip", type=mujoco.mjtSensor.mjSENS_FRAMEPOS,
                    objtype=mujoco.mjtObj.mjOBJ_SITE, objname="fingertip")
    problem = MujocoProblem(spec, ...)

The cost is J = Σ_{t<H} stage_cost(s(x_t), u_t) + terminal_cost(s(x_H)). With
``frame_skip`` = F each control is held for F physics steps; x_t is the state
after t·F steps, and clearance and limit entries are minimised over every
physics step, not only over x_0..x_H.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from ebmbd.backends import backend_class, make_backend
from ebmbd.problems import Evaluation

_INTERNAL = "_ebmbd_"  # prefix of the sensors this class adds
_UNMEASURABLE = {mujoco.mjtGeom.mjGEOM_HFIELD: "height field", mujoco.mjtGeom.mjGEOM_SDF: "SDF"}
_QPOS_SIZE = {
    mujoco.mjtJoint.mjJNT_FREE: 7,
    mujoco.mjtJoint.mjJNT_BALL: 4,
    mujoco.mjtJoint.mjJNT_SLIDE: 1,
    mujoco.mjtJoint.mjJNT_HINGE: 1,
}
_QVEL_SIZE = {
    mujoco.mjtJoint.mjJNT_FREE: 6,
    mujoco.mjtJoint.mjJNT_BALL: 3,
    mujoco.mjtJoint.mjJNT_SLIDE: 1,
    mujoco.mjtJoint.mjJNT_HINGE: 1,
}
_ONE_DOF = (mujoco.mjtJoint.mjJNT_SLIDE, mujoco.mjtJoint.mjJNT_HINGE)


class _Sensors(dict):
    """The readings passed to the costs; a missing name raises a KeyError listing the sensors."""

    def __missing__(self, name):
        have = ", ".join(sorted(self)) or "none"
        raise KeyError(
            f"unknown sensor {name!r}; the model's named sensors are: {have}. Add one to the MJCF "
            "or through mujoco.MjSpec (see ebmbd.envs.mujoco_problem)"
        )


jax.tree_util.register_pytree_with_keys(
    _Sensors,
    lambda d: (tuple((jax.tree_util.DictKey(k), d[k]) for k in sorted(d)), tuple(sorted(d))),
    lambda keys, values: _Sensors(zip(keys, values, strict=True)),
)


def _positive_int(name: str, v) -> int:
    if isinstance(v, bool) or not isinstance(v, int | np.integer) or v <= 0:
        raise ValueError(f"{name} must be a positive integer, got {v!r}")
    return int(v)


def _load_spec(model):
    """(spec or None, compiled model or None) from an MjModel, an MjSpec or a path."""
    if isinstance(model, mujoco.MjModel):
        return None, model
    if isinstance(model, mujoco.MjSpec):
        return model.copy(), None
    if isinstance(model, str | os.PathLike):
        path = Path(model)
        if not path.is_file():
            raise FileNotFoundError(f"model: no MJCF file at {str(path)!r}")
        return mujoco.MjSpec.from_file(str(path)), None
    raise TypeError(
        "model must be a mujoco.MjModel, a mujoco.MjSpec or a path to an MJCF file, "
        f"got {type(model).__name__}"
    )


class _Names:
    """Name look-ups on a spec (before compiling) or on a compiled model."""

    def __init__(self, spec, model):
        self.spec, self.model = spec, model
        if spec is not None:
            self.geom_body = {g.name: g.parent.name for g in spec.geoms if g.name}
            self.geom_type = {g.name: g.type for g in spec.geoms if g.name}
            self.bodies = {b.name for b in spec.bodies if b.name}
            self.body_geom_types = {b.name: [g.type for g in b.geoms] for b in spec.bodies if b.name}
            self.joints = {j.name: j.type for j in spec.joints if j.name}
            self.nu = len(spec.actuators)
            self.nq = sum(_QPOS_SIZE[j.type] for j in spec.joints)
            self.nv = sum(_QVEL_SIZE[j.type] for j in spec.joints)
        else:
            m = model
            self.geom_body = {m.geom(i).name: m.body(m.geom_bodyid[i]).name for i in range(m.ngeom)}
            self.geom_type = {m.geom(i).name: mujoco.mjtGeom(m.geom_type[i]) for i in range(m.ngeom)}
            self.bodies = {m.body(i).name for i in range(m.nbody)}
            self.body_geom_types = {
                m.body(b).name: [
                    mujoco.mjtGeom(m.geom_type[g]) for g in range(m.ngeom) if m.geom_bodyid[g] == b
                ]
                for b in range(m.nbody)
            }
            self.joints = {m.joint(i).name: mujoco.mjtJoint(m.jnt_type[i]) for i in range(m.njnt)}
            self.nu, self.nq, self.nv = m.nu, m.nq, m.nv
        self.geom_body.pop("", None)
        self.geom_type.pop("", None)
        self.bodies.discard("")

    def resolve(self, name) -> tuple[str, str]:
        """("geom" | "body", name); a name is a geom if a geom has it, "body:NAME" forces the body."""
        if not isinstance(name, str) or not name:
            raise TypeError(f"clearance names must be non-empty strings, got {name!r}")
        if name.startswith("body:"):
            kind, nm = "body", name[5:]
        elif name.startswith("geom:"):
            kind, nm = "geom", name[5:]
        elif name in self.geom_body:
            kind, nm = "geom", name
        else:
            kind, nm = "body", name
        if kind == "geom" and nm not in self.geom_body:
            raise ValueError(
                f"clearance: unknown geom {nm!r}; the model's named geoms are: {self._list('geom')}"
            )
        if kind == "body" and nm not in self.bodies:
            raise ValueError(
                f"clearance: {nm!r} is neither a geom nor a body of the model; "
                f"geoms: {self._list('geom')}; bodies: {self._list('body')}"
            )
        types = [self.geom_type[nm]] if kind == "geom" else self.body_geom_types[nm]
        if kind == "body" and not types:
            raise ValueError(
                f"clearance: body {nm!r} has no geoms of its own to measure; name its child bodies"
            )
        for t in types:
            if t in _UNMEASURABLE:
                raise ValueError(
                    f"clearance: {kind} {nm!r} has a {_UNMEASURABLE[t]} geom, which MuJoCo's distance "
                    "functions cannot measure; use a primitive or mesh geom, or pass constraint=..."
                )
        return kind, nm

    def body_of(self, kind: str, name: str) -> str:
        return self.geom_body[name] if kind == "geom" else name

    def types_of(self, kind: str, name: str) -> list:
        return [self.geom_type[name]] if kind == "geom" else self.body_geom_types[name]

    def _list(self, what: str) -> str:
        names = sorted(self.geom_body) if what == "geom" else sorted(self.bodies)
        return ", ".join(names[:40]) + (" ..." if len(names) > 40 else "") if names else "none"


def _side(v) -> list:
    return list(v) if isinstance(v, list | tuple) else [v]


def _parse_clearance(clearance, names: _Names) -> list[list[tuple]]:
    """Each entry as a list of ((kind, name), (kind, name)) pairs, checked."""
    if clearance is None:
        return []
    if not isinstance(clearance, Sequence) or isinstance(clearance, str):
        raise TypeError(f"clearance must be a list of (name, name) pairs, got {clearance!r}")
    entries = []
    for entry in clearance:
        if not isinstance(entry, Sequence) or isinstance(entry, str) or len(entry) != 2:
            raise ValueError(f"clearance entries must be (name, name) pairs, got {entry!r}")
        left = [names.resolve(n) for n in _side(entry[0])]
        right = [names.resolve(n) for n in _side(entry[1])]
        if not left or not right:
            raise ValueError(f"clearance entry {entry!r} has an empty side")
        pairs = []
        for a in left:
            for b in right:
                ba, bb = names.body_of(*a), names.body_of(*b)
                if ba == bb:
                    raise ValueError(
                        f"clearance pair ({a[1]!r}, {b[1]!r}) lies on one body ({ba!r}); "
                        "MuJoCo measures distances between different bodies only"
                    )
                ta, tb = names.types_of(*a), names.types_of(*b)
                if any(x == mujoco.mjtGeom.mjGEOM_PLANE for x in ta) and any(
                    x == mujoco.mjtGeom.mjGEOM_PLANE for x in tb
                ):
                    raise ValueError(
                        f"clearance pair ({a[1]!r}, {b[1]!r}) puts a plane against a plane, which MuJoCo "
                        "cannot measure; use a box for one of them"
                    )
                pairs.append((a, b))
        entries.append(pairs)
    return entries


def _add_sensor(spec, name: str, stype, objtype, objname: str, reftype=None, refname=None, cutoff=None):
    s = spec.add_sensor()
    s.name, s.type, s.objtype, s.objname = name, stype, objtype, objname
    if reftype is not None:
        s.reftype, s.refname = reftype, refname
    if cutoff is not None:
        s.cutoff = float(cutoff)


_OBJ = {"geom": mujoco.mjtObj.mjOBJ_GEOM, "body": mujoco.mjtObj.mjOBJ_BODY}


class MujocoProblem:
    """A MuJoCo model as a constrained trajectory problem (see the module docstring).

    Implements the solver's problem protocol: ``decision_shape`` (H, nu),
    ``evaluate(decisions (N, H, nu)) -> Evaluation(cost (N,), constraints (N, K))``
    and ``outputs(decision)`` with ``actions`` (H, nu) ctrl, ``states`` (H+1, nq)
    qpos, ``qvel`` (H+1, nv), ``constraints`` (H+1, K) per control step, and what
    ``extras`` adds.

    Args:
        model: a ``mujoco.MjModel``, a ``mujoco.MjSpec`` (copied, never changed) or a path to
            an MJCF file. Clearance and limit entries add sensors, which needs the spec or the
            file: a compiled ``MjModel`` can be used without them.
        horizon: H, number of control steps.
        stage_cost: ``(s, u) -> scalar``; ``s`` the sensor readings at x_t by name, ``u`` (nu,)
            the applied ctrl. JAX-traceable.
        terminal_cost: ``s -> scalar`` at x_H.
        clearance: list of entries (a, b): geom or body names (or lists of them); each entry is
            one constraint entry, the smallest signed distance over its pairs and the states.
            A name is a geom if a geom has it, else a body; ``"body:NAME"`` forces the body.
        qpos0, qvel0: x_0; default the model's keyframe 0 if it has one, else ``model.qpos0``
            and zero velocity.
        frame_skip: physics steps per control step.
        backend: ``"mujoco"`` (native ``mujoco.rollout`` on the CPU) or ``"mjx"`` (GPU; MJX
            has no distance sensor, so clearance there needs ``constraint``).
        cutoff: distance sensor cutoff in m; default ``model.stat.extent``.
        joint_limits: add one entry per limited hinge/slide joint.
        velocity_limits: None, one number for every hinge/slide joint, or ``{joint: limit}``.
        constraint: ``s -> scalar or (K,)``, further entries computed in JAX.
        ctrl_map: ``"clip"`` (default), ``"tanh"`` or ``y (..., H, nu) -> u``.
        constraint_scale: every entry g_k is multiplied by it (e.g. 100: distances in cm).
            Feasibility does not change; the barrier's relaxation c_s is in these units, so it
            sets how deep a sample may penetrate and stay alive (``EmergingBarrier.c_max``).
        extras: ``(s (dict of (H+1, dim)), qpos (H+1, nq), u (H, nu)) -> dict`` added to the
            result's extras. A ``"success"`` entry (the task's goal test) is and-ed with
            g >= 0 at every control step, so ``res.success`` means reached without collision.
        backend_options: passed to the backend, e.g. ``{"nthread": 2}``.
        name: label used in reports.
    """

    def __init__(
        self,
        model,
        horizon: int,
        stage_cost: Callable,
        terminal_cost: Callable,
        clearance=(),
        qpos0=None,
        qvel0=None,
        frame_skip: int = 1,
        backend: str = "mujoco",
        *,
        cutoff: float | None = None,
        joint_limits: bool = False,
        velocity_limits=None,
        constraint: Callable | None = None,
        ctrl_map="clip",
        constraint_scale: float = 1.0,
        extras: Callable | None = None,
        backend_options: dict | None = None,
        name: str = "mujoco",
        info: dict | None = None,
    ):
        # -- arguments that need no model ---------------------------------------------------
        self.horizon = _positive_int("horizon", horizon)
        self.frame_skip = _positive_int("frame_skip", frame_skip)
        backend_class(backend)  # unknown backend: a clear ValueError
        for nm, fn in (("stage_cost", stage_cost), ("terminal_cost", terminal_cost)):
            if not callable(fn):
                raise TypeError(f"{nm} must be callable, got {type(fn).__name__}")
        for nm, fn in (("constraint", constraint), ("extras", extras)):
            if fn is not None and not callable(fn):
                raise TypeError(f"{nm} must be callable or None, got {type(fn).__name__}")
        if not (callable(ctrl_map) or ctrl_map in ("clip", "tanh")):
            raise ValueError(f"ctrl_map must be 'clip', 'tanh' or a callable y -> u, got {ctrl_map!r}")
        if not (np.isfinite(constraint_scale) and constraint_scale > 0):
            raise ValueError(f"constraint_scale must be a positive number, got {constraint_scale!r}")
        self.constraint_scale = float(constraint_scale)
        if cutoff is not None and not (np.isfinite(cutoff) and cutoff > 0):
            raise ValueError(f"cutoff must be a positive distance in m, got {cutoff!r}")

        # -- checks on the model's names, before MuJoCo compiles anything -------------------
        spec, compiled = _load_spec(model)
        names = _Names(spec, compiled)
        if names.nu == 0:
            raise ValueError("model has no actuators: add <actuator> elements so there is a ctrl to plan")
        entries = _parse_clearance(clearance, names)
        if qpos0 is not None:
            qpos0 = np.asarray(qpos0, dtype=np.float64)
            if qpos0.shape != (names.nq,):
                raise ValueError(f"qpos0 must have shape ({names.nq},) (the model's nq), got {qpos0.shape}")
        if qvel0 is not None:
            qvel0 = np.asarray(qvel0, dtype=np.float64)
            if qvel0.shape != (names.nv,):
                raise ValueError(f"qvel0 must have shape ({names.nv},) (the model's nv), got {qvel0.shape}")
        one_dof = [j for j, t in names.joints.items() if t in _ONE_DOF]
        vel = self._velocity_limits(velocity_limits, names, one_dof)
        needs_sensors = bool(entries) or joint_limits or bool(vel)
        if needs_sensors and spec is None:
            raise ValueError(
                "clearance and limit entries add sensors, which a compiled mujoco.MjModel cannot take: "
                "pass the MJCF path or a mujoco.MjSpec as model"
            )
        if entries and backend == "mjx":
            raise ValueError(
                "backend='mjx' cannot compute clearance: mujoco-mjx has no distance sensor; "
                "use backend='mujoco', or give the distances as constraint=..."
            )

        # -- sensors for the constraint entries, then compile ---------------------------------
        if spec is not None:
            taken = {s.name for s in spec.sensors}
            if any(n.startswith(_INTERNAL) for n in taken):
                raise ValueError(f"the model already has sensors named {_INTERNAL}*; rename them")
            if cutoff is None:
                cutoff = float(spec.compile().stat.extent) if entries else None
            for k, pairs in enumerate(entries):
                for j, (a, b) in enumerate(pairs):
                    _add_sensor(
                        spec,
                        f"{_INTERNAL}clearance_{k}_{j}",
                        mujoco.mjtSensor.mjSENS_GEOMDIST,
                        _OBJ[a[0]],
                        a[1],
                        _OBJ[b[0]],
                        b[1],
                        cutoff,
                    )
            limit_joints = one_dof if joint_limits else []
            for j in limit_joints:
                _add_sensor(
                    spec,
                    f"{_INTERNAL}qpos_{j}",
                    mujoco.mjtSensor.mjSENS_JOINTPOS,
                    mujoco.mjtObj.mjOBJ_JOINT,
                    j,
                )
            for j in vel:
                _add_sensor(
                    spec,
                    f"{_INTERNAL}qvel_{j}",
                    mujoco.mjtSensor.mjSENS_JOINTVEL,
                    mujoco.mjtObj.mjOBJ_JOINT,
                    j,
                )
            compiled = spec.compile()
        m = compiled
        self.model, self.spec = m, spec
        self.cutoff = cutoff

        # -- layout of sensordata -----------------------------------------------------------
        self.slices = {}
        for i in range(m.nsensor):
            sn = m.sensor(i)
            if sn.name:
                self.slices[sn.name] = (int(sn.adr[0]), int(sn.dim[0]))
        self.sensor_names = [n for n in self.slices if not n.startswith(_INTERNAL)]
        self._clear_cols = [
            np.array([self.slices[f"{_INTERNAL}clearance_{k}_{j}"][0] for j in range(len(pairs))])
            for k, pairs in enumerate(entries)
        ]
        self._limits = []  # (sensordata column, low, high) for g = min(q - lo, hi - q)
        if joint_limits:
            for j in one_dof:
                jid = m.joint(j).id
                if m.jnt_limited[jid]:
                    lo, hi = m.jnt_range[jid]
                    self._limits.append((self.slices[f"{_INTERNAL}qpos_{j}"][0], float(lo), float(hi)))
        self._vel = [(self.slices[f"{_INTERNAL}qvel_{j}"][0], float(v)) for j, v in vel.items()]
        self.constraint_names = (
            [self._entry_name(p) for p in entries]
            + [
                f"joint limit {m.joint(j).name}"
                for j in one_dof
                if joint_limits and m.jnt_limited[m.joint(j).id]
            ]
            + [f"velocity limit {j}" for j in vel]
        )

        # -- initial state and controls -----------------------------------------------------
        if qpos0 is None:
            qpos0 = m.key_qpos[0].copy() if m.nkey > 0 else m.qpos0.copy()
        if qvel0 is None and m.nkey > 0:
            qvel0 = m.key_qvel[0].copy()
        self.qpos0 = qpos0
        self.qvel0 = np.zeros(m.nv) if qvel0 is None else qvel0
        limited = m.actuator_ctrllimited.astype(bool)
        rng = m.actuator_ctrlrange
        self.ctrl_low = np.where(limited, rng[:, 0], -np.inf)
        self.ctrl_high = np.where(limited, rng[:, 1], np.inf)
        self._mid = np.where(limited, 0.5 * (rng[:, 0] + rng[:, 1]), 0.0)
        self._half = np.where(limited, 0.5 * (rng[:, 1] - rng[:, 0]), 1.0)
        self.ctrl_map = ctrl_map
        self.stage_cost, self.terminal_cost = stage_cost, terminal_cost
        self.constraint, self.extras_fn = constraint, extras
        self.name = name
        self.info = {"model": m, "timestep": float(m.opt.timestep) * self.frame_skip, "qpos0": self.qpos0}
        self.info.update(info or {})
        self._num_user = self._check_functions()
        self.backend_name = backend
        self.backend = make_backend(backend, m, self.qpos0, qvel0=self.qvel0, **(backend_options or {}))

    # -- construction helpers ---------------------------------------------------------------
    @staticmethod
    def _velocity_limits(velocity_limits, names: _Names, one_dof: list) -> dict:
        if velocity_limits is None:
            return {}
        if isinstance(velocity_limits, dict):
            out = {}
            for j, v in velocity_limits.items():
                if j not in names.joints:
                    raise ValueError(
                        f"velocity_limits: unknown joint {j!r}; joints: {', '.join(names.joints)}"
                    )
                if j not in one_dof:
                    raise ValueError(f"velocity_limits: joint {j!r} is not a hinge or slide joint")
                out[j] = v
        else:
            out = {j: velocity_limits for j in one_dof}
        for j, v in out.items():
            if (
                isinstance(v, bool)
                or not isinstance(v, int | float | np.number)
                or not (np.isfinite(v) and v > 0)
            ):
                raise ValueError(f"velocity_limits: the limit of {j!r} must be a positive number, got {v!r}")
        return {j: float(v) for j, v in out.items()}

    @staticmethod
    def _entry_name(pairs) -> str:
        left = sorted({a[1] for a, _ in pairs})
        right = sorted({b[1] for _, b in pairs})
        return f"clearance {'/'.join(left)} - {'/'.join(right)}"

    def _abstract_sensors(self, dtype=jnp.float32) -> _Sensors:
        return _Sensors(
            {
                n: jax.ShapeDtypeStruct(() if d == 1 else (d,), dtype)
                for n, (_, d) in self.slices.items()
                if not n.startswith(_INTERNAL)
            }
        )

    def _check_functions(self) -> int:
        """Trace the costs and ``constraint`` on abstract readings: errors surface before any solve."""
        s = self._abstract_sensors()
        u = jax.ShapeDtypeStruct((self.model.nu,), jnp.float32)
        for nm, fn, args in (
            ("stage_cost", self.stage_cost, (s, u)),
            ("terminal_cost", self.terminal_cost, (s,)),
        ):
            out = self._trace(nm, fn, *args)
            if getattr(out, "shape", None) not in ((), (1,)):
                raise ValueError(
                    f"{nm} must return a scalar, got shape {getattr(out, 'shape', type(out).__name__)}; "
                    "sum the terms, e.g. jnp.sum(...)"
                )
        num_user = 0
        if self.constraint is not None:
            out = self._trace("constraint", self.constraint, s)
            if len(getattr(out, "shape", (0, 0))) > 1:
                raise ValueError(f"constraint must return a scalar or a vector, got shape {out.shape}")
            num_user = int(np.prod(out.shape, dtype=int))
        if self.extras_fn is not None:
            h = self.horizon
            traj = _Sensors({k: jax.ShapeDtypeStruct((h + 1, *v.shape), v.dtype) for k, v in s.items()})
            qpos = jax.ShapeDtypeStruct((h + 1, self.model.nq), jnp.float32)
            ctrl = jax.ShapeDtypeStruct((h, self.model.nu), jnp.float32)
            out = self._trace("extras", self.extras_fn, traj, qpos, ctrl)
            if not isinstance(out, dict):
                raise TypeError(f"extras must return a dict of arrays, got {type(out).__name__}")
        return num_user

    @staticmethod
    def _trace(nm: str, fn, *args):
        try:
            return jax.eval_shape(fn, *args)
        except KeyError as e:
            raise ValueError(f"{nm}: {e.args[0]}") from None
        except Exception as e:
            raise TypeError(f"{nm} failed on abstract sensor readings: {e}") from e

    # -- protocol -----------------------------------------------------------------------------
    @property
    def decision_shape(self) -> tuple[int, int]:
        return (self.horizon, self.model.nu)

    @property
    def num_constraints(self) -> int:
        return len(self._clear_cols) + len(self._limits) + len(self._vel) + self._num_user

    def actions(self, decision: jnp.ndarray) -> jnp.ndarray:
        """Decisions (..., H, nu) -> ctrl (..., H, nu), always inside ctrlrange."""
        dt = decision.dtype
        if callable(self.ctrl_map):
            u = jnp.asarray(self.ctrl_map(decision), dt)
        else:
            z = jnp.clip(decision, -1.0, 1.0) if self.ctrl_map == "clip" else jnp.tanh(decision)
            u = jnp.asarray(self._mid, dt) + jnp.asarray(self._half, dt) * z
        return jnp.clip(u, jnp.asarray(self.ctrl_low, dt), jnp.asarray(self.ctrl_high, dt))

    def sensors(self, sens: jnp.ndarray) -> _Sensors:
        """The named user sensors of sensordata (..., ns): name -> (..., dim), or (...) for dim 1."""
        out = _Sensors()
        for n in self.sensor_names:
            a, d = self.slices[n]
            out[n] = sens[..., a] if d == 1 else sens[..., a : a + d]
        return out

    def constraints_of(self, sens: jnp.ndarray) -> jnp.ndarray:
        """Constraint entries per state, (..., T, K), from sensordata (..., T, ns)."""
        parts = [jnp.min(sens[..., cols], axis=-1) for cols in self._clear_cols]
        parts += [jnp.minimum(sens[..., c] - lo, hi - sens[..., c]) for c, lo, hi in self._limits]
        parts += [v - jnp.abs(sens[..., c]) for c, v in self._vel]
        if self.constraint is not None:
            fn = lambda x: jnp.atleast_1d(jnp.asarray(self.constraint(self.sensors(x))))  # noqa: E731
            flat = sens.reshape(-1, sens.shape[-1])
            user = jax.vmap(fn)(flat).astype(sens.dtype)
            parts += list(jnp.moveaxis(user.reshape(*sens.shape[:-1], -1), -1, 0))
        if not parts:
            return jnp.zeros((*sens.shape[:-1], 0), sens.dtype)
        g = jnp.stack(parts, axis=-1)
        return g if self.constraint_scale == 1.0 else g * jnp.asarray(self.constraint_scale, g.dtype)

    def _controls(self, u: jnp.ndarray) -> jnp.ndarray:
        return u if self.frame_skip == 1 else jnp.repeat(u, self.frame_skip, axis=-2)

    def cost_of(self, sens: jnp.ndarray, u: jnp.ndarray) -> jnp.ndarray:
        """J for sensordata of x_0..x_H (..., H+1, ns) and ctrl (..., H, nu) -> (...,)."""
        lead = u.shape[:-2]
        flat_s = sens.reshape(-1, *sens.shape[-2:])
        flat_u = u.reshape(-1, *u.shape[-2:])

        def one(sd, uu):
            s = self.sensors(sd)
            stage = jax.vmap(lambda st, ut: jnp.reshape(self.stage_cost(st, ut), ()))(
                jax.tree.map(lambda a: a[:-1], s), uu
            )
            final = jnp.reshape(self.terminal_cost(jax.tree.map(lambda a: a[-1], s)), ())
            return jnp.sum(stage) + final

        return jax.vmap(one)(flat_s, flat_u).astype(sens.dtype).reshape(lead)

    def evaluate(self, decisions: jnp.ndarray) -> Evaluation:
        """J (N,) and the constraint entries minimised over the trajectory (N, K)."""
        u = self.actions(decisions)
        sens = self.backend.sensordata(self._controls(u))  # (N, H F + 1, ns)
        cons = jnp.min(self.constraints_of(sens), axis=-2, initial=jnp.inf)
        cost = self.cost_of(sens[..., :: self.frame_skip, :], u)
        return Evaluation(cost, cons)

    def outputs(self, decision: jnp.ndarray) -> dict[str, jnp.ndarray]:
        """``actions`` (H, nu), ``states`` qpos (H+1, nq), ``constraints`` (H+1, K), and ``extras``."""
        u = self.actions(decision)
        sens, qpos = self.backend.rollout(self._controls(u)[None])
        f = self.frame_skip
        sens, qpos = sens[0, ::f], qpos[0, ::f]
        out = {"actions": u, "states": qpos, "constraints": self.constraints_of(sens)}
        if self.extras_fn is not None:
            extra = dict(self.extras_fn(self.sensors(sens), qpos, u))
            if "success" in extra:  # a task's success also requires g >= 0 at every state
                ok = jnp.all(out["constraints"] >= 0) if self.num_constraints else True
                extra["success"] = jnp.asarray(extra["success"], bool) & ok
            out.update(extra)
        return out


def geom_distances(model: mujoco.MjModel, qpos: np.ndarray, pairs, cutoff: float = 10.0) -> np.ndarray:
    """``mujoco.mj_geomDistance`` for geom name pairs at each configuration: (T, P) in m.

    An independent check of a result: the states ``qpos`` (T, nq) are set one by one
    (kinematics only) and every pair measured with MuJoCo's own function.
    """
    d = mujoco.MjData(model)
    ids = [(model.geom(a).id, model.geom(b).id) for a, b in pairs]
    out = np.empty((len(qpos), len(ids)))
    for t, q in enumerate(np.asarray(qpos, dtype=np.float64)):
        d.qpos[:] = q
        mujoco.mj_kinematics(model, d)
        for k, (i, j) in enumerate(ids):
            out[t, k] = mujoco.mj_geomDistance(model, d, i, j, cutoff, None)
    return out


def add_convex_twin(spec: mujoco.MjSpec, geom: str, suffix: str = "_convex") -> str:
    """Add a mesh copy of the box geom ``geom`` to ``spec`` and return its name (``geom + suffix``).

    The copy has the box's body, pose and shape, no contacts, no mass and no colour. Name it
    in ``clearance`` instead of the box: MuJoCo measures a pair with a mesh by its general
    convex collider (GJK, and EPA inside contact), whose value inside contact is the true
    penetration depth, while its dedicated capsule-box function can report a positive
    distance for a capsule whose axis lies inside a thin box (a wrong sign for a constraint).
    Measured in ``docs/mujoco.md`` (``studies/uvms_inside_contact.py``).
    """
    g = spec.geom(geom)
    if g is None:
        raise ValueError(f"add_convex_twin: no geom named {geom!r} in the spec")
    if g.type != mujoco.mjtGeom.mjGEOM_BOX:
        raise ValueError(f"add_convex_twin: geom {geom!r} is a {g.type.name}, not a box")
    hx, hy, hz = (float(v) for v in g.size[:3])
    name = geom + suffix
    corners = [c for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1) for c in (sx * hx, sy * hy, sz * hz)]
    spec.add_mesh(name=name, uservert=corners)
    g.parent.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_MESH,
        meshname=name,
        pos=list(g.pos),
        quat=list(g.quat),
        contype=0,
        conaffinity=0,
        mass=0.0,
        group=5,
        rgba=[0, 0, 0, 0],
    )
    return name


__all__ = ["MujocoProblem", "add_convex_twin", "geom_distances"]
