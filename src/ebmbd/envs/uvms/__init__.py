"""The paper's UVMS task (§V-C, Table II): a BlueROV2 Heavy with a Reach Alpha 5 arm, on MuJoCo.

The wrist must reach a target inside a hollow box through a 0.14 x 0.14 m
window without touching the box; the target is 0.08 m behind the window's
outer face (see the comment in ``uvms.xml``). The model, ``uvms.xml``, is built from
published figures (``shared/reference/uvms.md``); see its header comment.

* State: the vehicle pose (free joint) and the arm joints E, D, C; ``states``
  in results are the configurations qpos, (H+1, 10): position (3),
  orientation quaternion q (4, w first), E, D, C.
* Actions u, (H, 11): 8 thruster forces in N (ctrlrange -40.2..51.5, T200 at
  16 V) and 3 joint-velocity commands in rad/s (velocity servos, ctrlrange
  ±1 rad/s, the arm's joint speed). Velocity servos keep the action space
  well conditioned: u = 0 holds the arm still, whatever its pose.
* Decision y -> u: u = clip(y / action_scale, ctrlrange) with
  ``action_scale`` = 1/20 per N for thrusters and 2 per rad/s for joints, so
  a unit-variance y gives thrusts of ±20 N and joint speeds of ±0.5 rad/s.
* Cost (paper): ℓ(ξ, u) = 10‖ξ_w - r_t‖ + ‖Λu‖ + ‖Im(q)‖ on x_0..x_{H-1},
  ℓ_T = 100 ℓ(ξ_H, 0), with Λ = diag(0.01 per N (x8), 0.1 s/rad (x3)).
* Constraint g: the minimum over the states x_0..x_H of the signed distance
  between the robot (hull box, three arm capsules) and the box, four entries
  (hull, housing, upper arm, forearm); analytic (``geometry``), identical on
  both backends.
* Success: the wrist is inside the box at the final state and g >= 0.

``problem(backend="mujoco")`` uses native ``mujoco.rollout`` (CPU);
``backend="mjx"`` the same model through MJX (GPU).

``problem(clearance="mujoco")`` builds the same task as a configuration of the
generic :class:`ebmbd.MujocoProblem` (:func:`generic_problem`): g from MuJoCo's
own distance sensors (hull against the box's shell, each arm capsule against
the nine walls), four entries as above. ``generic_problem(clearance="analytic")``
is the generic path with the analytic g of ``geometry`` instead. Outside contact
the two clearances agree to float rounding; inside contact they are different
penetration measures (``tests/test_mujoco_problem.py`` checks both).
"""

from __future__ import annotations

import os

# Offscreen rendering on a headless CPU machine: EGL (Mesa) unless the user chose otherwise.
# It must be set before mujoco is imported.
if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"

from dataclasses import dataclass, field  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from ebmbd.backends import make_backend  # noqa: E402
from ebmbd.envs.uvms import geometry, task  # noqa: E402
from ebmbd.problems import Evaluation  # noqa: E402

MODEL_PATH = Path(__file__).with_name("uvms.xml")
NUM_THRUSTERS = 8
ACTION_DIM = 11
ARM_START = (np.pi, 1.0, 1.6)  # E, D, C at x_0: arm half folded under the hull
THRUST_SCALE = 20.0  # N per unit of y
JOINT_SCALE = 0.5  # rad/s per unit of y
CONTROL_WEIGHTS = (0.01,) * NUM_THRUSTERS + (0.1,) * 3  # Λ's diagonal


@dataclass(frozen=True)
class BoxLayout:
    """Where the obstacle is and how large its window is (a task variant).

    Attributes:
        shift: (dx, dy, dz) m added to the box's position in ``uvms.xml`` (0.9, 0.2, -0.35).
        window: the side of the square window, m (0.14 in the paper).
        quarter_turns: the box turned by this many quarter turns about the vertical axis
            (1: the window faces -y instead of -x). Its walls stay axis aligned, as the
            analytic clearance needs.
    """

    shift: tuple[float, float, float] = (0.0, 0.0, 0.0)
    window: float = 0.14
    quarter_turns: int = 0

    def __post_init__(self):
        if len(self.shift) != 3 or not all(np.isfinite(v) for v in self.shift):
            raise ValueError(f"shift must be 3 finite numbers (m), got {self.shift!r}")
        if not 0.02 <= self.window <= 0.3:
            raise ValueError(
                f"window must be in [0.02, 0.3] m (the box face is 0.44 x 0.34 m), got {self.window}"
            )
        if isinstance(self.quarter_turns, bool) or not isinstance(self.quarter_turns, int):
            raise ValueError(f"quarter_turns must be an integer, got {self.quarter_turns!r}")


def _apply_layout(spec: mujoco.MjSpec, layout: BoxLayout) -> None:
    """Move the box, resize its window and turn it in ``spec`` (in place)."""
    box = spec.body("box")
    box.pos = np.asarray(box.pos) + np.asarray(layout.shift, float)
    w = layout.window / 2
    face_y, face_z = 0.22, 0.17  # half extents of the window's face, uvms.xml
    frames = {
        "front_top": ((-0.21, 0.0, (w + face_z) / 2), (0.01, face_y, (face_z - w) / 2)),
        "front_bottom": ((-0.21, 0.0, -(w + face_z) / 2), (0.01, face_y, (face_z - w) / 2)),
        "front_left": ((-0.21, (w + face_y) / 2, 0.0), (0.01, (face_y - w) / 2, w)),
        "front_right": ((-0.21, -(w + face_y) / 2, 0.0), (0.01, (face_y - w) / 2, w)),
    }
    for name, (pos, size) in frames.items():
        g = spec.geom(name)
        g.pos, g.size = np.array(pos), np.array(size)
    turns = layout.quarter_turns % 4
    for _ in range(turns):  # (x, y, z) -> (-y, x, z); sizes swap x and y
        for el in [*(spec.geom(n) for n in (*task.WALLS, "shell")), spec.site("target")]:
            x, y, z = np.asarray(el.pos)
            el.pos = np.array([-y, x, z])
            if hasattr(el, "type") and el.type == mujoco.mjtGeom.mjGEOM_BOX:
                sx, sy, sz = np.asarray(el.size)
                el.size = np.array([sy, sx, sz])


def load_model(timestep: float | None = None, layout: BoxLayout | None = None) -> mujoco.MjModel:
    """The compiled ``uvms.xml``; ``timestep`` overrides its 0.03 s, ``layout`` moves the box."""
    if layout is None:
        model = mujoco.MjModel.from_xml_path(str(MODEL_PATH))
    else:
        if not isinstance(layout, BoxLayout):
            raise TypeError(f"layout must be an ebmbd.envs.uvms.BoxLayout, got {type(layout).__name__}")
        spec = mujoco.MjSpec.from_file(str(MODEL_PATH))
        _apply_layout(spec, layout)
        model = spec.compile()
    if timestep is not None:
        if not (np.isfinite(timestep) and 0 < timestep <= 0.1):
            raise ValueError(f"timestep must be in (0, 0.1] s, got {timestep}")
        model.opt.timestep = float(timestep)
    return model


def initial_qpos(model: mujoco.MjModel, arm: tuple[float, float, float] = ARM_START) -> np.ndarray:
    """x_0: the vehicle at the origin, level, and the arm at ``arm`` (E, D, C), shape (nq,)."""
    q = model.qpos0.copy()
    q[:3] = 0.0
    q[3:7] = (1.0, 0.0, 0.0, 0.0)
    q[7:10] = arm
    lo, hi = model.jnt_range[1:4, 0], model.jnt_range[1:4, 1]
    if np.any(q[7:10] < lo) or np.any(q[7:10] > hi):
        raise ValueError(f"arm start {arm} is outside the joint ranges {list(zip(lo, hi, strict=True))}")
    return q


@dataclass(frozen=True, eq=False)
class UVMSProblem:
    """The UVMS planning problem, behind a rollout backend (``ebmbd.backends``).

    Implements the solver's problem protocol: ``decision_shape`` (H, 11),
    ``evaluate(decisions (N, H, 11)) -> Evaluation(cost (N,), constraints (N, 4))``
    and ``outputs(decision (H, 11))``, and ``evaluate_live``, which with ``skip_dead=True``
    (the default) stops simulating samples that are dead for good on the native backend, in
    ``segments`` pieces of at least ``min_piece_steps`` rollout steps. The solver uses it
    only where the method names a level at which a sample's weight is exactly 0
    (``Method.dead_threshold``); the answer is that of full rollouts to float32 rounding.
    ``skip_dead=False``: every sample is simulated to the horizon
    (``benchmarks/uvms_rollout.py`` times both; ``docs/speed.md``).
    """

    backend: object
    geometry: task.TaskGeometry
    horizon: int
    action_scale: np.ndarray
    control_weights: np.ndarray
    ctrl_low: np.ndarray
    ctrl_high: np.ndarray
    name: str = "uvms"
    info: dict = field(default_factory=dict)
    segments: int = 10
    skip_dead: bool = True
    min_piece_steps: int = 7000

    def __post_init__(self):
        if isinstance(self.segments, bool) or not isinstance(self.segments, int | np.integer):
            raise ValueError(f"segments must be a positive integer, got {self.segments!r}")
        if self.segments < 1:
            raise ValueError(f"segments must be a positive integer, got {self.segments!r}")
        m = self.min_piece_steps
        if isinstance(m, bool) or not isinstance(m, int | np.integer) or m < 0:
            raise ValueError(f"min_piece_steps must be a non-negative integer, got {m!r}")

    @property
    def decision_shape(self) -> tuple[int, int]:
        return (self.horizon, ACTION_DIM)

    @property
    def num_constraints(self) -> int:
        return len(task.CONSTRAINT_NAMES)

    def actions(self, decision: jnp.ndarray) -> jnp.ndarray:
        """u = clip(y / action_scale, ctrlrange); any leading shape (..., H, 11)."""
        dt = decision.dtype
        u = decision / jnp.asarray(self.action_scale, dt)
        return jnp.clip(u, jnp.asarray(self.ctrl_low, dt), jnp.asarray(self.ctrl_high, dt))

    def evaluate(self, decisions: jnp.ndarray) -> Evaluation:
        """J (N,) and the per-part minima of g over x_0..x_H (N, 4) for decisions (N, H, 11)."""
        u = self.actions(decisions)
        return self._evaluation(self.backend.sensordata(u), u)

    def _evaluation(self, sens: jnp.ndarray, u: jnp.ndarray) -> Evaluation:
        cost = task.trajectory_cost(sens, u, self.geometry, self.control_weights)
        cons = jnp.min(task.clearance(sens, self.geometry), axis=-2)
        return Evaluation(cost, cons)

    def evaluate_live(self, decisions: jnp.ndarray, dead_below: jnp.ndarray) -> Evaluation:
        """:meth:`evaluate`, but rows dead for good are no longer simulated (native backend).

        ``dead_below``: a level per row, (N,), or one for all. A row whose level is +inf is
        dead from the start and is not simulated at all (its J and g are not those of its
        trajectory; the solver reads neither); the solver uses this for the rows of its last
        evaluation that it does not read. The other rows get the J and g of :meth:`evaluate`,
        bit for bit, unless ``skip_dead`` is on and the batch is large enough to cut:

        The rollout then runs in K pieces of L = ⌈(H+1)/K⌉ steps (the last one shorter: only
        the H+1 steps are simulated), each continued from the last one's full physics state. K
        is ``segments``, or fewer where a piece would hold fewer than ``min_piece_steps``
        rollout steps (rows x L, rows: the samples of one solve): each piece has a fixed cost (a
        host call, a wake-up of the thread pool, a pass of the clearance) of about a
        millisecond, which small batches do not earn back; with K = 1 the rows are evaluated in
        one rollout. Each piece's clearance and stage costs are computed as it comes back, and
        only those, not its sensor readings, are kept. A row whose clearance is <= its level
        (the solver passes -c_s, where the barrier gives the sample weight exactly 0) at any
        state of a piece is not simulated after that piece. Its constraint entries are the
        minima over the states simulated, so still <= its level; its cost is that of the states
        simulated (a lower bound), which the solver never reads for a dead sample. Rows that
        stay alive get the same J and g as :meth:`evaluate`: the same rollouts bit for bit, and
        J and g to float32 rounding (XLA compiles the clearance and the cost for piece-shaped
        arrays).
        """
        segment = getattr(self.backend, "segment", None)
        if segment is None:  # MJX: one batched rollout
            return self.evaluate(decisions)
        u = self.actions(decisions)
        lead, h = u.shape[:-2], u.shape[-2]
        threshold = jnp.broadcast_to(jnp.asarray(dead_below, u.dtype), lead)
        needed = threshold < jnp.inf
        rows = int(np.prod(lead))
        segments = min(self.segments, rows * (h + 1) // max(1, self.min_piece_steps)) if self.skip_dead else 1
        if segments <= 1:
            return self._evaluation(self.backend.sensordata(u, active=needed), u)
        length = -(-(h + 1) // segments)
        pieces = -(-(h + 1) // length)  # <= segments: no piece is empty
        steps = length * pieces
        ctrl = jnp.concatenate([u, jnp.zeros((*lead, steps - h, u.shape[-1]), u.dtype)], axis=-2)
        ctrl = jnp.moveaxis(ctrl.reshape(*lead, pieces, length, u.shape[-1]), -3, 0)
        x0 = jnp.asarray(self.backend.initial_state_bits)
        bits = jnp.broadcast_to(x0, (*lead, x0.shape[0]))
        t = jnp.arange(length)

        def piece(carry, c_and_steps):
            bits, alive = carry
            c, n = c_and_steps
            sens, new_bits = segment(c, bits, alive, n)  # rows not alive: zeros
            simulated = alive[..., None] & (t < n)  # (..., L)
            g = jnp.where(simulated[..., None], task.clearance(sens, self.geometry), jnp.inf)
            g = jnp.min(g, axis=-2)  # (..., 4)
            terms = jnp.where(simulated, task.stage_terms(sens, self.geometry), 0.0)
            alive = alive & jnp.all(g > threshold[..., None], axis=-1)
            bits = jnp.where(alive[..., None], new_bits, bits)
            return (bits, alive), (g, terms)

        valid = jnp.asarray([min(length, h + 1 - i * length) for i in range(pieces)], jnp.int32)
        _, (g, terms) = jax.lax.scan(piece, (bits, needed), (ctrl, valid))
        terms = jnp.moveaxis(terms, 0, -2).reshape(*lead, steps)[..., : h + 1]
        cost = task.cost_from_terms(terms, u, self.control_weights)
        return Evaluation(cost, jnp.min(g, axis=0))

    def _state_clearance(self, sens: jnp.ndarray) -> jnp.ndarray:
        """min over the parts of g at each state, (..., T), from sensordata (..., T, ns).

        With the native backend (whose rollouts run on the host already) it is computed on the
        host in NumPy, behind ``jax.pure_callback``: the solver then compiles the clearance
        once, in ``evaluate``, instead of a second time for ``outputs``. The values are those of
        the JAX clearance to float32 rounding (``tests/test_uvms_model.py``); MJX keeps JAX.
        """
        if not hasattr(self.backend, "rollout_numpy"):
            return jnp.min(task.clearance(sens, self.geometry), axis=-1)

        def host(s):
            s = np.asarray(s)
            with np.errstate(all="ignore"):  # NaN states give NaN, as in JAX
                g = task.clearance(s, self.geometry, xp=geometry.HOST_NUMPY)
            return np.min(g, axis=-1).astype(s.dtype, copy=False)

        shape = jax.ShapeDtypeStruct(sens.shape[:-1], sens.dtype)
        return jax.pure_callback(host, shape, sens, vmap_method="expand_dims")

    def outputs(self, decision: jnp.ndarray) -> dict[str, jnp.ndarray]:
        """``actions`` (H, 11), ``states`` qpos (H+1, 10), ``wrist`` (H+1, 3), ``clearance`` (H+1,),
        ``success``, ``final_inside`` (wrist in the box at x_H), ``final_distance`` ‖ξ_w - r_t‖ at x_H."""
        u = self.actions(decision)
        sens, qpos = self.backend.rollout(u[None])
        sens, qpos = sens[0], qpos[0]
        clear = self._state_clearance(sens)
        wrist = task.sensor(sens, self.geometry, "wrist_pos")
        inside = task.wrist_inside(sens, self.geometry)[-1]
        return {
            "actions": u,
            "states": qpos,
            "wrist": wrist,
            "clearance": clear,
            "success": inside & (jnp.min(clear) >= 0),
            "final_inside": inside,
            "final_distance": jnp.linalg.norm(wrist[-1] - jnp.asarray(self.geometry.target, wrist.dtype)),
        }


def problem(
    backend: str = "mujoco",
    horizon: int = 100,
    *,
    timestep: float | None = None,
    arm_start: tuple[float, float, float] = ARM_START,
    control_weights=CONTROL_WEIGHTS,
    clearance: str = "analytic",
    layout: BoxLayout | None = None,
    **backend_options,
) -> UVMSProblem:
    """The UVMS task of Table II.

    Args:
        backend: ``"mujoco"`` (native rollouts, CPU) or ``"mjx"`` (GPU).
        horizon: H, number of control steps (each one ``timestep``, 0.03 s by default).
        timestep: override the model's timestep in seconds.
        arm_start: the arm joints (E, D, C) at x_0, in rad.
        control_weights: Λ's diagonal, 11 non-negative numbers.
        clearance: ``"analytic"`` (this module's hand-written problem, the default) or
            ``"mujoco"`` (:func:`generic_problem`: ``ebmbd.MujocoProblem`` with MuJoCo's distances).
        layout: a :class:`BoxLayout` variant of the obstacle (analytic clearance only); None: the
            paper's box.
        backend_options: passed to the backend, e.g. ``nthread=2`` for ``"mujoco"``.
    """
    if clearance not in ("analytic", "mujoco"):
        raise ValueError(f"clearance must be 'analytic' or 'mujoco', got {clearance!r}")
    if clearance == "mujoco":
        if layout is not None:
            raise ValueError("layout is supported with clearance='analytic' only")
        return generic_problem(
            backend,
            horizon,
            clearance="mujoco",
            timestep=timestep,
            arm_start=arm_start,
            control_weights=control_weights,
            **backend_options,
        )
    if isinstance(horizon, bool) or not isinstance(horizon, int | np.integer) or horizon <= 0:
        raise ValueError(f"horizon must be a positive integer, got {horizon!r}")
    weights = np.asarray(control_weights, dtype=np.float64)
    if weights.shape != (ACTION_DIM,) or np.any(weights < 0) or not np.all(np.isfinite(weights)):
        raise ValueError(
            f"control_weights must be {ACTION_DIM} non-negative numbers, got {control_weights!r}"
        )
    model = load_model(timestep, layout)
    qpos0 = initial_qpos(model, tuple(arm_start))
    be = make_backend(backend, model, qpos0, **backend_options)
    scale = np.array([1.0 / THRUST_SCALE] * NUM_THRUSTERS + [1.0 / JOINT_SCALE] * 3)
    return UVMSProblem(
        backend=be,
        geometry=task.task_geometry(model),
        horizon=int(horizon),
        action_scale=scale,
        control_weights=weights,
        ctrl_low=model.actuator_ctrlrange[:, 0].copy(),
        ctrl_high=model.actuator_ctrlrange[:, 1].copy(),
        info={"backend": backend, "timestep": float(model.opt.timestep), "qpos0": qpos0, "model": model},
    )


def generic_problem(
    backend: str = "mujoco",
    horizon: int = 100,
    *,
    clearance: str = "mujoco",
    timestep: float | None = None,
    arm_start: tuple[float, float, float] = ARM_START,
    control_weights=CONTROL_WEIGHTS,
    **backend_options,
):
    """The UVMS task as a configuration of :class:`ebmbd.MujocoProblem`.

    The same model, x_0, decision map, J and success as :func:`problem`; g is
    ``clearance="mujoco"``: MuJoCo's distance sensors (hull vs ``shell``, each of
    ``housing``, ``upper_arm``, ``forearm`` vs the 9 walls, 4 entries; the walls measured
    through mesh twins, ``ebmbd.envs.mujoco_problem.add_convex_twin``), or
    ``"analytic"``: ``task.clearance`` as the problem's ``constraint``.
    Returns a :class:`UVMSMujocoProblem`.
    """
    from ebmbd.envs.uvms import generic

    return generic.build(
        backend,
        horizon,
        clearance=clearance,
        timestep=timestep,
        arm_start=tuple(arm_start),
        control_weights=control_weights,
        **backend_options,
    )


def methods() -> dict:
    """The configured methods of Table II: ``{"mbd": MBD(...), "eb-mbd": EBMBD(...)}``.

    Budget (:data:`ebmbd.presets.UVMS_BUDGET`): 128 samples x 60 steps x horizon 100,
    0.78 M simulated steps a solve, a tenth of the paper's 700 x 120 x 100.
    Temperature λ = 2 (costs are in the hundreds and not normalised); both methods
    use ``output_rule="lowest-cost"`` and ``noise="hash"``. Barrier
    (:data:`ebmbd.presets.UVMS_BARRIER`): c_max = 0.1 m, κ = 0.3 (front-loaded
    emergence, like the paper's 2D schedule), μ = 5. How these were chosen, and
    how success depends on them, is in the documentation's Table II page.
    """
    from ebmbd import presets
    from ebmbd.methods import EBMBD, MBD

    return {
        "mbd": MBD(**presets.UVMS_BUDGET),
        "eb-mbd": EBMBD(**presets.UVMS_BUDGET, barrier=presets.UVMS_BARRIER),
    }


__all__ = [
    "MODEL_PATH",
    "BoxLayout",
    "UVMSProblem",
    "problem",
    "generic_problem",
    "methods",
    "load_model",
    "initial_qpos",
]
