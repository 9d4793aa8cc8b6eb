"""Research probe: candidate EB-MBD defaults on the suite's TUNE seeds (even seeds only).

    PYTHONPATH=src python studies/default_probe.py --configs mbd,adaptive-fw,rel-fw --seeds 6 \\
        --families "circles-cluttered/unicycle/dist-quad" --samples 350 --steps 100

Prints, per family and configuration, feasible %, arrived % and mean final distance.
Not a benchmark: the machine is shared, and the numbers steer the choice of defaults.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import ebmbd
from ebmbd.envs import families as F
from ebmbd.experiments import suite


def configs(n: int, s: int) -> dict:
    """Candidate configurations; ``fw`` = whole-run fallback with the lowest-cost output rule."""
    size = dict(num_samples=n, num_steps=s)
    A = ebmbd.AdaptiveBarrier
    paper = dict(temperature=0.01, barrier=ebmbd.EmergingBarrier(c_max=0.8, kappa=0.31, mu=1.0))
    fw = dict(fallback_window=1.0, output_rule="lowest-cost")
    rel = dict(temperature="auto", barrier=A())
    fwi = dict(fallback_window=1.0, output_rule="iterate")
    rules = {"fw": fw, "fwi": fwi}

    def W(**kw):  # the white-noise default with one change
        return ebmbd.EBMBD(**size, noise_correlation=0.0, **kw)

    table = {
        "default": ebmbd.EBMBD(**size),
        **{f"default-mu{mu}": W(barrier=A(mu=mu)) for mu in (0.1, 0.3, 3.0, 10.0)},
        **{f"default-mugain{g}": W(barrier=A(mu_gain=g)) for g in (0.1, 0.2)},
        **{f"default-alive{r}": W(barrier=A(target_alive=r)) for r in (0.3, 0.7)},
        **{f"default-init{r}": W(barrier=A(initial_alive=r)) for r in (0.1, 0.25, 0.5)},
        # independent chains splitting the N samples (the same evaluations per step)
        **{f"default-chains{c}": W(chains=c) for c in (2, 5, 7, 10)},
        **{f"default-beta{b}": W(beta_end=b) for b in (0.02, 0.04, 0.08)},
        **{
            f"default-smooth{ell}": ebmbd.EBMBD(**size, noise_correlation=ell, correlated_fraction=1.0)
            for ell in (2.0, 5.0, 10.0, 20.0)
        },
        "default-restore": W(restore=True),
        "default-safe": W(safeguard=True),
        "default-4x": ebmbd.EBMBD(
            num_samples=4 * n, num_steps=s, noise_correlation=0.0
        ),  # a reference at 4x the budget
        **{f"default-floor{b}": W(barrier=A(spread_floor=b)) for b in (0.5, 1.0, 2.0)},
        **{f"default-close{p}": W(barrier=A(close_at=p)) for p in (0.7, 0.95)},
        **{
            f"default-smooth{ell}-half": ebmbd.EBMBD(**size, noise_correlation=ell, correlated_fraction=0.5)
            for ell in (5.0, 10.0, 20.0)
        },
        # the default without its smooth samples (the suite's eb-mbd-white)
        "default-white": suite.methods(n, s)["eb-mbd-white"],
        "mbd": ebmbd.MBD(**size),
        "paper": ebmbd.EBMBD(**size, **paper),
        "adaptive": ebmbd.EBMBD(**size, temperature=0.01, barrier=A()),
        "adaptive-fw": ebmbd.EBMBD(**size, temperature=0.01, barrier=A(), **fw),
        "ess05": ebmbd.EBMBD(**size, temperature="ess", barrier=A(), target_ess=0.05, fallback_window=0.1),
        "ess05-restore": ebmbd.EBMBD(
            **size, temperature="ess", barrier=A(), target_ess=0.05, restore=True, fallback_window=0.1
        ),
        "ess05-safe": ebmbd.EBMBD(
            **size, temperature="ess", barrier=A(), target_ess=0.05, safeguard=True, fallback_window=0.1
        ),
        "ess05-fw": ebmbd.EBMBD(**size, temperature="ess", barrier=A(), target_ess=0.05, **fw),
        "ess01-fw": ebmbd.EBMBD(**size, temperature="ess", barrier=A(), target_ess=0.01, **fw),
        "rel-fw": ebmbd.EBMBD(**size, **rel, **fw),
        "rel-smooth-fw": ebmbd.EBMBD(**size, **rel, noise_correlation=3.0, correlated_fraction=1.0, **fw),
        "rel-sum-fw": ebmbd.EBMBD(**size, temperature="auto", barrier=A(aggregation="sum"), **fw),
        "rel-safe-fw": ebmbd.EBMBD(**size, **rel, safeguard=True, **fw),
        "rel-restore-fw": ebmbd.EBMBD(**size, **rel, restore=True, **fw),
        # ``fwi``: whole-run fallback, the final iterate whenever it is feasible
        "rel-fwi": ebmbd.EBMBD(**size, **rel, **fwi),
        "rel-sum-fwi": ebmbd.EBMBD(**size, temperature="auto", barrier=A(aggregation="sum"), **fwi),
        **{
            f"{prefix}{q}-{lam}-{rule}": ebmbd.EBMBD(
                **size,
                temperature=temperature,
                spread_quantile=q,
                spread_lambda=lam,
                barrier=A(),
                noise_correlation=0.0,
                **rules[rule],
            )
            for prefix, temperature, lams in (
                ("spr", "cost-spread", (0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2)),
                ("spa", "spread", (0.01, 0.02, 0.05, 0.1, 0.2)),
            )
            for q in (0.1, 0.25, 0.5)
            for lam in lams
            for rule in ("fw", "fwi")
        },
    }
    # every row but the default was measured with white noise unless it names its own mixture
    return {k: m if k == "default" else suite.with_white(m) for k, m in table.items()}


def outcomes(tasks: list, method) -> tuple:
    """Solve ``tasks`` (one family) in one batch: per task feasible, arrived (feasible and within
    the threshold), final distance and status, and the wall seconds of the whole call."""
    t0 = time.time()
    feas, arr, fd, status = [], [], [], []
    for t, r in zip(tasks, suite.solve_tasks(tasks, method, len(tasks)), strict=True):
        d = float(np.linalg.norm(r["states"][-1, :2] - t.target))
        feas.append(bool(r["feasible"]))
        arr.append(bool(r["feasible"]) and d <= t.threshold)
        fd.append(d)
        status.append(int(r["status"]))
    return np.array(feas), np.array(arr), np.array(fd), status, time.time() - t0


def report_missed(
    families: str, seeds: int, cfg: dict, names: str, split: str = "tune", skip: int = 0
) -> None:
    """For each family (comma-separated) and configuration name: feasible %, arrived %, mean
    final distance and the seeds missed, one line each. The seeds are ``split``'s seeds after its
    first ``skip`` (``split="test", skip=60``: test seeds 121, 123, ...)."""
    for fam in families.split(","):
        tasks = [F.make_task(fam, s) for s in F.split_seeds(split, skip + seeds)[skip:]]
        for name in names.split(","):
            feas, arr, d, _, seconds = outcomes(tasks, cfg[name])
            missed = [t.seed for t, ok in zip(tasks, arr, strict=True) if not ok]
            print(
                f"{fam:40s} {name:14s} feasible {100 * feas.mean():5.1f}  arrived {100 * arr.mean():5.1f}  "
                f"final dist {d.mean():6.3f}  missed {missed}  ({seconds:.0f}s)",
                flush=True,
            )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--configs", default="mbd,paper,adaptive,auto")
    ap.add_argument("--families", default=",".join(F.family_names(scale_variants=False, blackbox=False)))
    ap.add_argument("--seeds", type=int, default=6, help="number of tune seeds per family")
    ap.add_argument("--samples", type=int, default=350)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument(
        "--noise", choices=("threefry", "hash"), default=None, help="every config with this generator"
    )
    ap.add_argument(
        "--white", action="store_true", help="the default (and every config) with white noise only"
    )
    a = ap.parse_args()
    cfg = configs(a.samples, a.steps)
    if a.noise is not None:
        cfg = {k: suite.with_noise(m, a.noise) for k, m in cfg.items()}
    cfg = {k: suite.with_white(m, a.white) for k, m in cfg.items()}
    names = a.configs.split(",")
    for fam in a.families.split(","):
        tasks = [F.make_task(fam, s) for s in F.split_seeds("tune", a.seeds)]
        for name in names:
            feas, arr, fd, status, seconds = outcomes(tasks, cfg[name])
            print(
                f"{fam:40s} {name:12s} feasible {100 * np.mean(feas):5.1f}  arrived&feasible "
                f"{100 * np.mean(arr):5.1f}  final dist {np.mean(fd):6.3f}  "
                f"status {np.bincount(status, minlength=4).tolist()}  "
                f"({seconds:.0f}s)",
                flush=True,
            )


if __name__ == "__main__":
    main()
