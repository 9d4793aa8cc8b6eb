"""Wall time of ``--executor ray`` against ``--executor local`` for Table I and Table II (fast).

    python benchmarks/ray_overhead.py                       # Table I (4 seeds) and Table II fast (2 seeds)
    python benchmarks/ray_overhead.py --table1 8 --table2 0 --ray-cpus 1,2 --rounds 2

Every run is the command a user types, ``python -m ebmbd.cli reproduce ...``, in a fresh process
on a fresh ``--out``, timed from its start to its end: imports, problem building, compiles and,
for Ray, the start of the local Ray instance (``--num-cpus C``) and of its workers included.
The executors are interleaved (round 1: local, ray, ...; round 2: local, ray, ...) so that a
change in the load of a shared machine falls on both; the ratio of each round (ray / local, the
runs next to each other in time) and of the means are printed. ``--num-cpus 1`` runs the chunks
one at a time in one worker, the same work in the same order as a local run, so its ratio is the
executor's overhead; with more CPUs the chunks also run in parallel. Every run's records are
checked against the first local run's (identical, runtimes aside).

Table I: MBD and EB-MBD, ``--table1`` seeds each, chunks of ``--table1-chunk``.
Table II (fast): ``uvms.methods()``'s budget (``reproduce table2``'s default), MBD and EB-MBD,
``--table2`` seeds each, chunks of 2, ``--no-extras``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _body(p: Path) -> dict:
    return {k: v for k, v in json.loads(p.read_text()).items() if k not in ("runtime_s", "compile_s")}


def _same(a: Path, b: Path) -> bool:
    ra, rb = sorted((a / "records").glob("*.json")), sorted((b / "records").glob("*.json"))
    return (
        bool(ra)
        and [p.name for p in ra] == [p.name for p in rb]
        and all(_body(p) == _body(b / "records" / p.name) for p in ra)
    )


def _time(argv: list[str], log: Path) -> float:
    env = dict(os.environ, JAX_PLATFORMS=os.environ.get("JAX_PLATFORMS", "cpu"))
    cmd = [sys.executable, "-m", "ebmbd.cli", *argv]
    t0 = time.perf_counter()
    with open(log, "w") as f:
        rc = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, env=env).returncode
    wall = time.perf_counter() - t0
    if rc != 0:
        raise SystemExit(f"{' '.join(cmd)} exited {rc}; see {log}")
    return wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--table1", type=int, default=4, help="Table I seeds per method (default 4; 0 skips)")
    ap.add_argument("--table1-chunk", type=int, default=4, help="Table I seeds per chunk (default 4)")
    ap.add_argument("--table2", type=int, default=2, help="Table II seeds per method (default 2; 0 skips)")
    ap.add_argument("--ray-cpus", default="1", help="CPUs of the local Ray instance, a list: 1,2 (default 1)")
    ap.add_argument("--rounds", type=int, default=2, help="rounds of interleaved runs (default 2)")
    ap.add_argument("--out", default=None, help="keep the runs here (default: a temporary directory)")
    ap.add_argument("--json", default=None, help="also write the timings to this JSON file")
    a = ap.parse_args()
    cpus = [int(c) for c in a.ray_cpus.split(",") if c.strip()]
    modes = [("local", [])] + [(f"ray ({c} CPU)", ["--executor", "ray", "--num-cpus", str(c)]) for c in cpus]
    tables = []
    if a.table1:
        argv = ["reproduce", "table1", "--trajectories", str(a.table1), "--projection-trajectories", "0"]
        argv += ["--chunk", str(a.table1_chunk), "--methods", "mbd,eb-mbd"]
        tables.append((f"Table I ({a.table1} seeds per method, chunks of {a.table1_chunk})", "t1", argv))
    if a.table2:
        argv = ["reproduce", "table2", "--trajectories", str(a.table2), "--no-extras"]
        tables.append((f"Table II fast ({a.table2} seeds per method, chunks of 2)", "t2", argv))
    root = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="ray-overhead-"))
    root.mkdir(parents=True, exist_ok=True)
    print(f"{os.cpu_count()} cores; load average at start {os.getloadavg()}", flush=True)
    results = []
    for title, key, argv in tables:
        times: dict[str, list[float]] = {m: [] for m, _ in modes}
        same = True
        ref = None
        for r in range(a.rounds):
            for m, flags in modes:
                d = root / key / f"{m.split()[0]}{''.join(f for f in flags[-1:])}-{r}"
                shutil.rmtree(d, ignore_errors=True)
                d.parent.mkdir(parents=True, exist_ok=True)
                wall = _time([*argv, "--out", str(d), *flags], d.parent / f"{d.name}.log")
                times[m].append(wall)
                ref = ref or d
                same = same and _same(ref, d)
                load = os.getloadavg()[0]
                print(f"{title}, round {r + 1}, {m}: {wall:.1f} s (load {load:.1f})", flush=True)
        local = times["local"]
        for m, _ in modes[1:]:
            paired = [b / x for b, x in zip(times[m], local, strict=True)]
            results.append(
                {
                    "run": title,
                    "executor": m,
                    "local_s": local,
                    "ray_s": times[m],
                    "round_ratios": paired,
                    "ratio_of_means": statistics.mean(times[m]) / statistics.mean(local),
                    "same_records": same,
                }
            )
    print(f"load average at end {os.getloadavg()}\n")
    print(
        "| Run | Executor | local s (each round) | ray s (each round) | ray / local (each round) "
        "| ray / local (means) | same records |"
    )
    print("|---|---|---|---|---|---|---|")
    for x in results:
        f = ", ".join
        print(
            f"| {x['run']} | {x['executor']} | {f(f'{v:.0f}' for v in x['local_s'])} | "
            f"{f(f'{v:.0f}' for v in x['ray_s'])} | {f(f'{v:.2f}' for v in x['round_ratios'])} | "
            f"{x['ratio_of_means']:.2f} | {'yes' if x['same_records'] else 'NO'} |"
        )
    if a.json:
        Path(a.json).write_text(json.dumps({"cores": os.cpu_count(), "results": results}, indent=1))
    if not a.out:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
