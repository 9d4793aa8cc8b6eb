"""AdaptiveBarrier: schedule mechanics, traceability, validation, and end-to-end solves."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ebmbd
from ebmbd import barriers
from ebmbd.barriers import CALIBRATION_OFFSET, AdaptiveBarrier, AdaptiveState

S = 20


def _cons(values):
    return jnp.asarray(values, jnp.float32)[:, None]


def test_first_step_is_calibration_then_c_max_from_quantile():
    b = AdaptiveBarrier(initial_alive=0.9)
    st = b.init_state(S)
    off, mu = b.params(st, 0, S)
    assert float(off) == CALIBRATION_OFFSET and float(mu) == b.mu
    g = -jnp.linspace(0.0, 1.0, 101)  # margins 0 .. -1
    st = b.update(st, 0, S, g[:, None], jnp.float32(1.0))
    # 90 % of these samples are alive at c_max = 0.9 (quantile of -g)
    assert float(st.c_max) == pytest.approx(0.9, abs=0.011)
    assert np.mean(np.asarray(g) + float(st.c_max) > -1e-6) >= 0.9
    # the next offset never exceeds the closing envelope
    assert float(st.offset) <= float(b.envelope(st.c_max, 1, S)) + 1e-6


def test_offset_is_exactly_zero_after_close_and_envelope_bounds_it():
    b = AdaptiveBarrier(close_at=0.5)
    st = AdaptiveState(jnp.float32(0.3), jnp.float32(1.0), jnp.float32(0.5))
    for k in range(S):
        off, _ = b.params(st, k, S)
        if k / (S - 1) >= 0.5:
            assert float(off) == 0.0
    assert float(b.envelope(jnp.float32(0.5), S - 1, S)) == 0.0
    assert float(b.envelope(jnp.float32(0.5), 0, S)) == pytest.approx(0.5)


def test_tightens_when_alive_and_backs_off_when_dead():
    b = AdaptiveBarrier(target_alive=0.5, min_alive=0.1, close_at=1.0, envelope_power=1.0)
    c_max = jnp.float32(1.0)
    st = AdaptiveState(jnp.float32(0.5), jnp.float32(1.0), c_max)
    healthy = _cons(np.linspace(0.0, 1.0, 100))  # every sample truly feasible
    nxt = b.update(st, 5, S, healthy, jnp.float32(1.0))
    assert float(nxt.offset) < 0.5  # tightened
    dead = _cons(np.linspace(-0.9, -0.6, 100))  # nobody alive at c = 0.5
    nxt = b.update(st, 5, S, dead, jnp.float32(0.0))
    assert float(nxt.offset) > 0.5  # backed off so that >= min_alive would be alive
    assert np.mean(np.asarray(dead)[:, 0] + float(nxt.offset) >= 0) >= 0.1
    assert float(nxt.hardness) > 1.0  # and mu grew


def test_mu_stays_in_range():
    b = AdaptiveBarrier(mu=2.0, mu_gain=1.0, mu_range=10.0)
    st = b.init_state(S)
    dead = _cons(np.full(50, -5.0))
    for k in range(S):
        st = b.update(st, k, S, dead, jnp.float32(0.0))
    assert float(st.hardness) == pytest.approx(20.0, rel=1e-4)
    alive = _cons(np.full(50, 5.0))
    for k in range(S):
        st = b.update(st, k + 1, S, alive, jnp.float32(1.0))
    assert float(st.hardness) == pytest.approx(2.0, rel=1e-4)


def test_update_is_jittable_and_handles_nan_and_no_constraints():
    b = AdaptiveBarrier()
    st = b.init_state(S)
    g = jnp.asarray([[0.1], [jnp.nan], [-0.2], [0.3]], jnp.float32)
    upd = jax.jit(lambda s, k, c, a: b.update(s, k, S, c, a))
    st2 = upd(st, jnp.int32(0), g, jnp.float32(0.75))
    assert all(np.isfinite(np.asarray(x)) for x in st2)
    st3 = upd(st2, jnp.int32(3), jnp.zeros((4, 0), jnp.float32), jnp.float32(1.0))
    assert float(st3.offset) == 0.0  # unconstrained: nothing to relax


@pytest.mark.parametrize(
    "kwargs",
    [
        {"target_alive": 0.0},
        {"initial_alive": 1.0},
        {"close_at": 0.0},
        {"max_rate": 0.0},
        {"mu": -1.0},
        {"mu_gain": -0.1},
        {"mu_range": 0.5},
        {"envelope_power": 0.0},
        {"min_alive": 1.0},
        {"mu_decay_closed": -1.0},
        {"aggregation": "max"},
        {"spread_floor": -0.5},
        {"law_floor": -1.0},
        {"law_floor": 2.0, "law_kappa": 0.0},
        {"law_floor": 2.0, "law_gate": 1.5},
        {"law_floor": 2.0, "calibrate": "binding"},
    ],
)
def test_bad_parameters_raise(kwargs):
    with pytest.raises(ValueError):
        AdaptiveBarrier(**kwargs)


def test_linear_close_must_be_a_bool():
    with pytest.raises(TypeError, match="linear_close"):
        AdaptiveBarrier(linear_close=1)


def test_spread_floor_sets_c_max_when_every_first_sample_is_clear():
    clear = _cons(np.linspace(0.2, 0.6, 101))  # all alive at c = 0: the quantile alone gives c_max = 0
    sigma = float(np.std(np.linspace(0.2, 0.6, 101)))
    plain = AdaptiveBarrier().update(AdaptiveBarrier().init_state(S), 0, S, clear, jnp.float32(1.0))
    assert float(plain.c_max) == 0.0 and float(plain.offset) == 0.0
    b = AdaptiveBarrier(spread_floor=2.0)
    st = b.update(b.init_state(S), 0, S, clear, jnp.float32(1.0))
    assert float(st.c_max) == pytest.approx(2.0 * sigma, rel=1e-4)


def _run_updates(barrier, margins_by_step):
    """The barrier's states after each update on the given (N,) margins of steps 0, 1, ..."""
    st, out = barrier.init_state(S), []
    for k, g in enumerate(margins_by_step):
        st = barrier.update(st, k, S, _cons(g), jnp.float32(np.mean(g >= 0)))
        out.append(st)
    return out


def test_law_floor_holds_the_offset_at_the_law_on_clear_samples():
    clear = np.linspace(0.2, 0.6, 101)  # every sample feasible: the default closes at once (c_max = 0)
    sigma = float(np.std(clear))
    plain = _run_updates(AdaptiveBarrier(), [clear] * 6)
    law = _run_updates(AdaptiveBarrier(law_floor=2.0), [clear] * 6)
    assert all(float(st.offset) == 0.0 for st in plain)
    for k, (p, q) in enumerate(zip(plain, law, strict=True)):
        want = 2.0 * sigma * (1.0 - ((k + 1) / (S - 1)) ** 0.3)
        assert float(q.offset) == pytest.approx(want, rel=1e-4), k
        assert float(q.law_scale) == pytest.approx(2.0 * sigma, rel=1e-4)
        assert float(q.hardness) == float(p.hardness)  # μ reads the offset before the floor
        assert float(q.c_max) == float(p.c_max) == 0.0  # the default's own calibration is untouched
    off, _ = AdaptiveBarrier(law_floor=2.0).params(law[-1], int(0.85 * S) + 1, S)
    assert float(off) == 0.0  # closed: the true constraint, whatever the law says


def test_law_floor_uses_the_larger_of_c_max_and_the_spread_and_never_lowers_the_offset():
    g = np.linspace(-0.5, 1.5, 101)  # c_max = 0.3 from the quantile, 2 sigma = 1.15
    plain = _run_updates(AdaptiveBarrier(), [g] * 4)
    law = _run_updates(AdaptiveBarrier(law_floor=2.0), [g] * 4)
    assert float(law[0].law_scale) == pytest.approx(2.0 * np.std(g), rel=1e-4)
    small = _run_updates(AdaptiveBarrier(law_floor=0.1), [g] * 4)
    assert float(small[0].law_scale) == pytest.approx(0.3, abs=1e-5)  # c_max is larger than 0.1 sigma
    for p, q in zip(plain, law, strict=True):
        assert float(q.offset) >= float(p.offset)


def test_law_floor_is_released_while_too_few_samples_are_feasible():
    clear = np.linspace(0.2, 0.6, 101)
    mostly_dead = np.linspace(-0.6, 0.05, 101)  # 8 of 101 feasible, under the 20 % gate
    steps = [clear, mostly_dead, mostly_dead]
    plain = _run_updates(AdaptiveBarrier(), steps)
    law = _run_updates(AdaptiveBarrier(law_floor=2.0), steps)
    assert float(law[0].offset) > float(plain[0].offset)  # step 0: every sample feasible, the law holds
    # from step 1 on the schedule is the default's from the offset the law left: no floor
    want = AdaptiveBarrier().update(law[0], 1, S, _cons(mostly_dead), jnp.float32(np.mean(mostly_dead >= 0)))
    assert float(law[1].offset) == float(want.offset)
    open_gate = _run_updates(AdaptiveBarrier(law_floor=2.0, law_gate=0.05), steps)
    law_1 = float(open_gate[0].law_scale) * (1.0 - (2 / (S - 1)) ** 0.3)
    assert float(open_gate[1].offset) >= law_1 * (1 - 1e-6)


def test_law_floor_off_is_the_default_state_for_state():
    rng = np.random.default_rng(3)
    steps = [rng.normal(0.1, 0.4, size=64) for _ in range(8)]
    plain, off = _run_updates(AdaptiveBarrier(), steps), _run_updates(AdaptiveBarrier(law_floor=0.0), steps)
    for p, q in zip(plain, off, strict=True):
        assert all(float(a) == float(b) for a, b in zip(p, q, strict=True))


def test_spread_floor_does_not_touch_a_positive_quantile():
    g = np.linspace(-0.5, 1.5, 101)  # 90 % alive needs c_max = 0.3; 2 sigma would be 1.15
    b = AdaptiveBarrier(spread_floor=2.0)
    st = b.update(b.init_state(S), 0, S, _cons(g), jnp.float32(1.0))
    assert float(st.c_max) == pytest.approx(0.3, abs=1e-5)
    assert float(st.c_max) < 2.0 * np.std(g)


def test_binding_calibration_waits_while_the_samples_are_clear():
    b = AdaptiveBarrier(calibrate="binding", initial_alive=0.9)
    clear = _cons(np.linspace(0.2, 0.6, 101))  # every sample feasible: nothing binds yet
    st = b.init_state(S)
    for k in range(3):
        st = b.update(st, k, S, clear, jnp.float32(1.0))
        assert float(st.offset) == CALIBRATION_OFFSET and float(st.c_max) < 0
        assert float(st.hardness) == b.mu  # mu held while waiting
        assert float(b.params(st, k + 1, S)[0]) == CALIBRATION_OFFSET
    g = -jnp.linspace(0.0, 1.0, 101)  # step 3 binds: 90 % alive needs c = 0.9
    st = b.update(st, 3, S, g[:, None], jnp.float32(1.0))
    assert float(st.c_max) == pytest.approx(0.9, abs=0.011)
    assert float(st.start) == pytest.approx(3 / (S - 1))
    # the envelope runs from the calibration step: c_max there, 0 at close_at
    assert float(b.envelope(st.c_max, 3, S, st.start)) == pytest.approx(float(st.c_max))
    k_close = int(np.ceil(b.close_at * (S - 1)))
    assert float(b.envelope(st.c_max, k_close, S, st.start)) == 0.0
    assert 0 < float(st.offset) <= float(b.envelope(st.c_max, 4, S, st.start)) + 1e-6
    nxt = b.update(st, 4, S, clear, jnp.float32(1.0))  # calibrated once: a later clear step does not reset it
    assert float(nxt.c_max) == float(st.c_max) and float(nxt.start) == float(st.start)


def test_binding_calibration_on_a_first_step_that_binds_is_the_first_step_schedule():
    rng = np.random.default_rng(3)
    f = jnp.float32
    for _ in range(5):
        g = _cons(rng.normal(-0.3, 0.5, 64))
        first, binding = AdaptiveBarrier(), AdaptiveBarrier(calibrate="binding")
        a, b = first.init_state(S), binding.init_state(S)
        for k in range(S):
            a = first.update(a, k, S, g, f(0.6))
            b = binding.update(b, k, S, g, f(0.6))
            assert [float(x) for x in a] == [float(x) for x in b]
            g = g + f(0.02)


def test_linear_close_floor_caps_only_a_c_max_from_the_spread_floor():
    clear = _cons(np.linspace(0.2, 0.6, 101))  # every first sample clear: c_max from the floor
    b = AdaptiveBarrier(spread_floor=1.0, linear_close="floor", close_at=1.0, min_alive=0.0)
    st = b.update(b.init_state(S), 0, S, clear, jnp.float32(1.0))
    assert float(st.floored) == 1.0
    c_max = float(st.c_max)
    nxt = b.update(st, 1, S, clear, jnp.float32(1.0))  # c_req = 0: the cap decides
    capped = min(float(st.offset) - c_max / S, float(b.envelope(st.c_max, 2, S)))
    assert float(nxt.offset) == pytest.approx(capped, abs=1e-6)
    uncapped = AdaptiveBarrier(spread_floor=1.0, close_at=1.0, min_alive=0.0).update(st, 1, S, clear, 1.0)
    assert float(uncapped.offset) < float(nxt.offset) - 1e-3
    # where the first samples bind, "floor" is the uncapped schedule, state for state
    rng = np.random.default_rng(5)
    g = _cons(rng.normal(-0.3, 0.5, 64))
    plain, floor = AdaptiveBarrier(spread_floor=1.0), AdaptiveBarrier(spread_floor=1.0, linear_close="floor")
    a, c = plain.init_state(S), floor.init_state(S)
    for k in range(S):
        a = plain.update(a, k, S, g, jnp.float32(0.7))
        c = floor.update(c, k, S, g, jnp.float32(0.7))
        assert [float(x) for x in a] == [float(x) for x in c]
        g = g + jnp.float32(0.03)
    with pytest.raises(TypeError, match="linear_close"):
        AdaptiveBarrier(linear_close="always")


def test_binding_calibration_validation():
    with pytest.raises(ValueError, match="calibrate must be"):
        AdaptiveBarrier(calibrate="late")
    with pytest.raises(ValueError, match="spread_floor applies only"):
        AdaptiveBarrier(calibrate="binding", spread_floor=1.0)


def test_linear_close_caps_each_tightening_step():
    healthy = _cons(np.linspace(0.0, 1.0, 100))  # every sample feasible: c_req = 0
    c_max = jnp.float32(1.0)
    st = AdaptiveState(jnp.float32(0.5), jnp.float32(1.0), c_max)
    free = AdaptiveBarrier(close_at=1.0, envelope_power=1.0, min_alive=0.0)
    capped = AdaptiveBarrier(close_at=1.0, envelope_power=1.0, min_alive=0.0, linear_close=True)
    sigma = float(np.std(np.linspace(0.0, 1.0, 100)))
    assert float(free.update(st, 5, S, healthy, jnp.float32(1.0)).offset) == pytest.approx(
        0.5 - sigma, abs=1e-6
    )
    nxt = capped.update(st, 5, S, healthy, jnp.float32(1.0))
    assert float(nxt.offset) == pytest.approx(0.5 - 1.0 / S, abs=1e-6)  # c_max / (close_at S) per step


# --- the three steps of ``update``, each a pure function ----------------------------------


def test_margin_spread_is_the_std_of_the_finite_margins():
    g = np.array([0.5, -1.0, np.inf, 2.0, -np.inf, 0.25], np.float32)
    assert float(barriers.margin_spread(jnp.asarray(g))) == pytest.approx(np.std(g[np.isfinite(g)]), rel=1e-6)
    assert float(barriers.margin_spread(jnp.full(4, -jnp.inf))) == 0.0


def test_alive_offset_is_the_lower_quantile_that_keeps_the_fraction_alive():
    g = -jnp.arange(10, dtype=jnp.float32) / 10  # 0, -0.1, .., -0.9
    # sorted ascending, the lower (1 - rho)-quantile is entry floor((1 - rho)(N - 1)): -0.5 for rho = 0.5
    assert float(barriers.alive_offset(g, 0.5)) == pytest.approx(0.5)
    assert float(barriers.alive_offset(g, 0.95)) == pytest.approx(0.9)  # entry floor(0.05 * 9) = 0: -0.9
    assert float(barriers.alive_offset(g, 0.05)) == pytest.approx(0.1)  # entry floor(0.95 * 9) = 8: -0.1
    assert float(barriers.alive_offset(g + 1.0, 0.5)) == 0.0  # all feasible: never negative
    assert float(barriers.alive_offset(jnp.full(5, -jnp.inf), 0.5)) == np.inf  # every sample dead


def test_calibrated_c_max_quantile_spread_floor_and_all_dead():
    g = jnp.asarray([-0.4, -0.2, 0.1, 0.3, 0.5], jnp.float32)
    # rho0 = 0.75: lower 0.25-quantile of 5 sorted values is entry floor(0.25 * 4) = 1, -0.2
    assert float(barriers.calibrated_c_max(g, jnp.float32(9.0), 0.75, 2.0)) == pytest.approx(0.2)
    clear = g + 1.0  # quantile <= 0: beta sigma_g
    assert float(barriers.calibrated_c_max(clear, jnp.float32(0.3), 0.75, 2.0)) == pytest.approx(0.6)
    assert float(barriers.calibrated_c_max(clear, jnp.float32(0.3), 0.75, 0.0)) == 0.0
    dead = jnp.full(5, -jnp.inf)  # quantile -inf, not finite: 0
    assert float(barriers.calibrated_c_max(dead, jnp.float32(0.3), 0.75, 2.0)) == 0.0


@pytest.mark.parametrize(
    ("c_now", "c_req", "c_floor", "envelope", "rate", "back_off", "expected"),
    [
        (1.0, 0.0, 0.0, 5.0, 0.25, True, 0.75),  # every sample alive: tighten by the rate
        (1.0, 0.9, 0.0, 5.0, 0.25, True, 0.9),  # not below c_req
        (1.0, 0.9, 0.0, 0.5, 0.25, True, 0.5),  # the envelope pushes on
        (1.0, 0.9, 0.7, 0.5, 0.25, True, 0.7),  # the back-off floor wins over the envelope
        (1.0, 0.9, 0.7, 0.5, 0.25, False, 0.5),  # ... unless the back-off is off
        (1.0, 0.9, np.inf, 0.5, 0.25, True, 0.5),  # a non-finite floor is no floor
        (1.0, np.inf, np.inf, np.inf, 0.25, True, 0.0),  # nothing finite: 0
    ],
)
def test_next_offset_closed_form(c_now, c_req, c_floor, envelope, rate, back_off, expected):
    args = [jnp.float32(v) for v in (c_now, c_req, c_floor, envelope, rate)]
    assert float(barriers.next_offset(*args, back_off=back_off)) == pytest.approx(expected)


def test_lagging_truth_table():
    lag = barriers.lagging
    assert bool(lag(jnp.float32(0.5), jnp.float32(0.4), jnp.float32(1.0), 0.5))  # c_req above the next offset
    assert bool(lag(jnp.float32(0.0), jnp.float32(0.4), jnp.float32(0.2), 0.5))  # a_k < rho / 2
    assert not bool(lag(jnp.float32(0.4), jnp.float32(0.4), jnp.float32(0.25), 0.5))


def test_next_hardness_closed_form_and_range():
    h = jnp.float32(2.0)
    kw = dict(mu=1.0, mu_range=10.0, gain=0.5, decay_closed=1.5)
    assert float(barriers.next_hardness(h, True, False, **kw)) == pytest.approx(2.0 * np.exp(0.5))
    assert float(barriers.next_hardness(h, False, False, **kw)) == pytest.approx(2.0 * np.exp(-0.5))
    assert float(barriers.next_hardness(h, False, True, **kw)) == pytest.approx(
        1.0
    )  # 2 e^-1.5 < mu0: clipped
    assert float(barriers.next_hardness(h, True, False, hold=True, **kw)) == pytest.approx(2.0)
    assert float(barriers.next_hardness(jnp.float32(9.0), True, False, **kw)) == pytest.approx(10.0)


def test_max_step_is_the_spread_capped_by_the_linear_close():
    sigma, c_max = jnp.float32(0.4), jnp.float32(1.0)
    assert float(AdaptiveBarrier(max_rate=0.5).max_step(sigma, c_max, S)) == pytest.approx(0.2)
    capped = AdaptiveBarrier(max_rate=0.5, close_at=0.5, linear_close=True)
    assert float(capped.max_step(sigma, c_max, S)) == pytest.approx(1.0 / (0.5 * S))


#: (offset, hardness, c_max) of ``update`` on ``_golden_cases()``, as float.hex, computed with the
#: single-function ``update`` before it was split into the step functions above.
_GOLDEN = [
    ("0x0.0p+0", "0x1.16cf060000000p+0", "0x0.0p+0"),
    ("0x1.0defd00000000p-3", "0x1.3563300000000p+0", "0x1.dcee120000000p-3"),
    ("0x1.445a620000000p-4", "0x1.58451e0000000p+1", "0x1.3301820000000p+0"),
    ("0x0.0p+0", "0x1.2b09bc0000000p+1", "0x1.6541a00000000p-1"),
    ("0x0.0p+0", "0x1.2fce900000000p+0", "0x1.c95c480000000p-1"),
    ("0x0.0p+0", "0x1.19dafe0000000p+1", "0x0.0p+0"),
    ("0x1.a5cd360000000p-1", "0x1.6ba1d40000000p+1", "0x1.749fbc0000000p+0"),
    ("0x1.59072a0000000p-4", "0x1.78e8ca0000000p+1", "0x1.4693380000000p+0"),
    ("0x0.0p+0", "0x1.9003d60000000p+1", "0x1.b4ffb80000000p+0"),
    ("0x0.0p+0", "0x1.dbf1460000000p+0", "0x1.5fd5020000000p-2"),
    ("0x1.9e9d7c0000000p-3", "0x1.691cba0000000p+1", "0x1.fda88c0000000p-2"),
    ("0x1.e002c40000000p-2", "0x1.abf7fc0000000p+0", "0x1.5d24c20000000p+0"),
    ("0x1.ab14120000000p-2", "0x1.0506200000000p+2", "0x1.1c9dcc0000000p+0"),
    ("0x1.774e780000000p-2", "0x1.cf7a5a0000000p+1", "0x1.d6985c0000000p-2"),
    ("0x1.68c85e0000000p-2", "0x1.d499600000000p+0", "0x1.fa79140000000p+0"),
]
_GOLDEN_CONFIGS = [
    {},
    {"linear_close": True, "spread_floor": 0.5, "min_alive": 0.0},
    {
        "target_alive": 0.3,
        "initial_alive": 0.6,
        "close_at": 0.6,
        "max_rate": 0.2,
        "mu_gain": 0.4,
        "mu_range": 5.0,
        "envelope_power": 1.5,
        "min_alive": 0.2,
        "mu_decay_closed": 0.1,
        "aggregation": "sum",
    },
]


def _golden_cases():
    """(config index, k, state, constraints (N, K) with NaN and +inf entries, alive fraction), fixed seed."""
    rng = np.random.default_rng(18)
    out = []
    for ci in range(len(_GOLDEN_CONFIGS)):
        for k in (0, 3, 11, 16, 19):
            n, K = 24, 2  # one shape: each operation compiles once
            cons = rng.normal(loc=rng.uniform(-1, 0.5), scale=rng.uniform(0.05, 2.0), size=(n, K))
            cons[rng.random((n, K)) < 0.05] = np.nan
            cons[rng.random((n, K)) < 0.05] = np.inf
            state = (float(rng.uniform(0, 2)), float(rng.uniform(1, 3)), float(rng.uniform(0.1, 2)))
            out.append((ci, k, state, cons.astype(np.float32), float(rng.uniform(0, 1))))
    return out


def test_composed_update_is_bit_identical_to_the_unsplit_one():
    f = jnp.float32
    for (ci, k, st, cons, a), want in zip(_golden_cases(), _GOLDEN, strict=True):
        b = AdaptiveBarrier(**_GOLDEN_CONFIGS[ci])
        got = b.update(AdaptiveState(f(st[0]), f(st[1]), f(st[2])), k, S, jnp.asarray(cons), f(a))
        assert tuple(float(x).hex() for x in got[:3]) == want, (ci, k)
        assert float(got.start) == 0.0  # calibrate="first": the emergence runs from p = 0


def _annulus_problem():
    # min ||x - (2, 0)||^2 subject to ||x|| <= 1.5 and x_1 >= 0.2: optimum (1.5·cos, 1.5·sin) near (1.49, 0.2)
    return ebmbd.Problem(
        # scaled like the paper's tasks (J >> mu): the boundary layer mu / L_J is then small
        cost=lambda x: 100.0 * jnp.sum((x - jnp.array([2.0, 0.0])) ** 2),
        constraint=lambda x: jnp.stack([1.5 - jnp.linalg.norm(x), x[1] - 0.2]),
        dim=2,
    )


@pytest.mark.parametrize("aggregation", ["min", "sum"])
def test_solves_a_vector_constrained_problem(aggregation):
    m = ebmbd.EBMBD(
        num_samples=128, num_steps=40, temperature=0.01, barrier=AdaptiveBarrier(aggregation=aggregation)
    )
    res = ebmbd.solve_batch(_annulus_problem(), m, seeds=range(8))
    assert np.all(res.feasible)
    assert np.all(np.linalg.norm(res.x, axis=1) <= 1.5 + 1e-6) and np.all(res.x[:, 1] >= 0.2 - 1e-6)
    assert np.all(np.linalg.norm(res.x - np.array([1.486, 0.2]), axis=1) < 0.1)
    off = res.history.offset
    k_close = int(np.ceil(0.9 * 39))
    assert np.all(off[:, k_close:] == 0.0)


@pytest.mark.slow
def test_2d_task_radius_08_all_feasible_over_20_seeds():
    from ebmbd.envs import obstacles2d

    m = ebmbd.EBMBD(num_samples=350, num_steps=100, temperature=0.01, barrier=AdaptiveBarrier())
    res = ebmbd.solve_batch(obstacles2d.problem(radius=0.8), m, seeds=range(20))
    assert np.all(res.feasible)
