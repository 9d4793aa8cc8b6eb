"""Wall time of ``--executor ray`` against ``--executor local`` for Table I and Table II (fast).

    python benchmarks/ray_overhead.py                         # both tables, small seed counts
    python benchmarks/ray_overhead.py --table1 8 --table2 4 --num-cpus 2

Runs each reproduction twice in this process on a fresh ``--out``: locally, then as Ray tasks on
the local Ray instance ``--executor ray`` starts (:func:`ebmbd.experiments.executor.ensure_ray`,
``--num-cpus`` CPUs), started before timing (its start-up time is printed separately). Both runs
compile from scratch (the workers share a compilation cache among themselves only), use the
same chunks and give the same records (checked, runtimes aside). Prints each wall time and the
ratio ray / local. Table I: MBD and EB-MBD, ``--table1`` seeds, chunks of ``--table1-chunk``.
Table II (fast): ``uvms.methods()``'s budget, ``--table2`` seeds, chunks of 2, ``--no-extras``.
Wall-clock ratios depend on the load of the machine; on a shared machine quote them as such.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path


def _body(p: Path) -> dict:
    return {k: v for k, v in json.loads(p.read_text()).items() if k not in ("runtime_s", "compile_s")}


def _same(a: Path, b: Path) -> bool:
    ra, rb = sorted((a / "records").glob("*.json")), sorted((b / "records").glob("*.json"))
    return [p.name for p in ra] == [p.name for p in rb] and all(
        _body(p) == _body(b / "records" / p.name) for p in ra
    )


def _time(cli, argv: list[str]) -> float:
    t0 = time.perf_counter()
    rc = cli(argv)
    if rc != 0:
        raise SystemExit(f"{' '.join(argv)} exited {rc}")
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--table1", type=int, default=8, help="Table I seeds per method (default 8; 0 skips)")
    ap.add_argument("--table1-chunk", type=int, default=4, help="Table I seeds per chunk (default 4)")
    ap.add_argument("--table2", type=int, default=4, help="Table II seeds per method (default 4; 0 skips)")
    ap.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local Ray instance (all)")
    ap.add_argument("--out", default=None, help="keep the runs here (default: a temporary directory)")
    a = ap.parse_args()
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    import ray

    from ebmbd.cli import main as cli
    from ebmbd.experiments import executor

    t0 = time.perf_counter()
    # the local instance `--executor ray` itself starts (workers at this priority, shared JAX cache)
    executor.ensure_ray(executor.Executor("ray", num_cpus=a.num_cpus or os.cpu_count()))
    print(f"Ray start-up: {time.perf_counter() - t0:.1f} s ({ray.cluster_resources().get('CPU')} CPUs)")
    root = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="ray-overhead-"))
    runs = []
    if a.table1:
        runs.append(
            (
                "Table I",
                ["reproduce", "table1", "--trajectories", str(a.table1), "--projection-trajectories", "0"]
                + ["--chunk", str(a.table1_chunk), "--methods", "mbd,eb-mbd"],
            )
        )
    if a.table2:
        runs.append(
            ("Table II (fast)", ["reproduce", "table2", "--trajectories", str(a.table2), "--no-extras"])
        )
    rows = []
    for name, argv in runs:
        d = root / name.split()[1]
        shutil.rmtree(d, ignore_errors=True)
        local = _time(cli, [*argv, "--out", str(d / "local")])
        remote = _time(cli, [*argv, "--out", str(d / "ray"), "--executor", "ray"])
        rows.append((name, local, remote, _same(d / "local", d / "ray")))
        print(f"{name}: local {local:.1f} s, ray {remote:.1f} s, ratio {remote / local:.2f}", flush=True)
    print("\n| Run | local s | ray s | ray / local | same records |\n|---|---|---|---|---|")
    for name, local, remote, same in rows:
        print(f"| {name} | {local:.1f} | {remote:.1f} | {remote / local:.2f} | {same} |")
    if not a.out:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
