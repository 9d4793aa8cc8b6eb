"""Where one step of the default EB-MBD goes on Table I: ``python benchmarks/default_step_parts.py``.

Times the parts of one reverse step of ``ebmbd.EBMBD(num_samples=N, num_steps=100)``
(N = ``--samples``, 350 by default) on the Table I task for ``--seeds`` seeds (default 25, one
CPU device's share of the 50-seed batch that ``solve_batch`` splits over two), each part as its
own jitted function vmapped over the seeds and compiled with the solver's XLA options, on a
mid-run state (step 30 of a run). Prints milliseconds per step for: drawing the samples (hash
noise), the batch evaluation, the augmented cost Ĵ, the spread-temperature weights, the weighted
mean, the AdaptiveBarrier update, the method's whole step, the solver's loop body, and a whole
solve divided by its S + 1 loop iterations. Parts timed alone fuse differently from the loop, so
they need not add up to it. Also prints a float32 sort of one step's N numbers per seed against
the integer-key sort of ``ebmbd.quantiles`` (where the version on the path has it). The same
total of rows in two shapes (``--seeds 8 --samples 350`` against ``--seeds 1 --samples 2800``)
shows which part grows faster than the samples. Run with ``EBMBD_CPU_DEVICES=1`` for one device.
"""

from __future__ import annotations

import argparse
import sys
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp

import ebmbd
from ebmbd.envs import obstacles2d
from ebmbd.problems import Evaluation
from ebmbd.solver import run, sanitize, step_fn

sys.path.insert(0, str(Path(__file__).parent))
from _timing import best_time, compiled_like_solver  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=25)
    p.add_argument("--repeats", type=int, default=10)
    p.add_argument("--samples", type=int, default=350, help="N of the default EBMBD")
    a = p.parse_args()
    problem = obstacles2d.problem()
    method = ebmbd.EBMBD(num_samples=a.samples, num_steps=100)
    shape = tuple(problem.decision_shape)
    keys = jnp.stack([jax.random.PRNGKey(i) for i in range(a.seeds)])
    k = jnp.asarray(30)
    body = step_fn(problem, method, 0)

    def state_after_30(key):
        init = (method.init(shape, key), key, jnp.float32(jnp.inf), jnp.zeros(shape))
        return jax.lax.scan(body, init, jnp.arange(30))[0]

    carry = jax.jit(jax.vmap(state_after_30))(keys)
    states = carry[0]
    samples = jax.vmap(lambda s, key: method.sample(s, k, key, shape))(states, keys)
    ev = jax.vmap(problem.evaluate)(samples)
    j_hat = jax.vmap(lambda s, c, g: method.augmented_cost(s, k, Evaluation(c, g)))(states, *ev)
    weights = jax.vmap(lambda s, c, g, j: method.weights(s, k, Evaluation(c, g), j))(states, *ev, j_hat)

    def ms(fn, *args) -> float:
        f = compiled_like_solver(problem, jax.vmap(fn), *args)
        return 1e3 * best_time(f, *args, repeats=a.repeats)

    parts = {
        "draw the samples (hash noise)": ms(lambda s, key: method.sample(s, k, key, shape), states, keys),
        "evaluate (rollout, cost, g) + NaN check": ms(lambda x: sanitize(problem.evaluate(x)), samples),
        "augmented cost J + b": ms(
            lambda s, c, g: method.augmented_cost(s, k, Evaluation(c, g)), states, *ev
        ),
        "weights (temperature 'spread')": ms(
            lambda s, c, g, j: method.weights(s, k, Evaluation(c, g), j), states, *ev, j_hat
        ),
        "weighted mean": ms(lambda w, x: jnp.tensordot(w, x, axes=1), weights, samples),
        "AdaptiveBarrier update": ms(
            lambda s, g, j: method.barrier.update(s.barrier, k, 100, g, jnp.mean(jnp.isfinite(j))),
            states,
            ev.constraints,
            j_hat,
        ),
        "the method's step (the three above and more)": ms(
            lambda s, x, c, g: method.step(s, k, x, Evaluation(c, g), problem), states, samples, *ev
        ),
        "the solver's loop body": ms(lambda c: body(c, k), carry),
    }
    solve = compiled_like_solver(problem, jax.vmap(partial(run, problem, method)), keys)
    parts["whole solve / (S + 1)"] = 1e3 * best_time(solve, keys, repeats=3) / (method.num_steps + 1)
    print(
        f"one reverse step of the default EBMBD, Table I, {a.seeds} seeds x {a.samples} samples, "
        f"{jax.devices()[0]}"
    )
    for name, t in parts.items():
        print(f"  {name:46s} {t:7.3f} ms")
    try:
        from ebmbd import quantiles
    except ImportError:  # a version of the library before ebmbd.quantiles
        return
    g = jnp.where(jnp.isnan(ev.constraints[..., 0]), -jnp.inf, ev.constraints[..., 0])
    t_float = ms(jnp.sort, g)
    t_int = ms(quantiles.sort, g)
    print(
        f"sort of {g.shape[0]} x {g.shape[1]} float32: jnp.sort {t_float:.3f} ms, "
        f"ebmbd.quantiles.sort {t_int:.3f} ms"
    )


if __name__ == "__main__":
    main()
