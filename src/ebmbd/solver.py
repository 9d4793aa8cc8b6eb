"""``solve`` and ``solve_batch``: the single loop every method runs in.

The loop is one ``jax.lax.scan`` over reverse steps, jitted once per
(problem, method, batch size) and cached. Each step: draw samples (method
hook), evaluate them in one batch (problem/backend), treat NaN rows as dead,
update the method state (hook), record the history, and remember the best
feasible sample seen in the last ``fallback_window`` of the steps. A last pass
through the loop evaluates the final iterate and that sample in the sample batch,
so the compiled solve holds the problem's evaluation once (:func:`step_fn`).

Output rule (a documented deviation from the paper, which returns the
weighted-mean iterate unconditionally): return the final iterate if it is
feasible; otherwise the lowest-cost feasible sample evaluated in the last
``fallback_window`` fraction of steps (10 % by default); otherwise the
(infeasible) final iterate with ``feasible=False``. With
``output_rule="lowest-cost"`` on the method, a feasible iterate is also
replaced by that sample when the sample costs less (status 3). On a non-convex feasible
set the weighted mean of feasible samples can be infeasible; this rule never
returns something less feasible than the mean, and ``feasible``/``margin`` are
recomputed on the returned decision, never copied from an earlier estimate.
"""

from __future__ import annotations

import math
import time
import weakref
from collections.abc import Iterable
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ebmbd._devices import compiler_options
from ebmbd.barriers import aggregate_margin
from ebmbd.methods.base import DirectSolver, Method, feasible_mask
from ebmbd.problems import Evaluation
from ebmbd.result import (
    STATUS_FALLBACK_SAMPLE,
    STATUS_INFEASIBLE,
    STATUS_ITERATE,
    STATUS_LOWER_COST_SAMPLE,
    STATUS_TEXT,
    History,
    SolveResult,
)

_HISTORY_FIELDS = (
    "alive_fraction",
    "feasible_fraction",
    "nan_fraction",
    "best_cost",
    "mean_cost",
    "offset",
    "hardness",
)


def sanitize(evaluation: Evaluation) -> tuple[Evaluation, jnp.ndarray]:
    """Rows with a NaN cost or constraint become dead (cost +inf, g = -inf)."""
    nan = jnp.isnan(evaluation.cost) | jnp.any(jnp.isnan(evaluation.constraints), axis=-1)
    cost = jnp.where(nan, jnp.inf, evaluation.cost)
    cons = jnp.where(nan[:, None], -jnp.inf, evaluation.constraints)
    return Evaluation(cost, cons), nan


def _masked_mean(values, mask):
    n = jnp.sum(mask)
    return jnp.where(n > 0, jnp.sum(jnp.where(mask, values, 0.0)) / jnp.maximum(n, 1), jnp.nan)


def output_rule(
    iterate_cost, iterate_margin, sample_cost, sample_margin, have_sample, rule: str = "iterate"
) -> tuple[jnp.ndarray, jnp.ndarray, jnp.ndarray]:
    """The output rule: which of the final iterate and the best late sample is returned.

    Pure and traceable. Costs and aggregated margins are scalars recomputed on the two
    candidates; ``have_sample`` says whether a feasible sample was seen in the
    fallback window at all. ``rule`` is the method's ``output_rule``.

    Returns ``(use_sample, feasible, status)``: whether the sample is returned,
    whether the returned candidate is feasible (margin >= 0, finite cost), and its
    status code (``ebmbd.result.STATUS_*``).
    """
    iterate_feasible = (iterate_margin >= 0) & jnp.isfinite(iterate_cost)
    use_sample = ~iterate_feasible & have_sample
    if rule == "lowest-cost":
        use_sample = use_sample | (iterate_feasible & have_sample & (sample_cost < iterate_cost))
    cost = jnp.where(use_sample, sample_cost, iterate_cost)
    margin = jnp.where(use_sample, sample_margin, iterate_margin)
    feasible = (margin >= 0) & jnp.isfinite(cost)
    status = jnp.where(
        feasible,
        jnp.where(
            use_sample,
            jnp.where(iterate_feasible, STATUS_LOWER_COST_SAMPLE, STATUS_FALLBACK_SAMPLE),
            STATUS_ITERATE,
        ),
        STATUS_INFEASIBLE,
    )
    return use_sample, feasible, status


def step_fn(problem, method: Method, window_start: int, diagnostics: bool = False):
    """One iteration of the solver's ``jax.lax.scan``: a reverse step, or the final pass.

    Iterations k = 0..S-1 are the reverse steps, k = S (S = ``method.num_steps``) is the
    final pass. The carry is ``(state, key, best_cost, best_x)``: the method's state, the
    random key, and the lowest cost and decision of the feasible samples seen from step
    ``window_start`` on. A reverse step draws samples, evaluates them, marks NaN rows dead,
    updates the method state and returns one history record. The final pass puts the final
    iterate and ``best_x`` in rows 0 and 1 of the sample batch (the other rows copy row 0),
    evaluates the batch and leaves the carry as it was; its history record is zeros, which
    :func:`run` drops. Every record also holds ``final_pair``, the cost (2,), constraints
    (2, K) and NaN flags (2,) of the batch's first two rows, which :func:`run` reads from
    the final pass. So the compiled solve holds the problem's evaluation at one call site,
    and XLA compiles it once, not once per call. With fewer than 2 samples a step there is
    no final pass (no ``final_pair``).

    Where the problem has ``evaluate_live(decisions, dead_below)`` and the method a
    ``dead_threshold`` for the step, the samples are evaluated with it, ``dead_below`` one
    level per row: the problem may stop simulating a sample once it is dead for good (weight
    exactly 0, nothing reads it), so the step's result is the same as with ``evaluate`` (to
    the float rounding of a differently compiled evaluation). Such a sample's cost is not that
    of its full trajectory, and a NaN after its death is not seen (``nan_fraction``). In the
    final pass rows 0 and 1 get ``-inf`` (evaluated in full) and the copies ``+inf`` (never
    read: the problem need not simulate them at all).
    """
    shape = tuple(problem.decision_shape)
    num_steps = method.num_steps
    live = getattr(problem, "evaluate_live", None)

    def reverse_step(carry, k, samples, ev, nan):
        state, key, best_cost, best_x = carry
        offset, hardness = method.relaxation(state, k)
        feasible = feasible_mask(ev)

        cand = jnp.where(feasible & (k >= window_start), ev.cost, jnp.inf)
        i = jnp.argmin(cand)
        better = cand[i] < best_cost
        best_cost = jnp.where(better, cand[i], best_cost)
        best_x = jnp.where(better, samples[i], best_x)

        state, alive = method.step(state, k, samples, ev, problem)
        alive = alive & ~nan
        rec = {
            "alive_fraction": jnp.mean(alive),
            "feasible_fraction": jnp.mean(feasible),
            "nan_fraction": jnp.mean(nan),
            "best_cost": jnp.min(jnp.where(alive, ev.cost, jnp.inf)),
            "mean_cost": _masked_mean(ev.cost, alive),
            "offset": offset,
            "hardness": hardness,
            "nan_count": jnp.sum(nan),
        }
        if diagnostics:
            x = method.iterate(state)
            it, _ = sanitize(problem.evaluate(x[None]))
            rec["iterate_margin"] = aggregate_margin(it.constraints)[0]
            rec["iterate_cost"] = it.cost[0]
            rec["iterates"] = x
        return (state, key, best_cost, best_x), rec

    def evaluate(state, k, samples, final_pass):
        threshold = method.dead_threshold(state, k) if live is not None else None
        if threshold is None:
            return sanitize(problem.evaluate(samples))
        level = jnp.broadcast_to(jnp.asarray(threshold), samples.shape[:1])
        if final_pass is not None:
            copies = jnp.arange(samples.shape[0]) >= 2
            level = jnp.where(final_pass, jnp.where(copies, jnp.inf, -jnp.inf).astype(level.dtype), level)
        return sanitize(live(samples, level))

    def body(carry, k):
        state, key, best_cost, best_x = carry
        key, sample_key = jax.random.split(key)
        carry = (state, key, best_cost, best_x)

        def draw():
            return method.sample(state, k, sample_key, shape)

        struct = jax.eval_shape(draw)
        if struct.shape[0] < 2:  # no room for the final pair: ``run`` evaluates it after the loop
            samples = draw()
            ev, nan = evaluate(state, k, samples, None)
            return reverse_step(carry, k, samples, ev, nan)
        last = k == num_steps

        def pack():
            rows = jnp.broadcast_to(method.iterate(state).astype(struct.dtype), struct.shape)
            return rows.at[1].set(best_x.astype(struct.dtype))

        samples = jax.lax.cond(last, pack, draw)
        ev, nan = evaluate(state, k, samples, last)

        def step(carry):
            return reverse_step(carry, k, samples, ev, nan)

        def finish(carry):
            return carry, jax.tree.map(jnp.zeros_like, jax.eval_shape(lambda c: step(c)[1], carry))

        carry, rec = jax.lax.cond(last, finish, step, carry)
        rec["final_pair"] = (ev.cost[:2], ev.constraints[:2], nan[:2])
        return carry, rec

    return body


def run(problem, method: Method, key, diagnostics: bool = False):
    """The reverse process for one seed; pure and traceable. Returns a dict of arrays.

    One ``jax.lax.scan`` of S + 1 iterations (:func:`step_fn`): the S reverse steps and the
    final pass, which evaluates the final iterate and the best late sample at the loop's own
    call site of the evaluation. With fewer than 2 samples a step the scan has the S steps
    and the final pair is evaluated after it.
    """
    shape = tuple(problem.decision_shape)
    num_steps = method.num_steps
    window_start = num_steps - max(1, math.ceil(method.fallback_window * num_steps))
    key, init_key = jax.random.split(key)
    state = method.init(shape, init_key)
    dtype = method.iterate(state).dtype

    body = step_fn(problem, method, window_start, diagnostics)
    init = (state, key, jnp.asarray(jnp.inf, dtype), jnp.zeros(shape, dtype))
    rows = jax.eval_shape(lambda: method.sample(state, jnp.asarray(0), key, shape)).shape[0]
    final_pass = rows >= 2
    (state, _, best_cost, best_x), hist = jax.lax.scan(body, init, jnp.arange(num_steps + final_pass))

    final = method.iterate(state)
    if final_pass:
        cost, constraints, final_nan = (a[-1] for a in hist.pop("final_pair"))
        hist = jax.tree.map(lambda a: a[:num_steps], hist)
    else:
        ev, final_nan = sanitize(problem.evaluate(jnp.stack([final, best_x])))
        cost, constraints = ev
    margins = aggregate_margin(constraints)
    use_best, feasible, status = output_rule(
        cost[0], margins[0], cost[1], margins[1], jnp.isfinite(best_cost), method.output_rule
    )
    pick = jnp.where(use_best, 1, 0)
    decision = jnp.where(use_best, best_x, final)
    out = {
        "decision": decision,
        "cost": cost[pick],
        "margin": margins[pick],
        "feasible": feasible,
        "iterate_feasible": (margins[0] >= 0) & jnp.isfinite(cost[0]),
        "status": status,
        "nan_count": jnp.sum(hist.pop("nan_count")),
        "dead_steps": jnp.sum(hist["alive_fraction"] == 0),
        "decision_nan": final_nan[pick],
        "history": hist,
        "outputs": problem.outputs(decision),
    }
    return out


class _CompileCache:
    """Compiled solves per problem, held through weak references to the problem.

    ``weak[problem][(method, num_seeds, diagnostics)] = (compiled, sharding, batch)``:
    when the problem is garbage-collected its compiled programs go with it. A
    problem that cannot be weakly referenced or hashed is held strongly in
    ``strong``, keyed by ``id`` (freed by :func:`clear_cache`). Iterating yields one
    ``(id(problem), method, num_seeds, diagnostics)`` per entry.
    """

    def __init__(self) -> None:
        self.weak: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
        self.strong: dict = {}

    def get(self, problem, key):
        try:
            return self.weak.get(problem, {}).get(key)
        except TypeError:
            hit = self.strong.get((id(problem), key))
            return hit[1] if hit is not None and hit[0] is problem else None

    def put(self, problem, key, value) -> None:
        try:
            self.weak.setdefault(problem, {})[key] = value
        except TypeError:
            self.strong[(id(problem), key)] = (problem, value)

    def clear(self) -> None:
        self.weak.clear()
        self.strong.clear()

    def __iter__(self):
        for problem, programs in list(self.weak.items()):
            for key in programs:
                yield (id(problem), *key)
        for pid, key in list(self.strong):
            yield (pid, *key)

    def __len__(self) -> int:
        return sum(len(v) for v in list(self.weak.values())) + len(self.strong)


_CACHE = _CompileCache()


def clear_cache() -> None:
    """Drop every compiled solve; the next ``solve``/``solve_batch`` compiles again."""
    _CACHE.clear()


def _calls_host(fn, arg) -> bool:
    """Whether tracing ``fn(arg)`` hits a host callback (native MuJoCo, SLSQP projections)."""
    return "callback" in str(jax.make_jaxpr(fn)(arg))


def batch_devices(problem, method: Method, host_callbacks: bool) -> list:
    """CPU devices a batch is sharded over: all of them for pure-JAX problems and methods.

    XLA runs one CPU computation on one thread, so a batch of seeds is split
    across the host devices (``ebmbd`` asks JAX for one per core at import,
    see ``ebmbd._devices``). Computations that call back into host code
    (native MuJoCo rollouts, SLSQP projections) manage their own threads and
    run on one device: a callback that itself runs JAX would otherwise wait on
    the other device's collective and deadlock.
    """
    if host_callbacks:
        return jax.devices()[:1]
    devices = jax.devices()
    return devices if devices[0].platform == "cpu" else devices[:1]


#: Samples of one chunk of seeds on a CPU, in bytes: about one core's L2 cache. A device whose
#: seeds' samples exceed 4 such budgets solves them a chunk at a time (``seed_chunks``).
CPU_CHUNK_BYTES = 1 << 20


def seed_chunks(
    problem, method: Method, per_device: int, platform: str, host_callbacks: bool
) -> tuple[int, int]:
    """``(chunks, chunk)``: how one device's ``per_device`` seeds are solved, ``chunks`` in turn.

    A vmapped solve of many seeds passes every step's (seeds, N, *decision_shape) samples and
    their rollouts through memory as whole arrays; on a CPU those of a few seeds stay in a
    core's cache, those of 25 do not. So on a CPU the seeds run as a loop over chunks of about
    :data:`CPU_CHUNK_BYTES` of samples at most, each chunk vmapped (``benchmarks/seed_chunks.py``
    measures it): the largest such chunk that pads ``per_device`` by at most 10 %, where the
    device's whole batch holds more than 4 such budgets (below that, on the Table I task at 175
    samples x 25 seeds, the loop cost 3-7 % more than it saved). Each seed's
    computation is unchanged; only XLA's compilation of it for another batch shape may round
    differently. GPUs, and problems that call back into host code (whose own threads want the
    whole batch), get one chunk.
    """
    if platform != "cpu" or host_callbacks or per_device <= 1:
        return 1, per_device
    itemsize = jnp.dtype(jnp.result_type(float)).itemsize
    seed_bytes = method.num_samples * math.prod(problem.decision_shape) * itemsize
    if per_device * seed_bytes <= 4 * CPU_CHUNK_BYTES:  # a loop over small chunks costs more than it saves
        return 1, per_device
    for chunk in range(max(1, min(per_device, CPU_CHUNK_BYTES // seed_bytes)), 0, -1):
        chunks = -(-per_device // chunk)
        if chunks * chunk - per_device <= per_device // 10:  # at most 10 % of padding seeds
            return chunks, chunk
    return per_device, 1


def _chunked_vmap(fn, chunks: int, chunk: int):
    """``jax.vmap(fn)`` over ``chunks * chunk`` keys, evaluated as a loop over ``chunks`` vmaps."""
    batched = jax.vmap(fn)
    if chunks == 1:
        return batched

    def looped(keys):
        out = jax.lax.map(batched, keys.reshape(chunks, chunk, *keys.shape[1:]))
        return jax.tree.map(lambda a: a.reshape(chunks * chunk, *a.shape[2:]), out)

    return looped


def _compiled(problem, method: Method, num_seeds: int | None, diagnostics: bool):
    """AOT-compiled solve for ``num_seeds`` keys (None: a single unbatched key).

    Returns ``(fn, compile_s, sharding, batch)``: the batch is padded to ``batch`` keys, a
    multiple of the device count and of the chunks (:func:`seed_chunks`); the padding is dropped.
    """
    cache_key = (method, num_seeds, diagnostics)
    hit = _CACHE.get(problem, cache_key)
    if hit is not None:
        return hit[0], 0.0, hit[1], hit[2]
    fn = partial(run, problem, method, diagnostics=diagnostics)
    sharding, batch = None, num_seeds
    if num_seeds is not None:
        host = _calls_host(fn, _keys([0])[0])
        devices = batch_devices(problem, method, host)
        per_device = -(-num_seeds // len(devices))
        chunks, chunk = seed_chunks(problem, method, per_device, devices[0].platform, host)
        batch = len(devices) * chunks * chunk
        fn = _chunked_vmap(fn, chunks, chunk)
        if len(devices) > 1:
            from jax.sharding import Mesh, NamedSharding, PartitionSpec

            mesh = Mesh(np.array(devices), ("seed",))
            sharding = NamedSharding(mesh, PartitionSpec("seed"))
            if chunks > 1:  # each device maps over its own chunks
                spec = PartitionSpec("seed")
                fn = jax.shard_map(fn, mesh=mesh, in_specs=spec, out_specs=spec, check_vma=False)
    keys = _keys([0] * (batch or 1))
    arg = keys if num_seeds is not None else keys[0]
    t0 = time.perf_counter()
    jitted = jax.jit(fn) if sharding is None else jax.jit(fn, in_shardings=sharding)
    compiled = jitted.lower(arg).compile(compiler_options=compiler_options(problem) or None)
    compile_s = time.perf_counter() - t0
    _CACHE.put(problem, cache_key, (compiled, sharding, batch))
    return compiled, compile_s, sharding, batch


def _keys(seeds) -> jnp.ndarray:
    return jnp.stack([jax.random.PRNGKey(int(s)) for s in seeds])


def _check(problem, method) -> None:
    from ebmbd._devices import check_environment

    check_environment()
    if not isinstance(method, Method):
        raise TypeError(
            f"method must be an ebmbd method such as ebmbd.EBMBD(...), got {type(method).__name__}"
        )
    for attr in ("decision_shape", "evaluate", "outputs"):
        if not hasattr(problem, attr):
            raise TypeError(
                f"problem must be an ebmbd.TrajectoryProblem, ebmbd.Problem or an environment "
                f"problem; {type(problem).__name__} has no {attr!r}"
            )
    check = getattr(method, "check_problem", None)
    if check is not None:
        check(problem)


def _seed_int(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
        raise TypeError(f"seeds must be integers, got {seed!r}")
    if not 0 <= int(seed) < 2**32:
        raise ValueError(f"seeds must be in [0, 2**32), got {seed}")
    return int(seed)


def _seed_list(seeds) -> list[int]:
    if isinstance(seeds, int | np.integer | str | bytes) or not isinstance(seeds, Iterable):
        raise TypeError(
            f"seeds must be an iterable of integers such as range({seeds!r}) or [0, 1, 2], "
            f"got {type(seeds).__name__} {seeds!r}"
        )
    return [_seed_int(s) for s in seeds]


def _message(
    status: int,
    margin: float,
    nan_count: int,
    dead_steps: int,
    num_steps: int,
    decision_nan: bool = False,
    cost: float | None = None,
) -> str:
    text = STATUS_TEXT[int(status)]
    if status == STATUS_INFEASIBLE:
        text += f"; returned the final iterate with margin {margin:.4g}"
        if cost is not None and math.isinf(cost) and not decision_nan:
            text += (
                f"; its cost is {cost} (the cost overflowed, or the cost function returned inf), and no "
                "sample with an infinite cost counts as feasible: rescale the cost"
            )
    notes = []
    if decision_nan:
        notes.append("the returned decision itself evaluates to NaN, reported as cost inf and margin -inf")
    if nan_count:
        notes.append(f"{nan_count} sample evaluations were NaN and were treated as dead")
    if dead_steps:
        notes.append(f"every sample was dead in {dead_steps} of {num_steps} steps")
    return text + ("" if not notes else " (" + "; ".join(notes) + ")")


def _to_result(out, seeds, runtime, compile_s, num_steps, batch: bool) -> SolveResult:
    out = jax.tree.map(np.asarray, out)
    hist = out["history"]
    history = History(
        **{k: hist[k] for k in _HISTORY_FIELDS},
        iterate_margin=hist.get("iterate_margin"),
        iterate_cost=hist.get("iterate_cost"),
        iterates=hist.get("iterates"),
    )
    outputs = dict(out["outputs"])
    named = {k: outputs.pop(k, None) for k in ("actions", "states", "x")}
    status = out["status"]
    if batch:
        cols = (status, out["margin"], out["nan_count"], out["dead_steps"], out["decision_nan"], out["cost"])
        message = [
            _message(s, m, n, d, num_steps, bool(dn), float(c))
            for s, m, n, d, dn, c in zip(*cols, strict=True)
        ]
    else:
        message = _message(
            status,
            out["margin"],
            out["nan_count"],
            out["dead_steps"],
            num_steps,
            bool(out["decision_nan"]),
            float(out["cost"]),
        )
    return SolveResult(
        decision=out["decision"],
        cost=out["cost"],
        margin=out["margin"],
        feasible=out["feasible"],
        status=status,
        message=message,
        iterate_feasible=out["iterate_feasible"],
        runtime_s=runtime,
        compile_s=compile_s,
        seed=seeds,
        history=history,
        nan_count=out["nan_count"],
        dead_steps=out["dead_steps"],
        extras=outputs,
        **named,
    )


def solve(problem, method: Method | DirectSolver, seed: int = 0, *, diagnostics: bool = False) -> SolveResult:
    """Solve ``problem`` with ``method`` from one seed.

    Args:
        problem: a ``TrajectoryProblem``, ``Problem`` or environment problem.
        method: a sampling method (``MBD``, ``EBMBD``, ``ProjectedMBD``, ``DPCCMBD``, ``MPPI``,
            ``CEM``, any :class:`~ebmbd.methods.base.Method`), or a solver with its own
            entry points (:class:`~ebmbd.methods.base.DirectSolver`, e.g. ``DirectNLP``).
        seed: integer seed; the same seed gives the same result.
        diagnostics: also record the iterate's cost, margin and value at every step
            (one extra evaluation per step).
    """
    if not isinstance(method, Method) and isinstance(method, DirectSolver):  # no sampling loop
        return method.solve(problem, _seed_int(seed))
    _check(problem, method)
    seed = _seed_int(seed)
    fn, compile_s, _, _ = _compiled(problem, method, None, diagnostics)
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(_keys([seed])[0]))
    runtime = time.perf_counter() - t0
    return _to_result(out, seed, runtime, compile_s, method.num_steps, batch=False)


def solve_batch(
    problem, method: Method | DirectSolver, seeds: Iterable[int] = range(8), *, diagnostics: bool = False
) -> SolveResult:
    """Solve from many seeds at once, vectorised over seeds with one compilation.

    Every field of the result has a leading seed axis; ``runtime_s`` is the
    batch's wall time divided by the number of seeds (time per trajectory).
    """
    seeds = _seed_list(seeds)
    if not isinstance(method, Method) and isinstance(method, DirectSolver):  # one solve per seed
        return method.solve_batch(problem, seeds)
    _check(problem, method)
    if not seeds:
        raise ValueError("seeds is empty; pass at least one seed, e.g. seeds=range(10)")
    fn, compile_s, sharding, batch = _compiled(problem, method, len(seeds), diagnostics)
    padded = seeds + [seeds[-1]] * (batch - len(seeds))
    keys = _keys(padded)
    if sharding is not None:
        keys = jax.device_put(keys, sharding)
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(keys))
    per = (time.perf_counter() - t0) / len(seeds)
    if len(padded) != len(seeds):
        out = jax.tree.map(lambda a: a[: len(seeds)], out)
    return _to_result(
        out, np.asarray(seeds), np.full(len(seeds), per), compile_s, method.num_steps, batch=True
    )
