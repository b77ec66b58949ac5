"""Independent simulation jobs on a :class:`concurrent.futures.Executor`.

The stability analysis (:mod:`compass_dmoc.analysis`) is a set of independent jobs (one
basin bisection per direction, one push bisection per sign, one perturbed plant per model
error). They run on any ``concurrent.futures.Executor``: a process pool (the default,
:func:`default_executor`), a Dask ``Client.get_executor()``, or :class:`InlineExecutor`
(in this process, one after the other).

A job's callable and arguments are serialized with ``cloudpickle`` before they reach the
executor, and its result on the way back: the hybrid systems hold closures over their
model (the scalar vector field of :func:`compass_dmoc.hybrid.system.table_one_vector_field`),
which the standard ``pickle`` of a process pool refuses. :class:`InlineExecutor` skips the
serialization (nothing leaves the process).
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from typing import Any, TypeVar

import cloudpickle

T = TypeVar("T")

#: A job: a callable and its positional arguments.
Job = tuple[Callable[..., Any], tuple[Any, ...]]


class InlineExecutor(Executor):
    """Runs every submitted call at once, in the calling process (the serial executor)."""

    def submit(self, fn: Callable[..., T], /, *args: Any, **kwargs: Any) -> Future[T]:
        """Call ``fn`` with the arguments now; a done future holds its result or exception."""
        future: Future[T] = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # the caller sees it from future.result(), as in a pool
            future.set_exception(exc)
        return future


def available_cores() -> int:
    """CPU cores this process may run on (its affinity mask where the OS has one)."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


def default_executor(max_workers: int | None = None, start_method: str | None = None) -> Executor:
    """A process pool of ``max_workers`` (default :func:`available_cores`) workers, or an
    :class:`InlineExecutor` when that is a single worker (a pool of one only adds the
    cost of moving the jobs between processes). ``start_method``: how the workers start
    (:func:`multiprocessing.get_context`; None: the platform's default). A second pool
    made while another one runs should use ``"forkserver"`` (or ``"spawn"``): forking a
    process whose pool threads are running may copy a lock one of them holds."""
    workers = available_cores() if max_workers is None else int(max_workers)
    if workers < 1:
        raise ValueError(f"max_workers must be >= 1, got {max_workers}")
    if workers == 1:
        return InlineExecutor()
    context = multiprocessing.get_context(start_method) if start_method is not None else None
    return ProcessPoolExecutor(max_workers=workers, mp_context=context)


def _run_serialized(payload: bytes) -> bytes:
    fn, args = cloudpickle.loads(payload)
    return bytes(cloudpickle.dumps(fn(*args)))


def submit_jobs(executor: Executor, jobs: Sequence[Job]) -> list[Future[Any]]:
    """Submit ``jobs`` in order; each future's result is the job's return value (for a
    non-inline executor still serialized: take it with :func:`job_result`)."""
    if isinstance(executor, InlineExecutor):
        return [executor.submit(fn, *args) for fn, args in jobs]
    return [executor.submit(_run_serialized, cloudpickle.dumps((fn, args))) for fn, args in jobs]


def job_result(executor: Executor, future: Future[Any]) -> Any:
    """The return value of a job submitted by :func:`submit_jobs` (re-raises its error)."""
    value = future.result()
    return value if isinstance(executor, InlineExecutor) else cloudpickle.loads(value)


def run_jobs(executor: Executor | None, jobs: Sequence[Job]) -> list[Any]:
    """The results of ``jobs``, in order (``executor`` None: in this process)."""
    pool = executor if executor is not None else InlineExecutor()
    return [job_result(pool, f) for f in submit_jobs(pool, jobs)]
