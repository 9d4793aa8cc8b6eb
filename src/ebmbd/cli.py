"""Command line: ``ebmbd demo``, ``ebmbd solve``, ``ebmbd reproduce NAME``, ``ebmbd sweep``, ``ebmbd list``.

Exit status: 0 on success, 2 with a one-line reason for bad input, 1 for any
other failure.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
from pathlib import Path

from ebmbd.experiments import REPRODUCERS


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {v}")
    return v


def _demo(args) -> int:
    """The 2D task solved by MBD and by ``EBMBD`` with its defaults, side by side."""
    import numpy as np

    import ebmbd
    from ebmbd.envs import obstacles2d
    from ebmbd.experiments.common import RunDirError
    from ebmbd.plotting import trajectory_figure

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise RunDirError(f"--out {out} exists and is not a directory")
    if (out / "demo.png").exists() and not args.force:
        raise RunDirError(f"--out {out} already holds demo.png; pass --force to overwrite it")
    out.mkdir(parents=True, exist_ok=True)
    problem = obstacles2d.problem()
    size = dict(num_samples=350, num_steps=100)
    methods = {
        "MBD": obstacles2d.methods()["mbd"],
        "EB-MBD (defaults)": ebmbd.EBMBD(**size),
    }
    panels = {}
    for name, method in methods.items():
        res = ebmbd.solve_batch(problem, method, seeds=range(args.seeds))
        fd = obstacles2d.final_distance(res.states)
        print(
            f"{name:18s} mean cost {np.mean(res.cost):7.1f}  mean final distance {np.mean(fd):.3f}  "
            f"feasible {100 * np.mean(res.feasible):3.0f} %  {res.runtime_s[0]:.3f} s/trajectory "
            f"(compile {res.compile_s:.1f} s)"
        )
        panels[f"{name}: {args.seeds} seeds, {100 * np.mean(res.feasible):.0f}% feasible"] = {
            "paths": list(res.states),
            "feasible": list(res.feasible),
        }
    info = problem.info
    path = out / "demo.png"
    trajectory_figure(panels, info["circles"], info["start"], info["target"], str(path), legend=True)
    print(f"wrote {path}")
    return 0


def _solve(args) -> int:
    import dataclasses

    import numpy as np

    import ebmbd
    from ebmbd import presets
    from ebmbd.envs import get_env

    if args.plot is not None:  # checked before the solve, not after it
        _check_plot_path(args.plot, args.env, args.force)
    env = get_env(args.env)
    methods = env.methods()
    if args.method not in methods and args.method not in presets.PRESETS:
        raise ValueError(
            f"unknown method {args.method!r} for {args.env}; choose one of: {', '.join(presets.PRESETS)}"
        )
    problem = env.problem()
    # the task's own configuration where it has one, else the preset at the task's budget
    method = methods.get(args.method) or presets.method(args.method, **presets.budget_of(methods["eb-mbd"]))
    overrides = {
        k: v
        for k, v in (
            ("num_samples", args.samples),
            ("num_steps", args.steps),
            ("temperature", args.temperature),
        )
        if v is not None
    }
    unknown = sorted(set(overrides) - {f.name for f in dataclasses.fields(method)})
    if unknown:
        flags = {"num_samples": "--samples", "num_steps": "--steps", "temperature": "--temperature"}
        raise ValueError(f"{', '.join(flags[k] for k in unknown)} does not apply to method {args.method!r}")
    if overrides:
        method = dataclasses.replace(method, **overrides)
    res = ebmbd.solve(problem, method, seed=args.seed)
    print(
        f"cost {res.cost:.4f}  margin {res.margin:.4f}  feasible {bool(res.feasible)}  "
        f"runtime {res.runtime_s:.3f} s"
    )
    print(res.message)
    if args.plot:
        from ebmbd.plotting import trajectory_figure

        info = problem.info
        title = f"{args.method}, seed {args.seed}: cost {res.cost:.1f}, margin {res.margin:.3f}"
        trajectory_figure(
            {
                title: {
                    "paths": [np.asarray(res.states)],
                    "feasible": [bool(res.feasible)],
                    "alpha": 1.0,
                    "lw": 2,
                }
            },
            info["circles"],
            info["start"],
            info["target"],
            args.plot,
        )
        print(f"wrote {args.plot}")
    return 0


def _check_plot_path(plot: str, env: str, force: bool) -> None:
    """``solve --plot PATH``: a writable .png path, not an existing file unless --force."""
    if env != "obstacles2d":
        raise ValueError("--plot is available for obstacles2d only")
    path = Path(plot)
    if not plot.strip() or path.suffix.lower() != ".png":
        raise ValueError(f"--plot must name a .png file, got {plot!r}")
    if path.is_dir():
        raise ValueError(f"--plot {plot} is a directory; name a .png file")
    if path.exists() and not force:
        raise ValueError(f"--plot {plot} exists; pass --force to overwrite it")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise ValueError(f"--plot {plot}: directory {parent} does not exist; create it first")
    if not os.access(parent, os.W_OK):
        raise ValueError(f"--plot {plot}: directory {parent} is not writable")


def _mpc(args) -> int:
    from ebmbd.experiments.mpc import run_one

    return run_one(args)


def _list(args) -> int:
    from ebmbd.envs import ENVIRONMENTS
    from ebmbd.presets import PRESETS

    print("methods:      " + ", ".join(PRESETS))
    print("environments: " + ", ".join(ENVIRONMENTS))
    print("reproduce:    " + ", ".join(REPRODUCERS))
    return 0


def _unavailable(name: str, error: ImportError):
    def run(args) -> int:
        raise RuntimeError(f"reproduce {name} is unavailable here: {error}")

    return run


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ebmbd", description="Emerging-Barrier Model-Based Diffusion")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    d = sub.add_parser("demo", help="solve the 2D task with MBD and EB-MBD and plot it")
    d.add_argument("--out", default="ebmbd-demo", help="directory for demo.png (default ./ebmbd-demo)")
    d.add_argument("--seeds", type=_positive_int, default=20, help="trajectories per method (default 20)")
    d.add_argument("--force", action="store_true", help="overwrite demo.png if --out already has one")
    d.set_defaults(func=_demo)

    s = sub.add_parser("solve", help="solve one task from one seed")
    s.add_argument("env", help="environment name, e.g. obstacles2d or uvms")
    s.add_argument("--method", default="eb-mbd", help="method name (default eb-mbd)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--samples", type=_positive_int, help="override num_samples")
    s.add_argument("--steps", type=_positive_int, help="override num_steps")
    s.add_argument("--temperature", type=float, help="override temperature λ")
    s.add_argument("--plot", help="write a PNG of the trajectory here (obstacles2d)")
    s.add_argument("--force", action="store_true", help="overwrite the --plot file if it exists")
    s.set_defaults(func=_solve)

    r = sub.add_parser("reproduce", help="reproduce a table or figure of the paper")
    rsub = r.add_subparsers(dest="experiment", required=True, metavar="NAME")
    for name, module in REPRODUCERS.items():
        try:
            mod = importlib.import_module(module)
        except ImportError as e:  # one broken or optional reproduction must not disable the whole CLI
            ep = rsub.add_parser(name, help=f"unavailable: {e}")
            ep.set_defaults(func=_unavailable(name, e), accepts_any=True)
            continue
        ep = rsub.add_parser(name, help=(mod.__doc__ or "").strip().splitlines()[0])
        mod.add_arguments(ep)
        ep.set_defaults(func=mod.main)

    m = sub.add_parser("mpc", help="one closed-loop episode: a planner as a receding-horizon controller")
    from ebmbd.experiments.mpc import add_episode_arguments

    add_episode_arguments(m)
    m.set_defaults(func=_mpc)

    from ebmbd.experiments import sweep as _sweep

    sw = sub.add_parser("sweep", help=(_sweep.__doc__ or "").strip().splitlines()[0].split(": ", 1)[-1])
    _sweep.add_arguments(sw)
    sw.set_defaults(func=_sweep.main)

    ls = sub.add_parser("list", help="list methods, environments and reproductions")
    ls.set_defaults(func=_list)
    return p


def main(argv: list[str] | None = None) -> int:
    from ebmbd.experiments.common import RunDirError

    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra and not getattr(args, "accepts_any", False):
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    previous = _terminate_as_interrupt()
    try:
        from ebmbd._devices import check_environment

        check_environment()  # EBMBD_CPU_DEVICES: one line, before any work
        return int(args.func(args) or 0)
    except (ValueError, TypeError, RunDirError) as e:
        print(f"ebmbd: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ebmbd: interrupted; finished trajectories are saved, rerun with --resume", file=sys.stderr)
        return 130
    except _Terminated:
        print("ebmbd: terminated; finished trajectories are saved, rerun with --resume", file=sys.stderr)
        sys.stderr.flush()
        sys.stdout.flush()
        # Exit now: a normal interpreter exit would wait for XLA computations still running
        # on other threads (minutes for a projection batch). Pending writes already cleaned up.
        os._exit(143)
    except Exception as e:  # noqa: BLE001 - the CLI reports every failure in one line
        print(f"ebmbd: failed: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


class _Terminated(BaseException):
    """Raised in the main thread on SIGTERM, so pending atomic writes clean up before exit."""


def _terminate_as_interrupt():
    """Turn SIGTERM into ``_Terminated`` (main thread only); returns the previous handler or None."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum, frame):
        raise _Terminated()

    return signal.signal(signal.SIGTERM, handler)


if __name__ == "__main__":
    sys.exit(main())
