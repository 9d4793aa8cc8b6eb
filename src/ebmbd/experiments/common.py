"""Shared plumbing for long runs: a locked output directory, per-trajectory records that say
what made them, resume that checks them, and summaries that refuse to skip a missing one.

A run (:func:`open_run`) holds an exclusive lock on ``DIR/.lock`` for as long as it runs, so a
second run on the same ``--out`` (``--force`` included) refuses at once instead of deleting
the first one's records. It writes one JSON record per finished trajectory under
``DIR/records/``, atomically (a temporary file in the same directory, then ``os.replace``), so
an interrupted run never leaves a half-written record.

Every record carries a ``meta`` entry: the command that made it, the settings that change its
result (the method's configuration, the problem's settings, the vectorised batch size) and their
fingerprint, the package version, the results revision (``RESULTS_REVISION``) and the seed.
``--resume`` reuses a record only if all of these match the current run; otherwise it refuses
with one line naming the record and the mismatch, or, with ``--recompute-stale``, moves the
record to ``records/stale/`` and computes it again. A record that cannot be read (truncated,
empty, ``{}``, missing fields) is named, moved to ``records/corrupt/`` and recomputed. Final
tables are computed from the records alone, so they are the same whether the run was interrupted
or not (wall-clock runtimes aside), and a summary with records missing names how many and fails
instead of shrinking N.

The boundary for other executors (a process pool, a cluster) is :meth:`Run.pending` (which
seeds still need solving, checked against the records), :func:`solve_chunk` (a pure solve of
some seeds, no files touched) and :meth:`Run.write` (one atomic record); :func:`solve_and_record`
is the three put together.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import hashlib
import json
import math
import os
import re
import sys
import tempfile
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ebmbd.experiments.arguments import add_run_arguments as add_run_arguments  # its home: arguments

RECORD_FORMAT = 2

#: The revision of the library's numbers. Raised by every change that moves the results of
#: unchanged settings (a new draw of the same noise distribution, an evaluator compiled in a
#: form that rounds differently), so that ``--resume`` does not reuse a record whose settings
#: and package version still match but whose numbers the current code would not reproduce.
RESULTS_REVISION = 2

LOCK_NAME = ".lock"
MANIFEST_NAME = "run.json"


class RunDirError(ValueError):
    """The output directory cannot be used as asked (bad input: the CLI exits 2)."""


class StaleRecordError(RunDirError):
    """``--resume`` found a record made by another command, other settings or another version."""


class IncompleteRunError(RuntimeError):
    """A summary was asked for records that are not there (the CLI exits 1)."""


def _version() -> str:
    from ebmbd import __version__

    return __version__


def parse_names(text: str, allowed: Sequence[str], flag: str) -> list[str]:
    """A comma-separated ``--flag`` value as a non-empty list of allowed names."""
    names = [t.strip() for t in str(text).split(",") if t.strip()]
    bad = [t for t in names if t not in allowed]
    if bad or not names:
        what = f"unknown {flag.lstrip('-').rstrip('s')}(s) {bad}" if bad else f"empty {flag} {text!r}"
        raise ValueError(f"{what}; choose from {', '.join(allowed)}")
    return names


def _check_out_arg(out) -> Path:
    if out is None or not str(out).strip():
        raise RunDirError("--out is empty; give the name of an output directory, e.g. --out runs/table1")
    path = Path(out)
    if path.exists() and not path.is_dir():
        raise RunDirError(f"--out {path} exists and is not a directory")
    return path


def prepare_out_dir(out: str | os.PathLike, force: bool = False, resume: bool = False) -> Path:
    """Create ``out`` if missing; refuse to reuse a non-empty one without ``force`` or ``resume``.

    ``force`` deletes the previous records (not other files); ``resume`` keeps them. This
    takes no lock: a run uses :func:`open_run`, which locks the directory first.
    """
    if force and resume:
        raise RunDirError("--force and --resume are mutually exclusive: pick one")
    path = _check_out_arg(out)
    if path.exists() and any(p.name != LOCK_NAME for p in path.iterdir()) and not (force or resume):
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
    return Path(out) / "records" / f"{group}__seed{seed:05d}.json"


def load_record(out: Path, group: str, seed: int) -> dict | None:
    """The raw JSON of one record, None if absent (no checks: see :meth:`Run.pending`)."""
    p = record_path(out, group, seed)
    if not p.exists():
        return None
    with open(p) as f:
        return json.load(f)


def pending_seeds(out: Path, group: str, seeds: Iterable[int]) -> list[int]:
    """Seeds without a record file (no checks of their content: see :meth:`Run.pending`)."""
    return [s for s in seeds if not record_path(out, group, s).exists()]


# -- settings and their fingerprint ---------------------------------------------------------------


_ADDRESS = re.compile(r" at 0x[0-9a-fA-F]+>")


def method_settings(method) -> str:
    """The method's full configuration as text (its dataclass ``repr``, nested barrier included).

    A callable field (``DirectNLP(init=...)``) is named by its qualified name: Python's repr
    of a function also prints its memory address, which differs in every process, so a
    record made by one run would never match the settings of its resume.
    """
    return _ADDRESS.sub(">", repr(method))


def problem_settings(problem, **extra) -> dict:
    """What identifies a problem's result: name, shapes, action scale and its JSON-able ``info``.

    ``extra`` adds the settings the problem was built from (a field seed, a radius, a backend)
    that the fields above may not show.
    """
    out: dict[str, Any] = {"type": type(problem).__name__, "name": getattr(problem, "name", None)}
    for attr in ("decision_shape", "horizon", "action_scale", "control_weights"):
        v = getattr(problem, attr, None)
        if v is not None:
            out[attr] = _jsonable(np.asarray(v)) if not isinstance(v, str) else v
    info = {}
    for k, v in (getattr(problem, "info", None) or {}).items():
        try:
            info[str(k)] = json.loads(json.dumps(_jsonable(v)))
        except (TypeError, ValueError):
            continue  # a model object or a callable: identified by the explicit settings instead
    if info:
        out["info"] = info
    out.update(_jsonable(extra))
    return out


def fingerprint(settings: dict) -> str:
    """A short sha256 of the settings' canonical JSON."""
    text = json.dumps(_jsonable(settings), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _excerpt(a: str, b: str, width: int = 60) -> tuple[str, str]:
    """The part of two texts around their first difference (a long repr differs deep inside)."""
    if len(a) <= width and len(b) <= width:
        return a, b
    i = next((j for j, (x, y) in enumerate(zip(a, b, strict=False)) if x != y), min(len(a), len(b)))
    start = max(0, a.rfind(",", 0, i) + 1, i - width // 2)
    return tuple(("..." if start else "") + t[start : start + width].strip() + "..." for t in (a, b))


def _diff(old: Any, new: Any, prefix: str = "") -> list[str]:
    """Readable differences between two settings dicts: 'key was A, now B'."""
    if isinstance(old, dict) and isinstance(new, dict):
        out = []
        for k in sorted(set(old) | set(new)):
            out += _diff(old.get(k, "<absent>"), new.get(k, "<absent>"), f"{prefix}{k}.")
        return out
    if old != new:
        a, b = _excerpt(
            json.dumps(old) if not isinstance(old, str) else old,
            json.dumps(new) if not isinstance(new, str) else new,
        )
        return [f"{prefix.rstrip('.')} was {a}, now {b}"]
    return []


# -- the locked run directory -----------------------------------------------------------------------


def _read_pid(path: Path) -> str:
    try:
        return path.read_text().strip() or "?"
    except OSError:
        return "?"


class _Lock:
    """An exclusive ``flock`` on ``DIR/.lock`` that holds the holder's pid.

    The kernel drops the lock when its process dies, however it dies, so a lock file left by
    a killed run never blocks the next one: only a live process holds the lock.
    """

    def __init__(self, directory: Path):
        import fcntl

        self.path = directory / LOCK_NAME
        self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666 & ~_umask())
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            os.close(self.fd)
            self.fd = None
            if e.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                raise RunDirError(
                    f"--out {directory} is in use by another ebmbd run (pid {_read_pid(self.path)}); "
                    "wait for it to finish or pick another --out (--force does not override this)"
                ) from None
            raise
        os.ftruncate(self.fd, 0)
        os.write(self.fd, f"{os.getpid()}\n".encode())

    def release(self) -> None:
        if self.fd is not None:
            import fcntl

            with contextlib.suppress(OSError):
                os.ftruncate(self.fd, 0)
            fcntl.flock(self.fd, fcntl.LOCK_UN)
            os.close(self.fd)
            self.fd = None


def _warn(text: str) -> None:
    print(f"ebmbd: warning: {text}", file=sys.stderr)


def _move_aside(path: Path, folder: str) -> Path:
    """Move a record to ``records/<folder>/`` (never overwriting an earlier one there)."""
    dest_dir = path.parent / folder
    dest_dir.mkdir(exist_ok=True)
    dest = dest_dir / path.name
    n = 1
    while dest.exists():
        dest = dest_dir / f"{path.stem}.{n}{path.suffix}"
        n += 1
    os.replace(path, dest)
    return dest


@dataclasses.dataclass
class Run:
    """An output directory held (locked) by one run of ``command``. Make one with :func:`open_run`."""

    out: Path
    command: str
    resume: bool = False
    recompute_stale: bool = False
    _lock: _Lock | None = None

    # -- metadata
    def meta(self, group: str, seed: int, settings: dict) -> dict:
        """The ``meta`` entry of the record of ``seed`` in ``group`` made under ``settings``."""
        return {
            "format": RECORD_FORMAT,
            "command": self.command,
            "group": group,
            "seed": int(seed),
            "version": _version(),
            "results_revision": RESULTS_REVISION,
            "fingerprint": fingerprint(settings),
            "settings": _jsonable(settings),
        }

    def _mismatch(self, rec: dict, group: str, seed: int, settings: dict) -> str | None:
        meta = rec.get("meta")
        if not isinstance(meta, dict):
            return "it carries no command, settings or version (made by an older ebmbd)"
        if meta.get("command") != self.command:
            return f"it was made by 'reproduce {meta.get('command')}', not 'reproduce {self.command}'"
        if meta.get("group") != group or meta.get("seed") != seed:
            return f"it holds {meta.get('group')} seed {meta.get('seed')}, not {group} seed {seed}"
        if meta.get("version") != _version():
            return f"it was made by ebmbd {meta.get('version')}, this is {_version()}"
        if meta.get("results_revision", 1) != RESULTS_REVISION:
            return (
                f"it was made by code of results revision {meta.get('results_revision', 1)}, this is "
                f"{RESULTS_REVISION} (the same settings now give other numbers)"
            )
        if meta.get("fingerprint") != fingerprint(settings):
            diff = _diff(meta.get("settings", {}), json.loads(json.dumps(_jsonable(settings))))
            return "its settings differ: " + ("; ".join(diff[:3]) or "fingerprint differs")
        return None

    # -- the three steps of a solve
    def pending(
        self, group: str, seeds: Iterable[int], settings: dict, required: Sequence[str] = ()
    ) -> list[int]:
        """Seeds of ``group`` that still need solving under ``settings``.

        A record is reused only if it parses, has the ``required`` fields and its ``meta``
        matches (command, group, seed, version, results revision, settings fingerprint). Corrupt records are
        moved to ``records/corrupt/`` and recomputed; stale ones raise
        :class:`StaleRecordError`, or with ``recompute_stale`` go to ``records/stale/``.
        """
        todo = []
        for seed in seeds:
            path = record_path(self.out, group, seed)
            if not path.exists():
                todo.append(seed)
                continue
            problem = None
            try:
                with open(path) as f:
                    rec = json.load(f)
            except (OSError, ValueError, UnicodeDecodeError) as e:
                problem, rec = f"it does not parse ({type(e).__name__}: {e})", None
            if rec is not None and not isinstance(rec, dict):
                problem = f"it holds a JSON {type(rec).__name__}, not a record"
            elif rec is not None:
                missing = [k for k in required if k not in rec]
                if not rec:
                    problem = "it is empty ({})"
                elif missing:
                    problem = f"it lacks {', '.join(missing)}"
            rel = path.relative_to(self.out)
            if problem is not None:
                dest = _move_aside(path, "corrupt")
                _warn(f"{rel} is corrupt: {problem}; moved to {dest.relative_to(self.out)}, recomputing it")
                todo.append(seed)
                continue
            why = self._mismatch(rec, group, seed, settings)
            if why is None:
                continue
            if not self.recompute_stale:
                raise StaleRecordError(
                    f"--resume: {rel} does not belong to this run: {why}; pass --recompute-stale "
                    "to recompute such records, or use a new --out"
                )
            dest = _move_aside(path, "stale")
            _warn(f"{rel} is stale: {why}; moved to {dest.relative_to(self.out)}, recomputing it")
            todo.append(seed)
        return todo

    def write(self, group: str, seed: int, settings: dict, data: dict) -> Path:
        """Write one record (``data`` plus its ``meta``) atomically; returns its path."""
        path = record_path(self.out, group, seed)
        write_json_atomic(path, {**data, "meta": self.meta(group, seed, settings)})
        return path

    def load(self, groups: dict[str, Sequence[int]]) -> dict[str, list[dict]]:
        """The records of every ``group: seeds``; raises :class:`IncompleteRunError` if any is missing.

        Call it after :meth:`pending` and the solves: then each record present has been checked.
        """
        recs: dict[str, list[dict]] = {}
        missing: dict[str, list[int]] = {}
        total = 0
        for group, seeds in groups.items():
            recs[group] = []
            for s in seeds:
                total += 1
                try:
                    r = load_record(self.out, group, s)
                except (OSError, ValueError):
                    r = None
                if r is None:
                    missing.setdefault(group, []).append(s)
                else:
                    recs[group].append(r)
        if missing:
            n = sum(len(v) for v in missing.values())
            where = "; ".join(f"{g} seeds {_seed_list(v)}" for g, v in missing.items())
            raise IncompleteRunError(
                f"{n} of {total} records are missing from {self.out / 'records'} ({where}); no table "
                "was written; rerun with --resume to compute them"
            )
        return recs

    def close(self) -> None:
        if self._lock is not None:
            self._lock.release()
            self._lock = None


def _seed_list(seeds: list[int]) -> str:
    text = ", ".join(str(s) for s in seeds[:8])
    return text + (f", ... ({len(seeds)} in all)" if len(seeds) > 8 else "")


@contextlib.contextmanager
def open_run(
    out: str | os.PathLike,
    command: str,
    *,
    force: bool = False,
    resume: bool = False,
    recompute_stale: bool = False,
):
    """Lock ``out`` for a run of ``command``, prepare it, and yield a :class:`Run`.

    The lock is taken before anything is deleted (so ``--force`` never touches a live run's
    records) and held until the block exits. ``DIR/run.json`` names the command; ``--resume``
    of another command's directory is refused.
    """
    if recompute_stale and not resume:
        raise RunDirError("--recompute-stale applies to --resume only; add --resume")
    if force and resume:
        raise RunDirError("--force and --resume are mutually exclusive: pick one")
    path = _check_out_arg(out)
    path.mkdir(parents=True, exist_ok=True)
    lock = _Lock(path)
    try:
        manifest = path / MANIFEST_NAME
        if resume and manifest.exists():
            try:
                prev = json.loads(manifest.read_text()).get("command")
            except (ValueError, AttributeError):
                prev = None
            if prev is not None and prev != command:
                raise StaleRecordError(
                    f"--resume: --out {path} holds a 'reproduce {prev}' run, not 'reproduce {command}'; "
                    "use a new --out"
                )
        prepare_out_dir(path, force=force, resume=resume)
        write_json_atomic(manifest, {"command": command, "version": _version(), "format": RECORD_FORMAT})
        run = Run(path, command, resume=resume, recompute_stale=recompute_stale, _lock=lock)
        yield run
    finally:
        lock.release()


def solve_chunk(problem, method, seeds: Sequence[int], size: int, diagnostics: bool = False):
    """Solve ``seeds`` as one batch padded to ``size`` seeds (the padded results are dropped later).

    Padding keeps every chunk at one compiled batch size. Pure: touches no file.
    """
    from ebmbd.solver import solve_batch

    if not 0 < len(seeds) <= size:
        raise ValueError(f"a chunk holds 1 to size={size} seeds, got {len(seeds)}")
    padded = list(seeds) + [seeds[-1]] * (size - len(seeds))
    return solve_batch(problem, method, seeds=padded, diagnostics=diagnostics)


def solve_and_record(
    run: Run,
    group: str,
    settings: dict,
    problem,
    method,
    seeds: list[int],
    size: int,
    record: Callable[[Any, int], dict],
    diagnostics: bool = False,
) -> None:
    """Solve ``seeds`` (:func:`solve_chunk`) and write one record per seed (:meth:`Run.write`).

    ``record(result, i)`` turns the i-th seed of the batch into a dict; ``settings`` is what
    the record's fingerprint covers and must include everything that changes its result.
    """
    res = solve_chunk(problem, method, seeds, size, diagnostics=diagnostics)
    for i, seed in enumerate(seeds):
        run.write(group, seed, settings, record(res, i))


def chunks(seq: Sequence[int], size: int) -> list[list[int]]:
    return [list(seq[i : i + size]) for i in range(0, len(seq), size)]


def to_float(v) -> float:
    if v == "inf":
        return math.inf
    if v == "-inf":
        return -math.inf
    return math.nan if v is None else float(v)


def floats(v) -> np.ndarray:
    """A JSON list back to a float array: ``to_float`` on every entry (±inf strings, NaN null)."""
    a = np.asarray(v, dtype=object)
    return np.vectorize(to_float, otypes=[float])(a) if a.size else np.zeros(a.shape)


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
