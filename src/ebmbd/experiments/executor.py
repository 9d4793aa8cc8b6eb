"""Where the chunks of a reproduction run: in this process (``--executor local``) or on a Ray
cluster (``--executor ray``).

A reproduction describes its work as :class:`Job` s: a record group, the settings its records'
fingerprint covers, a problem, a method, the seeds still to solve (from :meth:`common.Run.pending`),
the padded batch size and the function that turns the i-th seed of a batch into a record.
:func:`run_jobs` splits every job into chunks of ``size`` seeds (:func:`common.chunks`) and
solves each chunk as one batch padded to ``size`` (:func:`common.solve_chunk`), so the compiled
batch and hence every number in a record is the same under both executors.

* ``local``: the chunks are solved one after another in this process (the behaviour of
  :func:`common.solve_and_record`).
* ``ray``: every chunk is one Ray task that needs ``--task-cpus`` CPUs (and ``--task-gpus``
  GPUs). The task returns the :class:`~ebmbd.result.SolveResult` (NumPy arrays) to the driver,
  which makes the records and writes them with :meth:`common.Run.write` as results arrive, so
  the lock on ``--out``, ``--resume`` and the final table work exactly as they do locally. A task
  whose worker dies (killed, out of memory) is retried up to ``--max-retries`` times; an error
  raised inside a task (bad input) is raised again on the driver as itself, not as a Ray
  traceback. If the driver dies, the records written so far stay and ``--resume`` solves only
  the chunks that had not come back.

Ray is found at ``--address``, else ``RAY_ADDRESS``, else a local instance is started with
``--num-cpus`` CPUs (default ``os.cpu_count()``), whose workers run at the driver's priority
(Ray's default is nice 15). A worker builds each problem once (from a
picklable factory if the job gives one, else from the pickled problem) and keeps it, so its
compiled solves are reused across chunks; the workers of a local instance also share a JAX
compilation cache (a temporary directory, unless ``JAX_COMPILATION_CACHE_DIR`` is set), and the
first chunks of the jobs are submitted round robin so that workers compile different solves at
once. With ``--task-gpus 0`` workers run JAX on the CPU.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import os
from collections.abc import Callable, Sequence
from typing import Any

from ebmbd.experiments import common
from ebmbd.experiments.arguments import EXECUTORS, add_executor_arguments

#: The executor flags' adder; it lives in :mod:`ebmbd.experiments.arguments`.
add_arguments = add_executor_arguments
INSTALL_HINT = 'pip install -e ".[ray]"'


@dataclasses.dataclass
class Job:
    """Seeds of one record group to solve, chunk by chunk.

    Attributes:
        group: the record group (file names ``records/<group>__seedNNNNN.json``).
        settings: what the records' fingerprint covers (:meth:`common.Run.write`).
        problem: the problem (used by the driver, and pickled for Ray workers without ``factory``).
        method: the method (a frozen dataclass).
        seeds: the seeds still to solve.
        size: seeds per chunk; every chunk is padded to this batch size.
        record: ``record(result, i)`` turns the i-th seed of a chunk's result into a record dict
            (called on the driver).
        factory: optional picklable zero-argument callable that builds ``problem`` in a worker
            (for problems that do not pickle, e.g. ones holding a MuJoCo rollout object).
        diagnostics: solve with per-step diagnostics (iterates etc.).
        label: the progress bar's postfix while this job runs (default: ``group``).
    """

    group: str
    settings: dict
    problem: Any
    method: Any
    seeds: Sequence[int]
    size: int
    record: Callable[[Any, int], dict]
    factory: Callable[[], Any] | None = None
    diagnostics: bool = False
    label: str | None = None


@dataclasses.dataclass(frozen=True)
class Executor:
    """How to run jobs: ``kind`` local or ray, and Ray's address and resources."""

    kind: str = "local"
    address: str | None = None
    num_cpus: int | None = None
    task_cpus: float = 1.0
    task_gpus: float = 0.0
    max_retries: int = 3

    def __post_init__(self):
        if self.kind not in EXECUTORS:
            raise ValueError(f"--executor must be one of {', '.join(EXECUTORS)}, got {self.kind!r}")
        if self.num_cpus is not None and (isinstance(self.num_cpus, bool) or self.num_cpus <= 0):
            raise ValueError(f"--num-cpus must be a positive integer, got {self.num_cpus}")
        if not self.task_cpus > 0:
            raise ValueError(f"--task-cpus must be positive, got {self.task_cpus}")
        if not self.task_gpus >= 0:
            raise ValueError(f"--task-gpus must be >= 0, got {self.task_gpus}")
        if isinstance(self.max_retries, bool) or self.max_retries < 0:
            raise ValueError(f"--max-retries must be >= 0, got {self.max_retries}")


def from_args(args: Any) -> Executor:
    """The :class:`Executor` an ``argparse`` namespace asks for (local if it has no executor flags).

    Checks the values and, for ``ray``, that Ray is installed, before anything compiles.
    """
    if isinstance(args, Executor):
        ex = args
    else:
        ex = Executor(
            kind=getattr(args, "executor", "local") or "local",
            address=getattr(args, "address", None),
            num_cpus=getattr(args, "num_cpus", None),
            task_cpus=getattr(args, "task_cpus", 1.0),
            task_gpus=getattr(args, "task_gpus", 0.0),
            max_retries=getattr(args, "max_retries", 3),
        )
    if ex.kind == "local" and (ex.address or ex.num_cpus is not None):
        flag = "--address" if ex.address else "--num-cpus"
        raise ValueError(f"{flag} applies to --executor ray only; add --executor ray or drop {flag}")
    if ex.kind == "ray":
        import_ray()
        if ex.num_cpus is not None and _address(ex):
            raise ValueError("--num-cpus applies to a local Ray instance only; drop it or drop --address")
    return ex


def import_ray():
    """``ray``, or a one-line error that says how to install it."""
    try:
        import ray
    except ImportError:
        raise ValueError(
            f"--executor ray needs Ray, which is not installed; install it with {INSTALL_HINT}"
        ) from None
    return ray


def _address(ex: Executor) -> str | None:
    return ex.address or os.environ.get("RAY_ADDRESS") or None


def ensure_ray(ex: Executor):
    """Connect to (or start) Ray once per process; returns the ``ray`` module.

    An already initialised Ray (``ray.init`` called by the caller) is used as it is.
    """
    ray = import_ray()
    if ray.is_initialized():
        return ray
    env = {} if ex.task_gpus > 0 else {"JAX_PLATFORMS": "cpu"}
    kwargs: dict[str, Any] = dict(
        log_to_driver=False, include_dashboard=False, runtime_env={"env_vars": env} if env else None
    )
    address = _address(ex)
    if address:
        ray.init(address=address, **kwargs)
    else:
        os.environ.pop("RAY_ADDRESS", None)
        if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
            # the workers of one machine share their compiled solves (the same executables)
            env["JAX_COMPILATION_CACHE_DIR"] = _local_cache_dir()
            kwargs["runtime_env"] = {"env_vars": env}
        # Ray runs workers at nice 15 by default; at the driver's priority a local run on a
        # shared machine gets the share of the CPU a local --executor local run gets
        os.environ.setdefault("RAY_worker_niceness", "0")
        ray.init(num_cpus=ex.num_cpus or os.cpu_count() or 1, **kwargs)
    return ray


def _local_cache_dir() -> str:
    import atexit
    import shutil
    import tempfile

    path = tempfile.mkdtemp(prefix="ebmbd-jax-cache-")
    atexit.register(shutil.rmtree, path, ignore_errors=True)
    return path


# -- the worker side -----------------------------------------------------------------------------

_WORKER_PROBLEMS: dict[str, Any] = {}
_WORKER_CACHE_SIZE = 8


def _worker_problem(token: str, source: tuple[str, Any]):
    """The problem named ``token`` in this worker: built (or unpickled) once, then reused."""
    hit = _WORKER_PROBLEMS.get(token)
    if hit is not None:
        return hit
    kind, value = source
    if kind == "factory":
        problem = value()
    else:  # ("ref", [ObjectRef]): a list, so Ray does not fetch it unless it is needed
        import ray

        problem = ray.get(value[0])
    while len(_WORKER_PROBLEMS) >= _WORKER_CACHE_SIZE:
        _WORKER_PROBLEMS.pop(next(iter(_WORKER_PROBLEMS)))
    _WORKER_PROBLEMS[token] = problem
    return problem


def _solve_task(token: str, source, method, seeds: list[int], size: int, diagnostics: bool):
    """One chunk in a Ray worker: :func:`common.solve_chunk` on the worker's copy of the problem."""
    problem = _worker_problem(token, source)
    return common.solve_chunk(problem, method, seeds, size, diagnostics=diagnostics)


# -- the driver side -----------------------------------------------------------------------------


class _Sources:
    """One token and one transfer per distinct problem of a run.

    The token is a hash of the pickled problem (or factory), so a worker that already holds an
    identical problem from an earlier run on the same cluster reuses it and its compiled solves.
    """

    def __init__(self, ray):
        self.ray = ray
        self.by_id: dict[int, tuple[Any, str, tuple]] = {}

    def __call__(self, job: Job) -> tuple[str, tuple]:
        key = id(job.factory) if job.factory is not None else id(job.problem)
        hit = self.by_id.get(key)
        if hit is None:
            if job.factory is not None:
                keep = job.factory
                token = self._token(job, keep)
                src = ("factory", job.factory)
            else:
                keep = job.problem
                token = self._token(job, keep)
                src = ("ref", [self.ray.put(keep)])
            hit = (keep, token, src)
            self.by_id[key] = hit
        return hit[1], hit[2]

    def _token(self, job: Job, obj) -> str:
        from ray import cloudpickle

        try:
            data = cloudpickle.dumps(obj)
        except Exception as e:  # noqa: BLE001 - any pickling failure means the same thing
            what = "problem factory" if job.factory is not None else "problem"
            raise ValueError(
                f"--executor ray: the {what} of {job.group} cannot be sent to a worker "
                f"({type(e).__name__}: {e}); give its Job a picklable factory"
            ) from None
        return hashlib.sha256(data).hexdigest()


def _unwrap(ray, error: BaseException, job: Job, part: list[int], ex: Executor) -> BaseException:
    """The error to raise on the driver for a failed task."""
    from ray.exceptions import RayTaskError

    if isinstance(error, RayTaskError):
        cause = getattr(error, "cause", None)
        if isinstance(cause, Exception) and not isinstance(cause, RayTaskError):
            return cause  # the task's own exception, e.g. a ValueError naming the bad argument
    return RuntimeError(
        f"the Ray task solving {job.group} seeds {part[0]}..{part[-1]} failed after "
        f"--max-retries {ex.max_retries} retries ({type(error).__name__}: "
        f"{str(error).strip().splitlines()[0] if str(error).strip() else ''}); finished records "
        "are saved, rerun with --resume"
    )


def run_jobs(run: common.Run, jobs: Sequence[Job], executor: Any = None, bar=None) -> None:
    """Solve every job's seeds in chunks and write one record per seed, locally or on Ray.

    ``executor`` is an :class:`Executor`, an ``argparse`` namespace with the flags of
    :func:`add_arguments`, or None (local). ``bar`` (a tqdm bar, optional) advances by each
    chunk's seed count as its records are written.
    """
    ex = from_args(executor)
    jobs = [j for j in jobs if len(j.seeds)]
    if not jobs:
        return
    if ex.kind == "local":
        for job in jobs:
            for part in common.chunks(list(job.seeds), job.size):
                if bar is not None:
                    bar.set_postfix_str(job.label or job.group)
                common.solve_and_record(
                    run,
                    job.group,
                    job.settings,
                    job.problem,
                    job.method,
                    part,
                    job.size,
                    job.record,
                    diagnostics=job.diagnostics,
                )
                if bar is not None:
                    bar.update(len(part))
        return
    _run_ray(run, jobs, ex, bar)


def _run_ray(run: common.Run, jobs: Sequence[Job], ex: Executor, bar) -> None:
    ray = ensure_ray(ex)
    task = ray.remote(_solve_task).options(
        num_cpus=ex.task_cpus,
        num_gpus=ex.task_gpus,
        max_retries=ex.max_retries,
        retry_exceptions=False,
        name="ebmbd.solve_chunk",
    )
    sources = _Sources(ray)
    pending: dict[Any, tuple[Job, list[int]]] = {}
    parts = [(job, sources(job), common.chunks(list(job.seeds), job.size)) for job in jobs]
    # round robin over the jobs: the first chunks of different methods start together, so the
    # workers compile different solves at once and later chunks find them compiled
    for k in range(max(len(p) for _, _, p in parts)):
        for job, (token, src), chunks in parts:
            if k < len(chunks):
                ref = task.remote(token, src, job.method, chunks[k], job.size, job.diagnostics)
                pending[ref] = (job, chunks[k])
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                job, part = pending.pop(ref)
                try:
                    res = ray.get(ref)
                except Exception as e:  # noqa: BLE001 - unwrapped or explained below
                    raise _unwrap(ray, e, job, part, ex) from None
                for i, seed in enumerate(part):
                    run.write(job.group, seed, job.settings, job.record(res, i))
                if bar is not None:
                    bar.set_postfix_str(job.label or job.group)
                    bar.update(len(part))
    finally:
        for ref in pending:  # best effort: the job's tasks end with the driver anyway
            with contextlib.suppress(Exception):
                ray.cancel(ref)
