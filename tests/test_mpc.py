"""ebmbd.mpc: warm starts, the shield, the tick log, and a resumable ``reproduce mpc``."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ebmbd
from ebmbd import mpc
from ebmbd.diffusion import step_alpha_bar
from ebmbd.envs import moving2d
from ebmbd.methods.base import Method
from ebmbd.mpc import Controller, Restoration, WarmStart, shift_plan, warm_start
from ebmbd.solver import run as run_reverse_process

HORIZON, STEPS, TOL = 40, 80, 0.5


def _episode(seed, controller, drift=0.02):
    sc = moving2d.scene(seed, num_moving=2)
    controller.task = moving2d.Task(sc, horizon=HORIZON, margin=0.1, margin_ramp=2)
    plant = moving2d.Plant(sc, drift=moving2d.random_drift(seed, drift), drift_noise=0.005, seed=seed)
    ep = controller.run(plant, STEPS, seed=seed)
    reached = np.linalg.norm(ep.states[-1] - sc.target) <= TOL
    return ep, bool(reached and not ep.collided)


def test_shift_plan_pads():
    plan = np.arange(8.0).reshape(4, 2)
    np.testing.assert_array_equal(shift_plan(plan, 1), [[2, 3], [4, 5], [6, 7], [0, 0]])
    np.testing.assert_array_equal(shift_plan(plan, 2, "repeat")[-2:], [[6, 7], [6, 7]])
    np.testing.assert_array_equal(shift_plan(plan, 9), np.zeros((4, 2)))


def test_warm_start_runs_the_tail_of_the_schedule():
    eb = ebmbd.EBMBD(num_samples=8, num_steps=20)
    ws = warm_start(eb, jnp.ones((3, 2)), 5)
    assert ws.num_steps == 5 and ws.start_step == 15
    # the offset in force at the warm start's first step is the base's at step 15
    state = ws.init((3, 2), ebmbd.noise.jax.random.PRNGKey(0))
    assert float(ws.relaxation(state, 0)[0]) == pytest.approx(float(eb.relaxation(state, 15)[0]))
    # the iterate is scaled so that the first samples are centred on the plan
    ab = step_alpha_bar(eb.schedule, 15)
    np.testing.assert_allclose(state.x, np.sqrt(ab) * np.ones((3, 2)), rtol=1e-6)
    # spread steps: from progress 0.5 to the last step
    spread = warm_start(eb, jnp.ones((3, 2)), 4, warm_from=0.5)
    assert spread.steps.tolist() == [10, 13, 16, 19]
    with pytest.raises(ValueError, match="warm_steps"):
        warm_start(eb, jnp.ones((3, 2)), 21)
    with pytest.raises(TypeError, match="WarmStart supports"):
        WarmStart(base=_Crash(num_samples=4, num_steps=4), plan=jnp.ones((3, 2)))


@pytest.mark.slow
def test_warm_start_is_cheaper_than_cold_at_equal_or_better_success():
    """Closed loop on the moving-obstacle 2D task with a drift: warm replans cost fewer sample
    evaluations (steps x samples) than cold ones and succeed at least as often. The case
    (128 samples, S = 50, warm replans of 16 steps every 2 steps) was chosen on these
    development seeds; the reported seeds of docs/mpc.md are 0-29."""
    eb = ebmbd.EBMBD(num_samples=128, num_steps=50, temperature=0.01)
    seeds = range(100, 106)
    results = {}
    for name, warm in (("warm", 16), ("cold", None)):
        ctl = Controller(moving2d.Task(moving2d.scene(0, num_moving=2), horizon=HORIZON), eb, replan_every=2)
        ctl.warm_steps = warm
        runs = [_episode(s, ctl) for s in seeds]
        results[name] = (sum(ep.evaluations for ep, _ in runs), sum(ok for _, ok in runs))
    print(results)
    # warm replans run 16 of 50 steps; restorations (neither plan feasible) add 50 + 16 each
    assert results["warm"][0] < results["cold"][0] / 2
    assert results["warm"][1] >= results["cold"][1]
    assert results["warm"][1] >= len(seeds) - 1  # and the case is solvable


@dataclass(frozen=True)
class _Crash(Method):
    """A planner that always fails: its plans are NaN, which the solver reports infeasible."""

    name: ClassVar[str] = "crash"

    def init(self, shape, key):
        return jnp.full(shape, jnp.nan)

    def sample(self, state, k, key, shape):
        return jnp.broadcast_to(state, (self.num_samples, *shape))

    def update(self, state, k, samples, evaluation, problem):
        return state

    def iterate(self, state):
        return state


def test_backup_is_used_when_a_replan_is_infeasible_and_the_state_stays_feasible():
    sc = moving2d.scene(0, num_moving=2)
    task = moving2d.Task(sc, horizon=HORIZON)
    first = ebmbd.EBMBD(num_samples=128, num_steps=60, temperature=0.01)
    ctl = Controller(task, _Crash(num_samples=4, num_steps=2), replan_every=4, initial_method=first)
    ep = ctl.run(moving2d.Plant(sc), 24, seed=0)
    assert ep.first_feasible
    assert ep.replans == 5 and ep.backups == 5 and ep.unsafe == 0
    replan_ticks = [t for t in ep.ticks if t.t > 0 and t.t % 4 == 0]
    assert all(t.status == "backup" and t.backup_used for t in replan_ticks)
    assert ep.min_clearance >= 0  # the executed states stay feasible
    assert np.all(np.isfinite(ep.states))
    # without the shield the failed plan is executed
    ctl_open = Controller(task, _Crash(num_samples=4, num_steps=2), replan_every=4, initial_method=first)
    ctl_open.shield = False
    ticks = ctl_open.run(moving2d.Plant(sc), 8, seed=0).ticks
    assert ticks[4].status == "plan" and np.all(np.isnan(ticks[4].action))


@dataclass(frozen=True)
class _Hold(_Crash):
    """A planner that always returns the zero plan (hold still): feasible in free space, but costly."""

    name: ClassVar[str] = "hold"

    def init(self, shape, key):
        return jnp.zeros(shape)


def test_keep_better_keeps_a_cheaper_executed_plan():
    sc = moving2d.scene(0, num_moving=2)
    task = moving2d.Task(sc, horizon=HORIZON)
    first = ebmbd.EBMBD(num_samples=128, num_steps=60, temperature=0.01)
    runs = {}
    for keep in (True, False):
        ctl = Controller(task, _Hold(num_samples=4, num_steps=2), replan_every=4, initial_method=first)
        ctl.keep_better = keep
        runs[keep] = ctl.run(moving2d.Plant(sc), 24, seed=0)
    kept = [t.status for t in runs[True].ticks if t.t > 0 and t.t % 4 == 0]
    assert kept == ["kept"] * 5 and runs[True].backups == 0
    assert [t.status for t in runs[False].ticks if t.t == 4] == ["plan"]
    assert np.allclose(runs[False].states[-1], runs[False].states[5])  # it held still from step 4
    distance = {k: np.linalg.norm(ep.states[-1] - sc.target) for k, ep in runs.items()}
    assert distance[True] < distance[False]
    assert runs[True].min_clearance >= 0


def test_keep_feasible_keeps_the_executed_plan_while_it_stays_feasible():
    """Without a disturbance the first plan stays feasible from every measurement, so with
    ``keep_feasible`` no replan replaces it: the episode is the first plan executed blind."""
    sc = moving2d.scene(0, num_moving=2)
    task = moving2d.Task(sc, horizon=HORIZON)
    first = ebmbd.EBMBD(num_samples=128, num_steps=60, temperature=0.01)
    replans = ebmbd.EBMBD(num_samples=32, num_steps=20, temperature=0.01)
    kw = dict(replan_every=4, warm_steps=4, initial_method=first)
    kept = Controller(task, replans, keep_feasible=True, **kw).run(moving2d.Plant(sc), 24, seed=0)
    blind = Controller(task, replans, open_loop=True, **kw).run(moving2d.Plant(sc), 24, seed=0)
    assert kept.replans == 5
    statuses = [t.status for t in kept.ticks if t.t > 0 and t.t % 4 == 0]
    assert set(statuses) <= {"kept", "backup"} and "kept" in statuses  # backup: the replan was infeasible
    np.testing.assert_allclose(kept.states, blind.states)
    adopted = Controller(task, replans, **kw).run(moving2d.Plant(sc), 24, seed=0)
    assert "plan" in [t.status for t in adopted.ticks]  # without it, feasible replans are adopted


def test_restoration_penalises_every_violating_entry_and_keeps_every_sample_alive():
    sc = moving2d.scene(0, num_moving=2)
    problem = moving2d.Task(sc, horizon=6, margin=0.1, margin_ramp=2).problem(
        moving2d.Task(sc, horizon=6).params(sc.start, 0)
    )
    decisions = jnp.asarray(np.random.default_rng(0).normal(size=(16, 6, 2)) * 5, jnp.float32)
    ev = problem.evaluate(decisions)
    assert ev.constraints.shape == (16, 7)  # one entry per state x_0..x_H
    rest = Restoration(problem).evaluate(decisions)
    violation = np.sum(np.maximum(0, -np.asarray(ev.constraints)), axis=-1)
    np.testing.assert_allclose(rest.cost, np.asarray(ev.cost) + 1000.0 * violation, rtol=1e-5)
    assert np.all(np.asarray(rest.constraints) > 0)


def test_an_infeasible_first_plan_is_restored_before_the_episode():
    sc = moving2d.scene(0, num_moving=2)
    task = moving2d.Task(sc, horizon=HORIZON, margin=0.1, margin_ramp=2)
    eb = ebmbd.EBMBD(num_samples=64, num_steps=30, temperature=0.01)
    crash = _Crash(num_samples=4, num_steps=2)
    for restore_from in ("both", "noise"):  # "both" also restores warm from the (NaN) plan
        ctl = Controller(
            task, eb, replan_every=4, warm_steps=6, initial_method=crash, restore_from=restore_from
        )
        ep = ctl.run(moving2d.Plant(sc), 12, seed=0)
        assert not ep.first_feasible and ep.restorations >= 1
        assert ep.ticks[0].margin >= 0  # the restored plan is feasible for the model
        assert ep.min_clearance >= 0 and np.all(np.isfinite(ep.states))
    assert Controller(task, eb, warm_steps=6, restore_from="both")._evaluations("restore") == 64 * (
        30 + 3 * 6
    )
    # without restoration the NaN plan is executed
    ctl.restore = False
    ep = ctl.run(moving2d.Plant(sc), 2, seed=0)
    assert ep.restorations == 0 and np.all(np.isnan(ep.ticks[0].action))


def _count_compilations():
    """A listener counting XLA compilations, and a function that removes it and returns the count."""
    count = [0]

    def listener(event, duration, **kwargs):
        if event == "/jax/core/compile/backend_compile_duration":
            count[0] += 1

    jax.monitoring.register_event_duration_secs_listener(listener)

    def stop():
        jax.monitoring.unregister_event_duration_listener(listener)
        return count[0]

    return stop


def test_replans_do_not_recompile():
    """After ``compile``, an episode's replans (warm, cold, checks, restorations) compile nothing."""
    sc = moving2d.scene(0, num_moving=2)
    task = moving2d.Task(sc, horizon=12, margin=0.1, margin_ramp=2)
    eb = ebmbd.EBMBD(num_samples=16, num_steps=8, temperature=0.01)
    ctl = Controller(task, eb, replan_every=1, warm_steps=3, recovery_steps=3, keep_better=True)
    plant = moving2d.Plant(sc, drift=moving2d.random_drift(0, 0.02), seed=0)
    ctl.compile(plant.measure())
    stop = _count_compilations()
    ep = ctl.run(plant, 4, seed=0)  # the first plan and 3 replans
    assert stop() == 0
    assert ep.replans == 3
    # a new task of the same structure (another scene, same cache key) reuses the compiled pieces
    other = moving2d.scene(1, num_moving=2)
    ctl.task = moving2d.Task(other, horizon=12, margin=0.1, margin_ramp=2)
    stop = _count_compilations()
    ctl.run(moving2d.Plant(other), 3, seed=1)
    assert stop() == 0


def test_recovery_steps_bound_the_in_loop_solves():
    sc = moving2d.scene(0, num_moving=2)
    task = moving2d.Task(sc, horizon=HORIZON)
    first = ebmbd.EBMBD(num_samples=128, num_steps=60, temperature=0.01)
    crash = _Crash(num_samples=4, num_steps=2)
    eb = ebmbd.EBMBD(num_samples=8, num_steps=20, temperature=0.01)
    ctl = Controller(task, eb, warm_steps=2, recovery_steps=4, initial_method=first)
    assert ctl._evaluations("cold") == 8 * 4 and ctl._evaluations("restore") == 8 * (4 + 2)
    assert ctl._evaluations("first") == 128 * 60
    assert Controller(task, eb, warm_steps=2)._evaluations("cold") == 8 * 20
    with pytest.raises(ValueError, match="recovery_steps"):
        Controller(task, eb, recovery_steps=21)
    with pytest.raises(TypeError, match="recovery_steps"):
        Controller(task, crash, recovery_steps=1)


def test_first_restarts_keep_the_lowest_cost_feasible_solve():
    """K cold first solves with the restart keys; the first plan is the feasible one of lowest J."""
    sc = moving2d.scene(0, num_moving=2)
    task = moving2d.Task(sc, horizon=HORIZON)
    eb = ebmbd.EBMBD(num_samples=16, num_steps=8, temperature=0.01)
    seed, k = 2, 6
    params = task.params(moving2d.Plant(sc).measure(), 0)
    base = jax.random.PRNGKey(seed)
    keys = [jax.random.fold_in(base, 0)] + [
        jax.random.fold_in(base, mpc._RESTART_KEY + i) for i in range(1, k)
    ]
    solve = jax.jit(lambda key: run_reverse_process(task.problem(params), eb, key))
    solves = [solve(key) for key in keys]
    cost = [float(o["cost"]) for o in solves]
    ok = [bool(o["feasible"]) and float(o["margin"]) >= 0 for o in solves]
    best = min((i for i in range(k) if ok[i]), key=lambda i: cost[i])
    # the case: some solve is infeasible and cheaper than the best feasible one, which is not the first
    assert any(not ok[i] and cost[i] < cost[best] for i in range(k)) and best != 0
    ep = Controller(task, eb, replan_every=100, first_restarts=k).run(moving2d.Plant(sc), 1, seed=seed)
    assert [c[2] for c in ep.first_candidates] == ok
    np.testing.assert_allclose([c[0] for c in ep.first_candidates], cost, rtol=1e-5)
    assert ep.first_pick == best and ep.first_feasible
    np.testing.assert_allclose(
        ep.ticks[0].action, task.action(np.asarray(solves[best]["decision"])[0]), rtol=1e-5
    )
    assert ep.first_evaluations == k * 16 * 8
    # one restart is the plain first solve
    ep1 = Controller(task, eb, replan_every=100).run(moving2d.Plant(sc), 1, seed=seed)
    assert ep1.first_pick == 0 and len(ep1.first_candidates) == 1
    np.testing.assert_allclose(
        ep1.ticks[0].action, task.action(np.asarray(solves[0]["decision"])[0]), rtol=1e-5
    )


class _Recording:
    """A task that records the step t of every measurement it is given, delegating the rest."""

    def __init__(self, task):
        self.task, self.calls, self.measured = task, [], []

    def params(self, measurement, t):
        self.calls.append(int(t))
        self.measured.append(np.array(measurement))
        return self.task.params(measurement, t)

    def __getattr__(self, name):
        return getattr(self.task, name)


def test_hold_executes_n_steps_then_plans_from_the_measured_state():
    sc = moving2d.scene(0, num_moving=2)
    task = _Recording(moving2d.Task(sc, horizon=HORIZON))
    eb = ebmbd.EBMBD(num_samples=64, num_steps=20, temperature=0.01)
    hold, every, steps = 3, 4, 12
    plant = moving2d.Plant(sc, drift=(0.02, 0.0), drift_noise=0.0)
    ctl = Controller(task, eb, replan_every=every, warm_steps=2, hold_steps=hold)
    ep = ctl.run(plant, steps, seed=0)
    assert [t.status for t in ep.ticks[:hold]] == ["hold"] * hold and ep.ticks[hold].status != "hold"
    assert all(np.allclose(t.action, 0) for t in ep.ticks[:hold])  # the hold action: zero
    # the plant drifted during the hold (executed, logged), and every state was rechecked
    np.testing.assert_allclose(ep.states[hold] - ep.states[0], [0.02 * hold, 0.0], atol=1e-9)
    assert len(ep.ticks) == steps and ep.clearance.shape == (steps + 1,)
    # a measurement at every hold step, the first plan from the one at step ``hold``, replans
    # every ``every`` steps after it
    assert task.calls == [*range(hold), hold, *range(hold + every, steps, every)]
    np.testing.assert_allclose(task.measured[hold], ep.states[hold])
    assert ep.first_feasible  # so the first plan is the cold solve from that measurement
    params = task.task.params(ep.states[hold], hold)
    solve = run_reverse_process(task.task.problem(params), eb, jax.random.fold_in(jax.random.PRNGKey(0), 0))
    np.testing.assert_allclose(
        ep.ticks[hold].action, task.action(np.asarray(solve["decision"])[0]), rtol=1e-5
    )
    assert ep.hold_steps == hold and ep.simulated_s == (steps - hold) * plant.dt
    with pytest.raises(ValueError, match="hold_steps"):
        ctl.run(moving2d.Plant(sc), hold, seed=0)


def test_controller_rejects_bad_arguments():
    task = moving2d.Task(moving2d.scene(0), horizon=5)
    eb = ebmbd.EBMBD(num_samples=4, num_steps=4)
    with pytest.raises(ValueError, match="replan_every"):
        Controller(task, eb, replan_every=0)
    with pytest.raises(ValueError, match="warm_steps"):
        Controller(task, eb, warm_steps=5)
    with pytest.raises(TypeError, match="warm_steps"):
        Controller(task, _Crash(num_samples=4, num_steps=4), warm_steps=2)
    with pytest.raises(ValueError, match="first_restarts"):
        Controller(task, eb, first_restarts=0)
    with pytest.raises(ValueError, match="restore_from"):
        Controller(task, eb, restore_from="plan")
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="hold_steps"):
            Controller(task, eb, hold_steps=bad)


def _cli(*args):
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1] / "src"))
    return [sys.executable, "-m", "ebmbd.cli", "reproduce", "mpc", *args], env


SMALL = ["--task", "2d", "--seeds", "3", "--methods", "eb-mbd", "--samples", "32", "--steps", "20"]
SMALL += ["--warm-steps", "4", "--horizon", "15", "--episode-steps", "30", "--replan-every", "5"]


@pytest.mark.slow
def test_killed_reproduce_mpc_resumes_with_identical_records(tmp_path):
    killed, fresh = tmp_path / "killed", tmp_path / "fresh"
    cmd, env = _cli("--out", str(killed), *SMALL)
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    records = killed / "records"
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        if records.is_dir() and any(records.glob("*.json")):
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = sorted(p.name for p in records.glob("*.json"))
    assert 1 <= len(done) < 3, done
    cmd, env = _cli("--out", str(killed), "--resume", *SMALL)
    subprocess.run(cmd, env=env, check=True, capture_output=True)
    cmd, env = _cli("--out", str(fresh), *SMALL)
    subprocess.run(cmd, env=env, check=True, capture_output=True)
    a = sorted((killed / "records").glob("*.json"))
    b = sorted((fresh / "records").glob("*.json"))
    assert [p.name for p in a] == [p.name for p in b] and len(a) == 3
    for pa, pb in zip(a, b, strict=True):
        assert pa.read_bytes() == pb.read_bytes(), pa.name
    summary = json.loads((killed / "summary.json").read_text())
    assert summary["methods"]["eb-mbd"]["episodes"] == 3
    rec = json.loads(a[0].read_text())
    assert {"qpos", "success", "collided", "min_clearance"} <= set(rec)
    assert len(rec["qpos"]) == 31


def test_reproduce_mpc_resume_refuses_episodes_of_another_planner(tmp_path):
    import argparse

    from ebmbd.experiments import mpc as exp

    p = argparse.ArgumentParser()
    exp.add_arguments(p)
    args = p.parse_args(["--out", str(tmp_path / "m"), *SMALL, "--resume"])
    saved = exp.saved_config(exp.settings(args))
    assert "EBMBD(" in saved["planners"]["replan"]["eb-mbd"] and "version" in saved
    (tmp_path / "m").mkdir()
    earlier = dict(saved, planners=dict(saved["planners"], replan={"eb-mbd": "EBMBD(an earlier one)"}))
    (tmp_path / "m" / "config.json").write_text(json.dumps(earlier))
    with pytest.raises(ValueError, match="differ in planners"):
        exp.main(args)
    assert not list((tmp_path / "m" / "records").glob("*.json"))  # refused before any episode


def test_reproduce_mpc_checks_hold_steps():
    import argparse

    from ebmbd.experiments import mpc as exp

    p = argparse.ArgumentParser()
    exp.add_arguments(p)
    cfg = exp.settings(p.parse_args(["--out", "x", "--task", "uvms", "--hold-steps", "30"]))
    assert cfg["hold_steps"] == 30 and exp.settings(p.parse_args(["--out", "x"]))["hold_steps"] == 0
    for bad in ("-1", "150"):
        with pytest.raises(ValueError, match="--hold-steps"):
            exp.settings(p.parse_args(["--out", "x", "--task", "uvms", "--hold-steps", bad]))
