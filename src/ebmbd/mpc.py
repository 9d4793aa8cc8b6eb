"""Receding-horizon control with a planner of this library: warm starts, a safety shield and a tick log.

A :class:`Controller` holds a *task* (a factory of problems from the measured
state) and a method, and replans every ``replan_every`` control steps:

* **Task protocol.** ``task.decision_shape`` (H, m); ``task.params(measurement, t)``
  turns a measurement at control step t into a pytree of arrays (host side);
  ``task.problem(params)`` builds the problem from them and is called inside
  ``jax.jit`` (``params`` may be tracers), so one compilation serves every replan;
  ``task.action(decision_row)`` maps one row y_t of a plan to the physical action u_t.
  Optional: ``task.reset()``, called when an episode starts, and ``task.observe(action)``,
  called with every action applied, for a task that estimates a disturbance from what it
  measures (the UVMS task's current); ``task.feedback(params, plan)`` and
  ``task.check_feedback(params, law, row)`` for ``track=True``.
* **Warm start.** The plan being executed is shifted by the steps elapsed since it
  was made (the tail padded by repeating its last row, or with zeros). The reverse
  process then starts from a partial noise level instead of pure noise: it runs
  ``warm_steps`` of the method's S reverse steps, spread from progress ``warm_from``
  (reverse step k₀ = round(warm_from (S-1))) to the last, with the first samples
  drawn around the shifted plan (:class:`WarmStart`). So the sampling noise σ_s and,
  for EB-MBD, the barrier offset c_s anneal from their values at k₀ down to the last
  ones, as DIAL-MPC anneals; a replan costs ``warm_steps``/S of a cold solve. MPPI
  starts its mean at the shifted plan with its std at those steps; CEM its mean. A
  warm start needs a plan worth keeping: while the executed plan is not feasible from
  the last measurement (say the first plan failed), replans are cold solves instead.
* **Shield.** A new plan replaces the executed one only if it is feasible from the
  measured state (g >= 0 for the model); otherwise the executed plan's remainder
  (the backup, the last plan that was feasible from a measured state, followed by the
  zero action, which holds the tasks here still) is rechecked
  from the new measurement and kept (``backup_used``). If neither is feasible, a
  feasibility-restoration solve (:class:`Restoration`: the constraint as an ℓ1
  penalty, so that no sample is dead, from noise, then a warm solve of the task from
  its plan) proposes a third plan; the one with the largest margin is executed, and
  the tick's status says ``restored`` if it is feasible, ``unsafe`` if none is. An
  infeasible first plan is restored the same way, at rest.
* **First plan.** Made at rest, before the episode (or after the hold, below). With ``first_restarts`` = K > 1
  it is the best of K independent cold solves (different keys): the feasible one of
  lowest model cost J, or, when none is feasible, the one of largest margin (a
  multi-start, as local solvers restart from several guesses).
  With ``keep_better`` a feasible new plan must also cost less than the backup from the
  measured state, so that a poor warm replan cannot undo the progress of the plan it
  replaces (the backup is kept, status ``kept``).
* **Hold.** With ``hold_steps`` = N > 0 the episode starts with N control steps of the
  hold action (the task's action of the zero decision row: thrusters off and the arm
  still for the UVMS), executed on the plant and logged (status ``"hold"``) like every
  other step. The task is given a measurement at every one of them
  (``task.params``), so a task that estimates a disturbance (the UVMS current) has
  measured it when the first plan is made, at step N, from the measured state, with
  the model in the estimated disturbance. The first plan's solve is untimed, as at
  rest: the plant waits for it (a real vehicle would keep station meanwhile). The
  hold counts against the episode's ``steps``.
* **Tracking.** With ``track=True`` every plan the controller executes comes with an
  ancillary feedback law from the task (``task.feedback(params, plan)``, for the UVMS a
  time-varying LQR along the plan's nominal states, :mod:`ebmbd.tracking`), made from the
  same measurement and model as the plan, so that the executed state stays near the
  states the model found feasible between replans: at every control step the plant is
  measured and the action is the law's, ``feedback.action(row, measurement)``, instead of
  the plan's row. Computing the law counts as part of the replan's wall time. The shield
  then checks the executed plan's remainder as the plant will run it, through its law
  (``task.check_feedback(params, law, row)``: its model cost and margin from the
  measurement), and a kept backup runs on through the same law.
* **Tick log.** One :class:`Tick` per control step: state, action, min clearance of
  the plant, barrier offset c at the replan's first step, solve time, whether the
  backup was used, status.
* **Real-time loop.** With ``realtime=True`` a replan's wall time w delays it: the
  plant keeps executing the old plan for d = ⌈w / dt⌉ steps and the new plan, made
  for the state measured before the solve, is applied from its row d on. Either way
  the episode reports the real-time factor, simulated time over the wall time spent
  in the loop after the first plan (which, as a vehicle would plan at rest, is
  computed before the episode starts).

A *plant* is the world the controller acts on, which may differ from the model:
``plant.measure() -> measurement``, ``plant.step(action)``, ``plant.clearance() ->
float`` (true signed distance of the current state), ``plant.state() -> array`` (the
true state reported in the log), ``plant.dt`` (seconds per control step).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import jax
import jax.numpy as jnp
import numpy as np

from ebmbd.barriers import aggregate_margin
from ebmbd.diffusion import step_alpha_bar
from ebmbd.methods.base import Method
from ebmbd.methods.cem import CEM
from ebmbd.methods.mbd import MBD
from ebmbd.methods.mppi import MPPI
from ebmbd.problems import Evaluation
from ebmbd.solver import run as _run_reverse_process


def _is_int(v) -> bool:
    return not isinstance(v, bool) and isinstance(v, int | np.integer)


@dataclass(frozen=True, eq=False)
class WarmStart(Method):
    """A method restarted from a given plan, running ``num_steps`` of the base's reverse steps.

    With S = ``base.num_steps`` and k₀ = ``start_step``, the warm start runs the base's
    hooks at the m = ``num_steps`` reverse steps k_j = round(k₀ + j (S-1-k₀)/(m-1)),
    j = 0..m-1, evenly spread from k₀ to the last step S-1 (consecutive when
    m = S - k₀). So it anneals over the tail of the base's schedule (ᾱ, σ_s, c_s, μ_s,
    MPPI's std) from the noise level of step k₀ down to the last, like DIAL-MPC's
    annealing, in fewer steps; skipping steps is the DDIM-style use of the same schedule.

    * MBD family: the iterate starts at x = √ᾱ(k₀) · ``plan`` (ᾱ(k) = ᾱ_{s-1} of step k),
      so the first samples are drawn around the plan, 𝒳 ~ N(plan, σ²_{k₀} I) (with
      ``renoise`` the iterate is the forward-noised plan, √ᾱ plan + √(1-ᾱ) ε). After each
      step the iterate is rescaled by √(ᾱ(k_{j+1}) / ᾱ(k_j)), so that the next samples
      are again centred on the weighted mean x̄ (the base's consecutive steps do the
      same up to a factor √α ≈ 1). The barrier state is the base's initial one.
    * MPPI: mean = ``plan``; the std is the base's std at the steps k_j.
    * CEM: mean = ``plan``, std the base's ``init_std``.

    Attributes:
        base: the method, an ``MBD``/``EBMBD``, ``MPPI`` or ``CEM``.
        plan: the warm-start decision, shape ``decision_shape`` (may be a tracer).
        start_step: k₀ (default: S - num_steps, the last consecutive steps).
        renoise: add the forward-process noise to the iterate (MBD family only).
    """

    base: Method | None = None
    plan: Any = None
    start_step: int | None = None
    renoise: bool = False

    name: ClassVar[str] = "warm-start"

    def __post_init__(self):
        if not isinstance(self.base, MBD | MPPI | CEM):
            raise TypeError("WarmStart supports MBD, EBMBD, MPPI and CEM, got " + type(self.base).__name__)
        super().__post_init__()
        total = self.base.num_steps
        if self.num_steps > total:
            raise ValueError(f"warm_steps must be <= the method's num_steps ({total}), got {self.num_steps}")
        if self.start_step is None:
            object.__setattr__(self, "start_step", total - self.num_steps)
        k0 = self.start_step
        if not (_is_int(k0) and 0 <= k0 <= total - self.num_steps):
            raise ValueError(
                f"the warm start's first step k0 must be in [0, {total - self.num_steps}] "
                f"(num_steps - warm_steps), got {k0!r}; lower warm_from or warm_steps"
            )

    @property
    def steps(self) -> np.ndarray:
        """k_j, the base's reverse steps run, (num_steps,) int."""
        last = self.base.num_steps - 1
        if self.num_steps == 1:
            return np.array([last])
        return np.round(np.linspace(self.start_step, last, self.num_steps)).astype(np.int32)

    def _k(self, k: jax.Array) -> jax.Array:
        return jnp.asarray(self.steps)[k]

    def _alpha_bar(self, k: jax.Array) -> jax.Array:
        return step_alpha_bar(self.base.schedule, k)

    def init(self, shape: tuple[int, ...], key: jax.Array) -> Any:
        state = self.base.init(shape, key)
        plan = jnp.asarray(self.plan, jnp.result_type(float))
        if isinstance(self.base, MBD):
            ab = self._alpha_bar(int(self.steps[0]))
            x = jnp.sqrt(ab) * plan
            if self.renoise:
                x = x + jnp.sqrt(1.0 - ab) * jax.random.normal(jax.random.fold_in(key, 1), shape, x.dtype)
            return state._replace(x=x.astype(state.x.dtype))
        return state._replace(mean=plan.astype(state.mean.dtype))

    def sample(self, state: Any, k: jax.Array, key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
        return self.base.sample(state, self._k(k), key, shape)

    def step(
        self, state: Any, k: jax.Array, samples: jax.Array, evaluation: Evaluation, problem: Any
    ) -> tuple[Any, jax.Array]:
        """The base's ``step`` at its reverse step k_j, the MBD iterate rescaled to step k_{j+1}."""
        kk = self._k(k)
        new, alive = self.base.step(state, kk, samples, evaluation, problem)
        if isinstance(self.base, MBD):
            nxt = jnp.asarray(self.steps)[jnp.minimum(k + 1, self.num_steps - 1)]
            ratio = jnp.where(k + 1 < self.num_steps, self._alpha_bar(nxt) / self._alpha_bar(kk), 1.0)
            new = new._replace(x=(new.x * jnp.sqrt(ratio)).astype(new.x.dtype))
        return new, alive

    def iterate(self, state: Any) -> jax.Array:
        return self.base.iterate(state)

    def relaxation(self, state: Any, k: jax.Array) -> tuple[jax.Array, jax.Array]:
        return self.base.relaxation(state, self._k(k))

    def alive(self, state: Any, k: jax.Array, evaluation: Evaluation) -> jax.Array:
        return self.base.alive(state, self._k(k), evaluation)


def warm_start(
    method: Method, plan, warm_steps: int, warm_from: float | None = None, renoise: bool = False
) -> WarmStart:
    """``method`` restarted from ``plan`` for ``warm_steps`` reverse steps.

    ``warm_from`` ∈ [0, 1): the progress of the reverse process at which the warm start
    begins, k₀ = round(warm_from · (S - 1)); None: the last ``warm_steps`` consecutive steps.
    """
    k0 = None
    if warm_from is not None:
        if not 0 <= warm_from < 1:
            raise ValueError(f"warm_from must be in [0, 1), got {warm_from!r}")
        k0 = min(int(round(warm_from * (method.num_steps - 1))), method.num_steps - int(warm_steps))
    return WarmStart(
        num_samples=method.num_samples,
        num_steps=int(warm_steps),
        fallback_window=method.fallback_window,
        output_rule=method.output_rule,
        noise=method.noise,
        base=method,
        plan=plan,
        start_step=k0,
        renoise=renoise,
    )


@dataclass(frozen=True, eq=False)
class Tightened:
    """``problem`` with every constraint entry tightened by ``margin``: g_k - δ >= 0.

    A robust-MPC constraint tightening: a plan feasible here keeps a clearance of at
    least δ for the model, which absorbs disturbances between replans.
    """

    problem: Any
    margin: float

    @property
    def decision_shape(self):
        return self.problem.decision_shape

    def evaluate(self, decisions):
        ev = self.problem.evaluate(decisions)
        return ev._replace(constraints=ev.constraints - self.margin)

    def outputs(self, decision):
        return self.problem.outputs(decision)

    def __getattr__(self, name):
        return getattr(self.problem, name)


@dataclass(frozen=True, eq=False)
class Restoration:
    """The feasibility-restoration problem of ``problem``: its constraint as an ℓ1 penalty.

    J_r(x) = J(x) + ``penalty`` · Σ_k max(0, -g_k(x)), over the constraint entries g_k of
    ``problem``, and no constraint. Every sample is alive, so the samples are ranked by
    how far they are from feasible even where the hard barrier of ``problem`` leaves
    them all dead, and among feasible ones by the cost. With one entry per time step
    (as the 2D task has) each violating state counts, so a plan is not excused a near
    violation by a worse one later. This is the restoration phase of SQP and
    interior-point solvers, here with the exact-penalty (ℓ1) form MPPI's penalty mode
    uses (the same default weight).
    """

    problem: Any
    penalty: float = 1000.0

    @property
    def decision_shape(self):
        return self.problem.decision_shape

    def evaluate(self, decisions):
        ev = self.problem.evaluate(decisions)
        violation = jnp.sum(jnp.maximum(0.0, -ev.constraints), axis=-1)
        cost = ev.cost + self.penalty * violation
        cost = jnp.where(jnp.isnan(cost), jnp.inf, cost)
        return Evaluation(cost.astype(ev.cost.dtype), jnp.ones_like(ev.constraints[:, :1]))

    def outputs(self, decision):
        return self.problem.outputs(decision)


_COMPILED: dict = {}


_RESTART_KEY = 2_000_000  # keys of the first plan's restarts: fold_in(seed, _RESTART_KEY + i)


def _best_candidate(feasible, margins, costs, xp=jnp):
    """Index of the feasible candidate of lowest cost J, or, when none is feasible, of the largest
    margin; the first one on ties. ``feasible``, ``margins``, ``costs``: (C,). A NaN score counts
    as the worst. ``xp``: ``jax.numpy`` inside a compiled solve, ``numpy`` on the host."""
    score = xp.where(xp.any(feasible), xp.where(feasible, -costs, -xp.inf), margins)
    return xp.argmax(xp.where(xp.isnan(score), -xp.inf, score))


def _is_positive_int(v) -> bool:
    return not isinstance(v, bool) and isinstance(v, int | np.integer) and v >= 1


def shift_plan(plan: np.ndarray, steps: int, pad: Literal["zeros", "repeat"] = "zeros") -> np.ndarray:
    """The plan (H, m) advanced by ``steps`` rows, its tail padded with zeros or the last row."""
    plan = np.asarray(plan)
    steps = int(min(max(steps, 0), plan.shape[0]))
    if steps == 0:
        return plan.copy()
    fill = np.zeros_like(plan[:1]) if pad == "zeros" else plan[-1:]
    return np.concatenate([plan[steps:], np.repeat(fill, steps, axis=0)], axis=0)


@dataclass
class Tick:
    """One control step of an episode.

    Attributes:
        t: control step. state: the plant's true state before the action.
        action: the physical action applied. clearance: true min signed distance before it.
        offset: c_s at the first step of the replan in force (0 without a barrier).
        solve_s: wall time of the replan made at this tick (0 if none).
        backup_used: the executed plan is the backup, a new plan having been infeasible.
        status: ``"plan"`` (a replan adopted), ``"backup"``, ``"restored"`` (neither was
            feasible, the restoration's plan is), ``"unsafe"`` (no plan feasible from the
            measurement), ``"kept"`` (the new plan was feasible but cost more than the
            executed plan's remainder, which stays: ``keep_better``), ``"follow"`` (no
            replan this tick), ``"hold"`` (one of the ``hold_steps`` before the first plan).
        margin: model margin of the executed plan when it was checked last.
    """

    t: int
    state: list
    action: list
    clearance: float
    offset: float
    solve_s: float
    backup_used: bool
    status: str
    margin: float


@dataclass
class Episode:
    """The outcome of :func:`Controller.run`."""

    ticks: list[Tick]
    states: np.ndarray  # (T+1, n) true states x_0..x_T
    clearance: np.ndarray  # (T+1,) true clearance of x_0..x_T
    replans: int
    cold_replans: int  # replans run cold (every step) because no feasible plan was held
    restorations: int  # feasibility-restoration solves (the first plan's included)
    backups: int
    unsafe: int
    evaluations: int  # sample evaluations of every replan after the first plan
    first_evaluations: int
    first_solve_s: float
    loop_wall_s: float
    simulated_s: float
    replan_wall_s: float
    first_feasible: bool
    #: (cost J, margin, feasible) of each of the first plan's cold solves, in key order
    first_candidates: list = dataclasses.field(default_factory=list)
    first_pick: int = 0  # which of them is the first plan
    hold_steps: int = 0  # control steps of the hold before the first plan (in ``ticks``)
    hold_wall_s: float = 0.0  # wall time of the hold's steps and measurements (not in ``loop_wall_s``)
    tracked: bool = False  # the plans ran through the task's feedback law (``track``)

    @property
    def min_clearance(self) -> float:
        return float(np.min(self.clearance))

    @property
    def collided(self) -> bool:
        return bool(np.min(self.clearance) < 0)

    @property
    def real_time_factor(self) -> float:
        return self.simulated_s / self.loop_wall_s if self.loop_wall_s > 0 else math.inf

    @property
    def replan_hz(self) -> float:
        return self.replans / self.replan_wall_s if self.replan_wall_s > 0 else math.inf


@dataclass(eq=False)
class Controller:
    """Receding-horizon controller (see the module docstring).

    Attributes:
        task: the problem factory.
        method: the planner used for replans.
        replan_every: control steps between replans (>= 1).
        warm_steps: reverse steps of a warm replan; None: every replan is a cold solve of
            ``method`` (all its steps, from noise).
        warm_from: progress of the reverse process at which a warm replan begins, its
            steps spread evenly from there to the last (:func:`warm_start`); None: the
            last ``warm_steps`` consecutive steps.
        initial_method: the planner of the first plan, made before the episode (default:
            ``method``, cold).
        shield: check new plans and fall back to the backup (see the module docstring);
            False adopts every new plan.
        pad: how the warm start's shifted plan is filled, ``"repeat"`` (its last row) or
            ``"zeros"``; the backup is always filled with zeros (hold).
        realtime: delay each plan by its wall time (see the module docstring).
        open_loop: never replan: execute the first plan blind.
        tighten: δ >= 0, the constraint margin every plan must keep for the model
            (:class:`Tightened`); the shield checks the tightened constraint too.
        restore: with the shield, when neither the new plan nor the backup is feasible
            from the measurement (and when the first plan is not feasible), solve the
            restoration problem (:class:`Restoration`) with ``method`` from noise, then
            the task warm from its plan (``warm_steps``, or S when None; skipped for
            methods ``warm_start`` does not support), and execute the candidate with the
            largest margin. False: the larger margin of the new plan and the backup.
        keep_better: with the shield, a feasible new plan replaces the executed one only if
            it also costs less from the measured state than the executed plan's remainder
            (the backup, rechecked: status ``kept`` when the backup stays); False adopts
            every feasible new plan.
        keep_feasible: with the shield, the executed plan stays as long as its recheck from the
            measurement is feasible (status ``kept``); a new plan replaces it only when it is
            not. Replans still run at every ``replan_every``, so a feasible plan is at hand.
        recovery_steps: reverse steps of the solves made inside the loop other than warm
            replans: a cold replan while no feasible plan is held, and the restoration's
            solve from noise. None: the method's S (a full cold solve). k < S runs k steps
            spread over the whole schedule, from noise (:func:`warm_start` from a zero plan
            at progress 0, forward-noised): a real-time loop bounds its recoveries so.
        first_restarts: K >= 1 independent cold solves of the first plan, at rest, with
            different keys (the first with the key of K = 1); the first plan is the
            feasible one of lowest model cost J (when none is feasible, the one of
            largest margin, which is then restored as usual). The choice reads only J
            and g, never the task's success test.
        restore_from: ``"noise"``: the restoration solves from noise (then polishes warm).
            ``"both"``: it also solves the restoration problem warm from the plan that
            failed (``warm_steps`` from ``warm_from``) and polishes that; the feasible
            candidate of the four with lowest cost J runs (the one of largest margin when
            none is feasible). A plan that approached its goal and was pushed out of the
            tube keeps its approach so; the solve from noise covers a basin that is lost.
        hold_steps: N >= 0 control steps of the hold action at the start of each episode,
            with a measurement given to the task at each (see *Hold* in the module
            docstring); the first plan is then made at step N from the measured state.
            They count against the episode's steps; the real-time factor covers the
            steps after the first plan.
        track: execute every plan through the task's feedback law (see *Tracking* in the
            module docstring); needs ``task.feedback`` and ``task.check_feedback``. False:
            the plan's rows, open loop between replans.

    Compiled pieces are cached per ``task.cache_key`` (or the task's id when it has
    none): tasks with equal keys must build problems of the same structure, differing
    only in ``params``.
    """

    task: Any
    method: Method
    replan_every: int = 1
    warm_steps: int | None = None
    warm_from: float | None = 0.5
    initial_method: Method | None = None
    shield: bool = True
    pad: Literal["zeros", "repeat"] = "repeat"
    realtime: bool = False
    open_loop: bool = False
    tighten: float = 0.0
    restore: bool = True
    recovery_steps: int | None = None
    keep_better: bool = False
    keep_feasible: bool = False
    first_restarts: int = 1
    restore_from: Literal["noise", "both"] = "noise"
    hold_steps: int = 0
    track: bool = False

    def __post_init__(self):
        if not isinstance(self.method, Method):
            raise TypeError(f"method must be an ebmbd method, got {type(self.method).__name__}")
        if not _is_positive_int(self.replan_every):
            raise ValueError(f"replan_every must be a positive integer, got {self.replan_every!r}")
        if self.warm_steps is not None:
            if not _is_positive_int(self.warm_steps):
                raise ValueError(f"warm_steps must be a positive integer or None, got {self.warm_steps!r}")
            if not isinstance(self.method, MBD | MPPI | CEM):
                raise TypeError(
                    f"warm_steps needs an MBD, EBMBD, MPPI or CEM method, got {type(self.method).__name__}; "
                    "pass warm_steps=None for cold replans"
                )
            if self.warm_steps > self.method.num_steps:
                raise ValueError(
                    f"warm_steps must be <= method.num_steps ({self.method.num_steps}), got {self.warm_steps}"
                )
        if self.recovery_steps is not None:
            if not _is_positive_int(self.recovery_steps):
                raise ValueError(
                    f"recovery_steps must be a positive integer or None, got {self.recovery_steps!r}"
                )
            if not isinstance(self.method, MBD | MPPI | CEM):
                raise TypeError(
                    "recovery_steps needs an MBD, EBMBD, MPPI or CEM method, got "
                    + type(self.method).__name__
                )
            if self.recovery_steps > self.method.num_steps:
                raise ValueError(
                    f"recovery_steps must be <= method.num_steps ({self.method.num_steps}), "
                    f"got {self.recovery_steps}"
                )
        if not (_is_int(self.hold_steps) and self.hold_steps >= 0):
            raise ValueError(f"hold_steps must be an integer >= 0 (control steps), got {self.hold_steps!r}")
        if not _is_positive_int(self.first_restarts):
            raise ValueError(f"first_restarts must be a positive integer, got {self.first_restarts!r}")
        if not (np.isfinite(self.tighten) and self.tighten >= 0):
            raise ValueError(f"tighten must be a finite number >= 0, got {self.tighten!r}")
        if self.warm_from is not None and not (
            isinstance(self.warm_from, int | float) and 0 <= self.warm_from < 1
        ):
            raise ValueError(f"warm_from must be in [0, 1) or None, got {self.warm_from!r}")
        if self.restore_from not in ("noise", "both"):
            raise ValueError(f"restore_from must be 'noise' or 'both', got {self.restore_from!r}")
        if self.pad not in ("zeros", "repeat"):
            raise ValueError(f"pad must be 'zeros' or 'repeat', got {self.pad!r}")
        for nm in ("track", "keep_better", "keep_feasible"):
            if not isinstance(getattr(self, nm), bool):
                raise ValueError(f"{nm} must be True or False, got {getattr(self, nm)!r}")
        hooks = ("feedback", "check_feedback")
        if self.track and not all(callable(getattr(self.task, h, None)) for h in hooks):
            raise TypeError(
                "track=True needs a task with feedback(params, plan) and check_feedback(params, law, row) "
                f"methods; {type(self.task).__name__} lacks them (track=False executes the plans' rows)"
            )

    # -- compiled pieces ------------------------------------------------------
    def _problem(self, params):
        p = self.task.problem(params)
        return Tightened(p, self.tighten) if self.tighten > 0 else p

    def _solver(self, which: str) -> Callable:
        task_key = getattr(self.task, "cache_key", None) or ("id", id(self.task))
        if which == "first" and self.initial_method in (None, self.method) and self.recovery_steps is None:
            which = "cold"  # the same computation
        method = (self.initial_method or self.method) if which == "first" else self.method
        key = (
            type(self.task),
            task_key,
            which,
            method,
            self.warm_steps,
            self.warm_from,
            self.tighten,
            self.recovery_steps,
            self.restore_from,
        )
        hit = _COMPILED.get(key)
        if hit is not None and (task_key[0] != "id" or hit[0] is self.task):
            return hit[1]
        fn = self._make(which)
        _COMPILED[key] = (self.task, fn)
        return fn

    def _make(self, which: str) -> Callable:
        task = self
        # plans are checked as a batch of the solves' shape, whose evaluators are compiled already,
        # unless the task says a smaller batch costs less (``check_rows``: it pays per row)
        check_rows = getattr(self.task, "check_rows", None) or self.method.num_samples
        if which == "first":
            method = self.initial_method or self.method

            def go(params, plan, key):
                return _run_reverse_process(task._problem(params), method, key)

        elif which == "warm":
            base, steps, start = self.method, self.warm_steps, self.warm_from

            def go(params, plan, key):
                return _run_reverse_process(task._problem(params), warm_start(base, plan, steps, start), key)

        elif which == "cold":
            method = self.method

            def go(params, plan, key):
                return _run_reverse_process(task._problem(params), task._recovery(method, plan), key)

        elif which == "restore":  # restoration from noise, then a warm solve of the task from its plan
            # (``plan`` is unused unless ``restore_from="both"``: a restoration from a plan that
            # failed stays in its basin, which is what a plan that approaches its goal needs)
            base, steps, start = self.method, self.warm_steps or self.method.num_steps, self.warm_from
            both = self.restore_from == "both"

            def go(params, plan, key):
                problem = task._problem(params)
                k1, k2 = jax.random.split(key)
                recovery = task._recovery(base, plan)
                restored = _run_reverse_process(Restoration(problem), recovery, k1)["decision"]
                rows = (check_rows, *plan.shape)

                def check(x):
                    ev = problem.evaluate(jnp.broadcast_to(x, rows))
                    return aggregate_margin(ev.constraints)[0], ev.cost[0]

                if not isinstance(base, MBD | MPPI | CEM):
                    return {"decision": restored, "margin": check(restored)[0]}
                polished = _run_reverse_process(problem, warm_start(base, restored, steps, start), k2)
                (g_r, _), (g_p, _) = check(restored), check(polished["decision"])
                if not both:
                    take = (g_p >= 0) | (g_p > g_r)
                    decision = jnp.where(take, polished["decision"], restored)
                    return {"decision": decision, "margin": jnp.where(take, g_p, g_r)}
                # also restore warm from ``plan`` and polish that; the feasible candidate of lowest
                # cost runs, or the one of largest margin when none is feasible
                k3, k4 = jax.random.fold_in(key, 1), jax.random.fold_in(key, 2)
                warm = _run_reverse_process(Restoration(problem), warm_start(base, plan, steps, start), k3)
                warm_polished = _run_reverse_process(
                    problem, warm_start(base, warm["decision"], steps, start), k4
                )
                xs = jnp.stack([restored, polished["decision"], warm["decision"], warm_polished["decision"]])
                g, j = jax.vmap(check)(xs)
                i = _best_candidate(g >= 0, g, j)
                return {"decision": xs[i], "margin": g[i]}

        else:  # "check": the model margin and cost of one plan from the measured state
            rows = check_rows

            def go(params, plan, key):
                ev = task._problem(params).evaluate(jnp.broadcast_to(plan, (rows, *plan.shape)))
                return {"margin": aggregate_margin(ev.constraints)[0], "cost": ev.cost[0]}

        return jax.jit(go)

    def _recovery(self, method: Method, plan) -> Method:
        """``method`` itself (S steps from noise), or its ``recovery_steps`` spread over the schedule."""
        if self.recovery_steps is None or self.recovery_steps >= method.num_steps:
            return method
        return warm_start(method, jnp.zeros_like(plan), self.recovery_steps, 0.0, renoise=True)

    def _solve(self, which, params, plan, key):
        t0 = time.perf_counter()
        out = jax.block_until_ready(self._solver(which)(params, jnp.asarray(plan), key))
        wall = time.perf_counter() - t0
        keep = ("decision", "feasible", "margin", "cost")
        res = {k: np.asarray(out[k]) for k in keep if k in out}
        if "margin" in res and np.isnan(res["margin"]):  # a NaN plan is the least feasible
            res["margin"] = np.asarray(-np.inf, res["margin"].dtype)
        if "history" in out:
            res["offset0"] = float(np.asarray(out["history"]["offset"])[0])
        return res, wall

    @property
    def _polishes(self) -> bool:
        return isinstance(self.method, MBD | MPPI | CEM)

    def _evaluations(self, which: str) -> int:
        if which == "first":
            m = self.initial_method or self.method
            return m.num_samples * m.num_steps
        if which == "warm":
            return self.method.num_samples * int(self.warm_steps)
        cold = min(self.recovery_steps or self.method.num_steps, self.method.num_steps)
        if which == "restore":
            polish = int(self.warm_steps or self.method.num_steps) if self._polishes else 0
            warm = 2 * polish if self.restore_from == "both" else 0  # the warm restoration and its polish
            return self.method.num_samples * (cold + polish + warm)
        return self.method.num_samples * cold

    def compile(self, measurement) -> None:
        """Compile every piece on ``measurement`` (so the episode's timings exclude compilation)."""
        params = self.task.params(measurement, 0)
        plan = np.zeros(self.task.decision_shape, np.float32)
        key = jax.random.PRNGKey(0)
        pieces = ("first", "check") + (("warm",) if self.warm_steps and not self.open_loop else ())
        if self.shield and self.restore:
            pieces += ("restore",)
        if not self.open_loop:
            pieces += ("cold",)  # a replan while no feasible plan is held
        for which in dict.fromkeys(pieces):
            self._solve(which, params, plan, key)
        jax.block_until_ready(jax.random.fold_in(key, 1))  # the loop's per-tick keys

    def _first_plan(self, params, base_key) -> tuple[dict, float, list, int]:
        """The best of ``first_restarts`` cold solves: (result, wall s, candidates, index)."""
        zero = np.zeros(tuple(self.task.decision_shape), np.float32)
        results, wall, candidates = [], 0.0, []
        for i in range(self.first_restarts):
            key = jax.random.fold_in(base_key, 0 if i == 0 else _RESTART_KEY + i)
            res, s = self._solve("first", params, zero, key)
            wall += s
            cost, margin = float(res["cost"]), float(res["margin"])
            ok = bool(res["feasible"]) and margin >= 0 and math.isfinite(cost)
            candidates.append((cost, margin, ok))
            results.append(res)
        costs, margins, feasible = (np.asarray(c) for c in zip(*candidates, strict=True))
        pick = int(_best_candidate(feasible, margins, costs, xp=np))  # NumPy: nothing compiles in the loop
        return results[pick], wall, candidates, pick

    # -- the loop -------------------------------------------------------------
    def run(self, plant, steps: int, seed: int = 0, progress: Callable | None = None) -> Episode:
        """Run one episode of ``steps`` control steps on ``plant`` (the hold's included); the first
        plan is made at rest, or after the ``hold_steps``."""
        if not _is_positive_int(steps):
            raise ValueError(f"steps must be a positive integer, got {steps!r}")
        base_key = jax.random.PRNGKey(int(seed))
        reset, observe = getattr(self.task, "reset", None), getattr(self.task, "observe", None)
        if reset is not None:
            reset()
        shape = tuple(self.task.decision_shape)
        hold = int(self.hold_steps)
        if hold >= steps:
            raise ValueError(f"hold_steps ({hold}) must be < the episode's steps ({steps}); shorten the hold")
        ticks, states, clear = [], [], []

        def execute(t, action, status, offset=0.0, solve_s=0.0, backup_used=False, margin=math.nan):
            """Log tick ``t`` with the plant's state and true clearance, then apply ``action``."""
            state = np.asarray(plant.state(), np.float64)
            c = float(plant.clearance())
            ticks.append(
                Tick(
                    t=t,
                    state=state.tolist(),
                    action=action.tolist(),
                    clearance=c,
                    offset=float(offset),
                    solve_s=float(solve_s),
                    backup_used=bool(backup_used),
                    status=status,
                    margin=float(margin),
                )
            )
            states.append(state)
            clear.append(c)
            plant.step(action)
            if observe is not None:
                observe(action)
            if progress is not None:
                progress(t)

        hold_action = np.asarray(self.task.action(np.zeros(shape[1:], np.float32)), np.float64)
        t_hold = time.perf_counter()
        for t in range(hold):  # the hold: measure (the task's estimates run), execute the hold action
            self.task.params(plant.measure(), t)
            execute(t, hold_action, "hold")
        hold_wall = time.perf_counter() - t_hold
        params = self.task.params(plant.measure(), hold)
        first, first_s, candidates, pick = self._first_plan(params, base_key)
        plan = first["decision"].astype(np.float32)
        margin = float(first["margin"])
        restorations, first_evaluations = 0, self._evaluations("first") * self.first_restarts
        if margin < 0 and self.shield and self.restore and not self.open_loop:  # at rest, before the episode
            rest, rest_s = self._solve("restore", params, plan, jax.random.fold_in(base_key, 1_000_000))
            restorations += 1
            first_s += rest_s
            first_evaluations += self._evaluations("restore")
            if float(rest["margin"]) > margin:
                plan, margin = rest["decision"].astype(np.float32), float(rest["margin"])
        offset_c = first.get("offset0", 0.0)
        tracking = self.track and not self.open_loop
        feedback = self.task.feedback(params, plan) if tracking else None  # made at rest, untimed
        law_start = 0  # the law's row of ``plan``'s first row (a kept backup runs on through its law)

        def check_backup(params, shifted):
            """The executed plan's remainder from the measured state: its model cost and margin.
            With tracking, executed through its law in the model (what the plant will be given)."""
            if feedback is None:
                return self._solve("check", params, shifted, base_key)
            t0 = time.perf_counter()
            cost, margin = self.task.check_feedback(params, feedback, law_start + index)
            return {"cost": cost, "margin": margin}, time.perf_counter() - t0

        index = 0  # row of ``plan`` applied next
        backup_used = False
        pending = None  # real time: (plan, activate_at, row, margin, backup_used, offset, (law, law_start))
        replans = backups = unsafe = evaluations = cold_replans = 0
        replan_wall = 0.0
        replan_kind = "warm" if self.warm_steps else "cold"
        dt = float(plant.dt)
        t_loop = time.perf_counter()
        for t in range(hold, steps):
            status, solve_s, measurement = "follow", 0.0, None
            if pending is not None and t >= pending[1]:
                plan, _, index, margin, backup_used, offset_c, (feedback, law_start) = pending
                pending = None
            since = t - hold  # steps since the first plan
            if not self.open_loop and since > 0 and since % self.replan_every == 0 and pending is None:
                measurement = plant.measure()
                params = self.task.params(measurement, t)
                shifted = shift_plan(plan, index, "zeros")  # the backup: the rest of the plan, then hold
                guess = shift_plan(plan, index, self.pad)  # the warm start
                # warm only from a plan that was feasible; otherwise a cold solve (recovery)
                kind = replan_kind if margin >= 0 else "cold"
                new, solve_s = self._solve(kind, params, guess, jax.random.fold_in(base_key, t))
                replans += 1
                cold_replans += int(kind == "cold")
                evaluations += self._evaluations(kind)
                replan_wall += solve_s
                new_plan, new_margin, new_off = new["decision"].astype(np.float32), float(new["margin"]), 0.0
                new_off = new.get("offset0", 0.0)
                use_backup = False
                if self.shield and not (bool(new["feasible"]) and new_margin >= 0):
                    chk, chk_s = check_backup(params, shifted)
                    solve_s += chk_s
                    replan_wall += chk_s
                    old_margin = float(chk["margin"])
                    if old_margin >= 0 or old_margin > new_margin:
                        use_backup = True
                        new_plan, new_margin = shifted, old_margin
                    status = "backup" if old_margin >= 0 else "unsafe"
                    backups += int(use_backup and old_margin >= 0)
                    if old_margin < 0 and self.restore:
                        # feasibility restoration (from noise), then a warm solve from its plan
                        key = jax.random.fold_in(base_key, 1_000_000 + t)
                        rest, rest_s = self._solve("restore", params, new_plan, key)
                        restorations += 1
                        evaluations += self._evaluations("restore")
                        solve_s += rest_s
                        replan_wall += rest_s
                        if float(rest["margin"]) > new_margin:
                            new_plan, new_margin = rest["decision"].astype(np.float32), float(rest["margin"])
                            use_backup = False
                        if new_margin >= 0:
                            status = "restored"
                    unsafe += int(new_margin < 0)
                else:
                    status = "plan"
                    keep_rule = self.keep_better or self.keep_feasible
                    if self.shield and keep_rule:  # the executed plan's remainder may stay
                        chk, chk_s = check_backup(params, shifted)
                        solve_s += chk_s
                        replan_wall += chk_s
                        cheaper = float(chk["cost"]) < float(new["cost"])
                        if float(chk["margin"]) >= 0 and (self.keep_feasible or cheaper):
                            new_plan, new_margin, use_backup = shifted, float(chk["margin"]), True
                            status = "kept"
                new_feedback, new_law_start = None, 0
                if tracking and use_backup:  # the backup runs on through its own law
                    new_feedback, new_law_start = feedback, law_start + index
                elif tracking:
                    t0 = time.perf_counter()
                    new_feedback = self.task.feedback(params, new_plan)
                    law_s = time.perf_counter() - t0
                    solve_s += law_s
                    replan_wall += law_s
                delay = math.ceil(solve_s / dt) if self.realtime else 0
                if delay == 0:
                    plan, index, margin, backup_used, offset_c = new_plan, 0, new_margin, use_backup, new_off
                    feedback, law_start = new_feedback, new_law_start
                else:
                    # the new plan was made for the state at t; apply it from row ``delay`` at t + delay
                    row0 = min(delay, shape[0])
                    law = (new_feedback, new_law_start)
                    pending = (new_plan, t + delay, row0, new_margin, use_backup, new_off, law)
            if feedback is not None:
                if measurement is None:  # a replan's tick reuses its measurement
                    measurement = plant.measure()
                action = np.asarray(feedback.action(law_start + index, measurement), np.float64)
            else:
                row = plan[index] if index < shape[0] else np.zeros(shape[1:], np.float32)
                action = np.asarray(self.task.action(row), np.float64)
            index += 1
            execute(t, action, status, offset_c, solve_s, backup_used, margin)
        loop_wall = time.perf_counter() - t_loop
        states.append(np.asarray(plant.state(), np.float64))
        clear.append(float(plant.clearance()))
        return Episode(
            ticks=ticks,
            states=np.asarray(states),
            clearance=np.asarray(clear),
            replans=replans,
            cold_replans=cold_replans,
            restorations=restorations,
            backups=backups,
            unsafe=unsafe,
            evaluations=evaluations,
            first_evaluations=first_evaluations,
            first_solve_s=first_s,
            loop_wall_s=loop_wall,
            simulated_s=(steps - hold) * dt,
            replan_wall_s=replan_wall,
            first_feasible=bool(first["feasible"]),
            first_candidates=candidates,
            first_pick=pick,
            hold_steps=hold,
            hold_wall_s=hold_wall,
            tracked=tracking,
        )


def tick_dicts(episode: Episode) -> list[dict]:
    """The tick log as plain dicts (JSON-ready)."""
    return [dataclasses.asdict(t) for t in episode.ticks]


__all__ = [
    "Controller",
    "Episode",
    "Restoration",
    "Tick",
    "WarmStart",
    "warm_start",
    "shift_plan",
    "tick_dicts",
]
