"""Shared plumbing for long runs: output directories, atomic per-trajectory records, resume.

A run writes one JSON record per finished trajectory under ``DIR/records/``,
atomically (write to a temporary file in the same directory, then
``os.replace``), so an interrupted run never leaves a half-written record.
``--resume`` skips every trajectory whose record exists; the final tables are
computed from the records alone, so they are the same whether the run was
interrupted or not (wall-clock runtimes aside).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np


class RunDirError(ValueError):
    """The output directory cannot be used as asked."""


def prepare_out_dir(out: str | os.PathLike, force: bool = False, resume: bool = False) -> Path:
    """Create ``out`` if missing; refuse to reuse a non-empty one without ``force`` or ``resume``.

    ``force`` deletes the previous records (not other files); ``resume`` keeps them.
    """
    if force and resume:
        raise RunDirError("--force and --resume are mutually exclusive: pick one")
    path = Path(out)
    if path.exists() and not path.is_dir():
        raise RunDirError(f"--out {path} exists and is not a directory")
    if path.exists() and any(path.iterdir()) and not (force or resume):
        raise RunDirError(
            f"--out {path} is not empty; pass --resume to continue that run or --force to overwrite it"
        )
    path.mkdir(parents=True, exist_ok=True)
    records = path / "records"
    if force and records.exists():
        for f in records.glob("*.json"):
            f.unlink()
    records.mkdir(exist_ok=True)
    remove_stray_tmp(path)
    return path


TMP_SUFFIX = ".tmp"


def _tmp_prefix(path: Path) -> str:
    return f".{path.name}."


def remove_stray_tmp(out: str | os.PathLike) -> list[Path]:
    """Delete temporary files left by an atomic write that was killed (e.g. SIGKILL) before its rename.

    They are never read as records (their names differ), but a resumed or forced run cleans them up.
    """
    out = Path(out)
    stray = []
    for d in (out, out / "records"):
        if d.is_dir():
            stray += [f for f in d.glob(f".*{TMP_SUFFIX}") if f.is_file()]
    for f in stray:
        f.unlink(missing_ok=True)
    return stray


def _jsonable(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, np.generic):
        return _jsonable(v.item())
    if isinstance(v, float) and not math.isfinite(v):
        return None if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    return v


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically: a temporary file in the same directory, then ``os.replace``.

    Readers see the old file or the complete new one, never a partial one, even if the
    process is killed mid-write (a killed write leaves at most a ``.NAME.*.tmp`` file, which
    ``remove_stray_tmp`` deletes).
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=_tmp_prefix(path), suffix=TMP_SUFFIX)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600 files; give the usual permissions
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_json_atomic(path: str | os.PathLike, obj: Any) -> None:
    """Write ``obj`` as JSON to ``path`` atomically (see ``write_text_atomic``)."""
    write_text_atomic(path, json.dumps(_jsonable(obj)))


def record_path(out: Path, group: str, seed: int) -> Path:
    return out / "records" / f"{group}__seed{seed:05d}.json"


def load_record(out: Path, group: str, seed: int) -> dict | None:
    p = record_path(out, group, seed)
    if not p.exists():
        return None
    with open(p) as f:
        return json.load(f)


def pending_seeds(out: Path, group: str, seeds: Iterable[int]) -> list[int]:
    return [s for s in seeds if not record_path(out, group, s).exists()]


def solve_and_record(out: Path, group: str, problem, method, seeds: list[int], size: int, record) -> None:
    """Solve ``seeds`` as one batch padded to ``size`` seeds and write one record per seed.

    Padding keeps every chunk at one compiled batch size; the padded results are
    dropped. ``record(result, i)`` turns the i-th seed of the batch into a dict.
    """
    from ebmbd.solver import solve_batch

    padded = list(seeds) + [seeds[-1]] * (size - len(seeds))
    res = solve_batch(problem, method, seeds=padded)
    for i, seed in enumerate(seeds):
        write_json_atomic(record_path(out, group, seed), record(res, i))


def chunks(seq: Sequence[int], size: int) -> list[list[int]]:
    return [list(seq[i : i + size]) for i in range(0, len(seq), size)]


def to_float(v) -> float:
    if v == "inf":
        return math.inf
    if v == "-inf":
        return -math.inf
    return math.nan if v is None else float(v)


def mean_ci(values: Sequence[float], confidence: float = 0.95) -> tuple[float, float]:
    """Mean and the half-width of its Student-t confidence interval."""
    from scipy import stats

    a = np.asarray(values, dtype=float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return math.nan, math.nan
    if a.size == 1:
        return float(a[0]), math.nan
    half = stats.t.ppf(0.5 + confidence / 2, a.size - 1) * a.std(ddof=1) / math.sqrt(a.size)
    return float(a.mean()), float(half)


def wilson_interval(successes: int, trials: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval (lo, hi) of a binomial proportion; (nan, nan) for no trials."""
    from scipy import stats

    if trials <= 0:
        return math.nan, math.nan
    z = stats.norm.ppf(0.5 + confidence / 2)
    p = successes / trials
    den = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / den
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / den
    return float(max(0.0, centre - half)), float(min(1.0, centre + half))


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines) + "\n"
