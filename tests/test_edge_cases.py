"""Wrong answers that must not happen: a constraint that never binds, bool and integer
constraints, a cost that overflows, a single diffusion step."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest
from problems import point_problem

import ebmbd
from ebmbd.barriers import AdaptiveBarrier, EmergingBarrier, barrier_cost

SIZE = dict(num_samples=32, num_steps=10)


NEVER_BINDS = {
    "none": None,
    "inf": lambda x: jnp.inf,
    "empty": lambda x: jnp.zeros((0,)),
    "inf-vector": lambda x: jnp.full((2,), jnp.inf),
}
BARRIERS = {
    "fixed-min": EmergingBarrier(),
    "fixed-sum": EmergingBarrier(aggregation="sum"),
    "adaptive-min": AdaptiveBarrier(),
}


def test_barrier_is_zero_where_g_is_inf_and_for_an_empty_constraint():
    for agg in ("min", "sum"):
        g = jnp.array([[jnp.inf, jnp.inf], [jnp.inf, 2.0], [0.5, 2.0]])
        b = np.asarray(barrier_cost(g, 0.1, 1.0, agg))
        assert b[0] == 0.0, "g = +inf everywhere: no barrier"
        assert np.all(np.isfinite(b))
        assert np.asarray(barrier_cost(jnp.zeros((3, 0)), 0.1, 1.0, agg)).tolist() == [0.0] * 3
    # "sum": an entry at +inf adds nothing, the finite entries keep their terms
    sum_b = barrier_cost(jnp.array([[jnp.inf, 2.0]]), 0.0, 1.0, "sum")
    assert float(sum_b[0]) == pytest.approx(-np.log(2.0))


# "inf" in the default run; the other forms take the same code path after validation
@pytest.mark.parametrize(
    "cname", [c if c == "inf" else pytest.param(c, marks=pytest.mark.slow) for c in NEVER_BINDS]
)
def test_a_constraint_that_never_binds_gives_eb_mbd_the_mbd_answer(cname):
    """With no constraint, an empty one or g = +inf, EB-MBD equals MBD on the same seed, bit for bit."""
    problem = point_problem(NEVER_BINDS[cname])
    mbd = ebmbd.solve(problem, ebmbd.MBD(**SIZE), seed=3)
    assert mbd.feasible and mbd.status == 0
    for bname, barrier in BARRIERS.items():
        # MBD's own temperature and output rule, so that only the barrier differs
        same = dict(temperature=0.01, fallback_window=0.1, output_rule="iterate")
        eb = ebmbd.solve(problem, ebmbd.EBMBD(**SIZE, **same, barrier=barrier), seed=3)
        assert eb.status == 0 and bool(eb.feasible), (bname, eb.message)
        np.testing.assert_array_equal(eb.decision, mbd.decision, err_msg=f"{cname}, {bname}")
        assert float(eb.cost) == float(mbd.cost)
        assert float(np.min(eb.history.alive_fraction)) == 1.0, "no sample may die of a non-binding g"


@pytest.mark.slow
def test_an_inf_entry_beside_a_real_constraint_changes_nothing():
    real = point_problem(lambda x: 1.5 - x[1], horizon=8)
    padded = point_problem(lambda x: jnp.stack([1.5 - x[1], jnp.inf]), horizon=8)
    for barrier in BARRIERS.values():
        a = ebmbd.solve(real, ebmbd.EBMBD(**SIZE, barrier=barrier), seed=1)
        b = ebmbd.solve(padded, ebmbd.EBMBD(**SIZE, barrier=barrier), seed=1)
        np.testing.assert_allclose(a.decision, b.decision, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("kind", [ebmbd.TrajectoryProblem, ebmbd.Problem])
def test_bool_constraint_is_rejected_at_construction(kind):
    bad = lambda x: x[0] > 5.0  # noqa: E731
    with pytest.raises(
        TypeError, match=r"constraint must return real margins .* got bool .*return 5.0 - x\[0\]"
    ):
        if kind is ebmbd.Problem:
            ebmbd.Problem(cost=lambda x: jnp.sum(x**2), constraint=bad, dim=2)
        else:
            point_problem(bad)


def test_integer_constraint_margins_are_converted_exactly():
    r = ebmbd.solve(point_problem(lambda x: jnp.int32(-1), horizon=4), ebmbd.MBD(num_samples=8, num_steps=3))
    assert float(r.margin) == -1.0 and not r.feasible  # not INT_MIN = -2.1e9
    r = ebmbd.solve(point_problem(lambda x: jnp.int32(2), horizon=4), ebmbd.MBD(num_samples=8, num_steps=3))
    assert float(r.margin) == 2.0 and r.feasible
    p = ebmbd.Problem(cost=lambda x: jnp.sum(x**2), constraint=lambda x: jnp.array([3, 4], jnp.int32), dim=2)
    assert float(ebmbd.solve(p, ebmbd.MBD(num_samples=8, num_steps=3)).margin) == 3.0


def test_cost_overflow_is_said_in_the_message():
    problem = point_problem(
        lambda x: 5.0 - x[0], horizon=4, terminal_cost=lambda x: 1e30 * (1e30 + jnp.sum(x**2))
    )
    r = ebmbd.solve(problem, ebmbd.MBD(num_samples=8, num_steps=3))
    assert not r.feasible and np.isinf(r.cost)
    assert "its cost is inf (the cost overflowed, or the cost function returned inf)" in r.message
    assert "rescale the cost" in r.message


def test_one_step_offset_is_zero_on_its_last_and_only_step():
    assert float(EmergingBarrier(c_max=0.8).offset(0, 1)) == 0.0
    ab = AdaptiveBarrier()
    assert float(ab.params(ab.init_state(1), 0, 1)[0]) == 0.0
    r = ebmbd.solve(point_problem(lambda x: 5.0 - x[0], horizon=4), ebmbd.EBMBD(num_samples=8, num_steps=1))
    assert r.history.offset.tolist() == [0.0]
    # and S = 2 still runs from c_max to 0
    assert [float(EmergingBarrier(c_max=0.8).offset(k, 2)) for k in (0, 1)] == [pytest.approx(0.8), 0.0]
