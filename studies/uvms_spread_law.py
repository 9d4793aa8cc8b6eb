"""The paper's offset law in the samples' own units: an AdaptiveBarrier variant probed on UVMS.

On the UVMS task the default ``ebmbd.EBMBD`` succeeds less often than Table II's fixed schedule:
on most seeds at least 90 % of the first samples clear the box, so ``AdaptiveBarrier``
calibrates c_max = 0 and the barrier is hard from the first step (``docs/suite.md``). Traced
step by step (``--trace``), Table II's schedule c = 0.1 (1 - p^0.3) m holds most samples
infeasible for most of the process (13-21 % feasible, 29-44 % alive from step 5 to 50 on tune
seeds 100-115) while the default keeps about half of them feasible, at an offset of a few
millimetres.

This probe keeps the default everywhere except where the default would calibrate c_max = 0
(at least ρ₀ = ``initial_alive`` of the first samples feasible). There, and only there,
c_max = β σ_g, σ_g the standard deviation of the first samples' margins, and the offset
follows the paper's front-loaded law c_k = c_max (1 - p_k^κ), κ = 0.3 (Table II's), whatever
the alive fraction shows; μ keeps the default's controller and c = 0 from ``close_at`` on.
The subclass is defined here; the library is unchanged. ``law-b<β>`` names β; ``-k0.5`` sets
κ = 0.5 and ``-mu5`` μ₀ = 5. ``law-c0.1`` is a diagnostic, not a candidate: c_max = 0.1 m, Table
II's constant, where the first samples are clear (which part of the gap to Table II is the scale);
``law-c0.1-close1`` also closes at p = 1 (Table II's), ``law-c0.1-mu5`` holds μ = 5 (Table II's) and
``law-c0.1-all`` follows the law on every seed, also where the first samples are not clear.
``law-b<β>-all`` follows the law with c_max = β σ_g on every seed, whatever the first samples
show; ``law-b<β>-floor`` keeps the default's schedule on every seed but never lets its offset fall
below the law, c = max(the default's c, c_max' (1 - p^κ)), c_max' = max(the default's c_max, β σ_g).
``law-b2-max-all`` is ``law-b2-all`` with the law's scale max(β σ_g, the default's calibrated
c_max). ``law-b2-floor-gate<φ>`` floors the offset only while at least a fraction φ of the step's samples is
feasible (the default's own state otherwise untouched): the library's
``AdaptiveBarrier(law_floor=2.0, law_gate=φ)``.

Usage (the fast budget of ``studies/uvms_default.py``; tune seeds 100-199, test seeds 0-49
and 200-249)::

    python studies/uvms_spread_law.py --seeds 100:130 --configs law-b1,law-b2,law-b3,law-b4
    python studies/uvms_spread_law.py --seeds 0:50 --configs law-b2
    python studies/uvms_spread_law.py --seeds 100:116 --configs table2,default --trace
    python studies/uvms_spread_law.py --families-2d 20 --configs law-b2   # the 2D families' tune seeds
    python studies/uvms_spread_law.py --table1 50 --configs law-b2-all    # Table I's task
    python studies/uvms_spread_law.py --first-feasible 40 --families narrow/point/dist-quad
    python studies/uvms_spread_law.py --trace-2d 16 --families narrow/point/dist-quad --configs law-b2-floor

``--families-2d N`` solves the first N tune seeds of every 2D family of the suite instead, with
the default and each ``law-*`` configuration at 350 samples x 100 steps (feasible %, arrived %,
the seeds missed), the same measure as ``studies/default_probe.py`` (``--families`` picks
some). ``--table1 N`` solves Table I's task on seeds 0..N-1 with the default and each ``law-*``
configuration; ``--first-feasible N`` prints, per 2D family, how often the default's first
samples are all feasible or at least 90 % feasible on the first N tune seeds; ``--trace-2d SEED``
traces one task of the first of ``--families`` step by step, with the default and each ``law-*``
configuration.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from ebmbd import barriers
from ebmbd.barriers import AdaptiveBarrier, AdaptiveState, aggregate_margin
from ebmbd.envs import uvms
from ebmbd.methods.mbd import EBMBD

sys.path.insert(0, str(Path(__file__).parent))
import uvms_default  # noqa: E402


@dataclass(frozen=True)
class SpreadLawBarrier(AdaptiveBarrier):
    """``AdaptiveBarrier``; where its calibration gives c_max = 0, c = β σ_g (1 - p^κ) (module doc)."""

    beta: float = 2.0
    kappa: float = 0.3
    fixed_c_max: float = 0.0  # > 0: c_max = this constant instead of β σ_g (a diagnostic, not a candidate)
    everywhere: bool = False  # the law on every seed, also where the first samples are not clear
    as_floor: bool = False  # on every seed: c = max(the default's offset, the law at max(c_max, β σ_g))
    scale_at_least_c_max: bool = False  # the law's scale max(β σ_g, the default's calibrated c_max)

    def update(self, state, k, num_steps: int, constraints, alive_fraction) -> AdaptiveState:
        new = super().update(state, k, num_steps, constraints, alive_fraction)
        g = aggregate_margin(constraints)
        g = jnp.where(jnp.isnan(g), -jnp.inf, g)
        sigma_g = barriers.margin_spread(g)
        c_q = -barriers._finite_quantile(g, 1.0 - self.initial_alive)
        first = jnp.asarray(k) == 0
        clear = ~(c_q > 0) | self.everywhere  # at least ρ₀ of the first samples feasible: c_max is 0
        # The state's ``floored`` flag carries "on the law" from step 0 on. The parent reads it only
        # for ``linear_close="floor"`` and ``spread_floor > 0``, both off in every config here.
        on_law = jnp.where(first, clear, state.floored > 0)
        scale = self.fixed_c_max if self.fixed_c_max > 0 else self.beta * sigma_g
        if self.scale_at_least_c_max:
            scale = jnp.maximum(scale, new.c_max)
        if self.as_floor:
            c_max = jnp.where(first, jnp.maximum(new.c_max, scale), state.c_max)
            law = c_max * jnp.maximum(1.0 - barriers.progress(k + 1, num_steps) ** self.kappa, 0.0)
            f = jnp.float32
            return AdaptiveState(
                f(jnp.maximum(new.offset, law)), new.hardness, f(c_max), new.start, new.floored
            )
        c_max = jnp.where(first, jnp.where(clear, scale, new.c_max), state.c_max)
        law = c_max * jnp.maximum(1.0 - barriers.progress(k + 1, num_steps) ** self.kappa, 0.0)
        f = jnp.float32
        return AdaptiveState(
            f(jnp.where(on_law, law, new.offset)), new.hardness, f(c_max), new.start, f(on_law)
        )


#: The configurations built here draw white noise only (``EXTRA``); ``--mix`` gives them the default's
#: white and smooth noise in a share the weights set, so the law and the noise mixture can be combined.
MIX = {"noise_correlation": 10.0, "correlated_fraction": "adaptive"}
EXTRA: dict = {"noise_correlation": 0.0}


def configs() -> dict:
    n, s = uvms_default.SAMPLES, uvms_default.STEPS
    variants = {f"law-b{b:g}": {"beta": b} for b in (0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0)}
    variants["law-b2-k0.5"] = {"beta": 2.0, "kappa": 0.5}
    variants["law-b2-mu5"] = {"beta": 2.0, "mu": 5.0}
    variants["law-c0.1"] = {"fixed_c_max": 0.1}  # Table II's c_max, read as a constant: a diagnostic
    variants["law-c0.1-close1"] = {"fixed_c_max": 0.1, "close_at": 1.0}  # and closing at p = 1
    variants["law-c0.1-mu5"] = {"fixed_c_max": 0.1, "mu": 5.0, "mu_gain": 0.0, "mu_decay_closed": 0.0}
    variants["law-c0.1-all"] = {"fixed_c_max": 0.1, "everywhere": True}  # on every seed
    variants.update({f"law-b{b:g}-floor": {"beta": b, "as_floor": True} for b in (0.5, 1.0, 2.0, 3.0)})
    for k in (0.1, 0.5, 1.0):
        variants[f"law-b2-k{k:g}-floor"] = {"beta": 2.0, "kappa": k, "as_floor": True}
        variants[f"law-b2-k{k:g}-all"] = {"beta": 2.0, "kappa": k, "everywhere": True}
    variants["law-b2-max-all"] = {"beta": 2.0, "everywhere": True, "scale_at_least_c_max": True}
    variants.update({f"law-b{b:g}-all": {"beta": b, "everywhere": True} for b in (1.0, 2.0, 3.0)})
    table = {
        name: EBMBD(num_samples=n, num_steps=s, barrier=SpreadLawBarrier(**kw), **EXTRA)
        for name, kw in variants.items()
    }
    for phi in (0.02, 0.05, 0.1, 0.2, 0.3):  # the gated floor is the library's law_floor option
        gated = AdaptiveBarrier(law_floor=2.0, law_gate=phi)
        table[f"law-b2-floor-gate{phi:g}"] = EBMBD(num_samples=n, num_steps=s, barrier=gated, **EXTRA)
    return table


SIZE_2D = {"num_samples": 350, "num_steps": 100}


def table_2d(names: list[str]) -> dict:
    """The default and each named ``law-*`` configuration's barrier at the 2D budget, 350 x 100."""
    laws = configs()
    table = {"default": EBMBD(**SIZE_2D, **EXTRA)}
    table.update(
        {n: EBMBD(**SIZE_2D, barrier=laws[n].barrier, **EXTRA) for n in names if n.startswith("law-")}
    )
    return table


def families_2d(num_seeds: int, names: list[str], families: str = "") -> None:
    """The default and the named ``law-*`` variants on the 2D families' first tune seeds."""
    import default_probe

    from ebmbd.envs import families as F

    table = table_2d(names)
    fams = families or ",".join(F.family_names(scale_variants=False, blackbox=False))
    default_probe.report_missed(fams, num_seeds, table, ",".join(table))


def first_feasible(num_seeds: int, families: str) -> None:
    """Per 2D family: the default's first-step feasible fraction on its first N tune seeds."""
    import ebmbd
    from ebmbd.envs import families as F

    method = ebmbd.EBMBD(**SIZE_2D, **EXTRA)
    for fam in (families or ",".join(F.family_names(scale_variants=False, blackbox=False))).split(","):
        tasks = [F.make_task(fam, s) for s in F.split_seeds("tune", num_seeds)]
        fr = np.array(
            [
                float(np.asarray(ebmbd.solve(t.problem, method, seed=t.seed).history.feasible_fraction)[0])
                for t in tasks
            ]
        )
        print(
            f"{fam:40s} first samples: all feasible on {int((fr == 1).sum())} of {len(fr)}, at least 90 % on "
            f"{int((fr >= 0.9).sum())}, median feasible fraction {np.median(fr):.3f}",
            flush=True,
        )


def trace_2d(family: str, seed: int, names: list[str]) -> None:
    """One 2D task solved with the default and each named ``law-*`` variant, traced every 6 steps."""
    import ebmbd
    from ebmbd.envs import families as F

    task = F.make_task(family, seed)
    for name, method in table_2d(names).items():
        h = ebmbd.solve(task.problem, method, seed, diagnostics=True).history
        print(f"{family} seed {seed}, {name}")
        for k in [*range(0, method.num_steps, 6), method.num_steps - 1]:
            end = np.asarray(task.problem.outputs(np.asarray(h.iterates)[k])["states"])[-1, :2]
            print(
                f"   step {k:3d}  alive {h.alive_fraction[k]:.2f}  feasible {h.feasible_fraction[k]:.2f}  "
                f"c {h.offset[k]:.3f}  mu {h.hardness[k]:.2f}  iterate margin {h.iterate_margin[k]:.3f}  "
                f"iterate final distance {np.linalg.norm(end - task.target):.2f}"
            )


def table1(num_seeds: int, names: list[str]) -> None:
    """The default and the named ``law-*`` variants on Table I's task, seeds 0..N-1, 350 x 100."""
    import ebmbd
    from ebmbd.envs import obstacles2d

    problem = obstacles2d.problem()
    for name, m in table_2d(names).items():
        r = ebmbd.solve_batch(problem, m, seeds=range(num_seeds))
        fd = obstacles2d.final_distance(r.states)
        print(
            f"Table I {name:14s} feasible {100 * np.mean(r.feasible):5.1f} %  "
            f"mean cost {np.mean(r.cost):7.1f}  mean final distance {np.mean(fd):.3f}",
            flush=True,
        )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", default="100:130", help="A:B, the solve seeds A..B-1")
    p.add_argument("--configs", default="law-b1,law-b2,law-b3,law-b4")
    p.add_argument(
        "--trace", action="store_true", help="also print offset, alive and feasible fractions by step"
    )
    p.add_argument("--families-2d", type=int, default=0, metavar="N", help="the 2D families' N tune seeds")
    p.add_argument("--families", default="", help="with --families-2d: these families (default: every one)")
    p.add_argument(
        "--first-feasible",
        type=int,
        default=0,
        metavar="N",
        help="the default's first-step feasible fraction",
    )
    p.add_argument(
        "--trace-2d", type=int, default=None, metavar="SEED", help="one task of the first --families, traced"
    )
    p.add_argument("--table1", type=int, default=0, metavar="N", help="Table I's task, seeds 0..N-1")
    p.add_argument(
        "--mix",
        action="store_true",
        help="every law-* config (and the 2D default) with the default's noise mixture",
    )
    a = p.parse_args()
    if a.mix:
        EXTRA.update(MIX)
    if a.trace_2d is not None:
        trace_2d(a.families.split(",")[0], a.trace_2d, a.configs.split(","))
        return
    if a.first_feasible:
        first_feasible(a.first_feasible, a.families)
        return
    if a.table1:
        table1(a.table1, a.configs.split(","))
        return
    if a.families_2d:
        families_2d(a.families_2d, a.configs.split(","), a.families)
        return
    lo, hi = (int(v) for v in a.seeds.split(":"))
    seeds = list(range(lo, hi))
    table = {**uvms_default.configs(), **configs()}
    unknown = [n for n in a.configs.split(",") if n not in table]
    if unknown:
        raise SystemExit(f"unknown configs {unknown}; choose from {', '.join(table)}")
    problem = uvms.problem()
    size = f"{uvms_default.SAMPLES} samples x {uvms_default.STEPS} steps"
    print(f"UVMS, fast budget {size}, seeds {lo}-{hi - 1}")
    for name in a.configs.split(","):
        r, success, collided, ci, seconds = uvms_default.solve_and_score(problem, table[name], seeds)
        rate = f"{100 * success.mean():3.0f} % [{100 * ci[0]:.0f}-{100 * ci[1]:.0f}]"
        cost = np.mean(np.asarray(r.cost))
        line = f"({int(success.sum())}/{len(seeds)})  collided {100 * collided.mean():3.0f} %"
        line += f"  mean cost {cost:.1f}"
        print(f"{name:12s} success {rate} {line}  ({seconds:.0f} s)", flush=True)
        if a.trace:
            h = r.history
            off, alive, feas = (np.asarray(v) for v in (h.offset, h.alive_fraction, h.feasible_fraction))
            print("   step  offset (m, mean over seeds)  alive  feasible")
            for k in [*range(0, off.shape[1], 5), off.shape[1] - 1]:
                c = off[:, k].mean() if k > 0 else float("nan")  # step 0's calibration offset is a sentinel
                print(f"   {k:4d}  {c:8.4f}  {alive[:, k].mean():5.2f}  {feas[:, k].mean():5.2f}")


if __name__ == "__main__":
    main()
