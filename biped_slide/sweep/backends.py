"""Where a sweep's runs execute: a local process pool, or Ray.

Both take the same tasks and the same runner (:func:`biped_slide.sweep.run.run_task`)
and yield each result as it finishes; the order differs, the results do not
(the table is sorted by run id at the end).

* ``local``: :class:`concurrent.futures.ProcessPoolExecutor` with ``workers``
  processes (default: ``os.cpu_count()``), started by the platform's
  default method (``fork`` on Linux, but the ``forkserver`` when other
  Python threads run in this process; ``spawn`` on macOS and Windows).  A worker process
  that dies (a crash in native code) breaks the pool: the unfinished runs go
  to a new pool; a run in flight at two such breaks is run alone, and if its
  process dies again it is recorded as a failure.
* ``ray``: a Ray remote task per run.  ``ray.init(address=...)`` reaches a
  cluster (``address`` or the ``RAY_ADDRESS`` environment variable);
  otherwise Ray starts on this machine with ``workers`` CPUs.  Ray is the
  optional extra ``biped_slide[ray]``.
"""

from __future__ import annotations

import multiprocessing
import os
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from biped_slide.errors import BipedSlideError
from biped_slide.sweep.expand import RunTask
from biped_slide.sweep.run import failure_result, run_task

BACKENDS = ("local", "ray")
Runner = Callable[[RunTask], dict[str, Any]]


class BackendError(BipedSlideError):
    """A backend that cannot run (an unknown name, Ray not installed, a bad worker count)."""


def default_workers() -> int:
    """The machine's cores (``os.cpu_count()``, at least 1)."""
    return max(os.cpu_count() or 1, 1)


def _context() -> multiprocessing.context.BaseContext:
    """The platform's default start method, but never ``fork`` from a process running other Python threads.

    ``fork`` (Linux before Python 3.14) starts the workers at once with
    everything imported; with another thread running (a Ray client, say)
    the ``forkserver`` starts them instead, from a clean process that
    imports biped_slide once.
    """
    method = multiprocessing.get_start_method(allow_none=True) or multiprocessing.get_all_start_methods()[0]
    if method == "fork" and threading.active_count() > 1:
        method = "forkserver"
    ctx = multiprocessing.get_context(method)
    if method == "forkserver":
        ctx.set_forkserver_preload(["biped_slide.sweep.run"])
    return ctx


def run_local(tasks: Sequence[RunTask], workers: int | None = None, runner: Runner = run_task) -> Iterator[dict]:
    """Run ``tasks`` in a pool of ``workers`` processes; yield each result as it finishes."""
    workers = default_workers() if workers is None else workers
    if workers < 1:
        raise BackendError(f"--workers must be >= 1, got {workers}")
    pending = list(tasks)
    strikes: dict[str, int] = {}
    ctx = _context()
    while pending:
        fresh = [t for t in pending if strikes.get(t.run_id, 0) < 2]
        isolated = not fresh  # only runs in flight at two breaks are left: each alone
        batch = fresh or pending[:1]
        finished: set[str] = set()
        broken = completed = False
        pool = ProcessPoolExecutor(max_workers=1 if isolated else min(workers, len(batch)), mp_context=ctx)
        try:
            futures: dict[Future, RunTask] = {pool.submit(runner, t): t for t in batch}
            waiting = set(futures)
            while waiting:
                done, waiting = wait(waiting, return_when=FIRST_COMPLETED)
                for future in done:
                    task = futures[future]
                    try:
                        result = future.result()
                    except BrokenProcessPool:
                        broken = True
                        continue
                    except Exception as exc:  # the runner itself (or pickling) failed in the worker
                        result = failure_result(task, f"{type(exc).__name__}: {exc}", _trace(exc))
                    finished.add(task.run_id)
                    yield result
            completed = True
        finally:
            if not completed:  # an interrupted sweep (Ctrl-C, the caller closing this generator): stop the runs
                _terminate(pool)
            pool.shutdown(wait=completed and not broken, cancel_futures=True)
        if broken and isolated and batch[0].run_id not in finished:
            finished.add(batch[0].run_id)
            yield failure_result(batch[0], "WorkerDied: the worker process died while running this run", "")
        for t in batch:
            if t.run_id not in finished:
                strikes[t.run_id] = strikes.get(t.run_id, 0) + 1
        pending = [t for t in pending if t.run_id not in finished]


def _terminate(pool: ProcessPoolExecutor) -> None:
    """End the pool's worker processes now (their runs are pure: nothing of them is kept but the journal)."""
    processes = getattr(pool, "_processes", None) or {}  # the executor's own table of its processes
    for process in list(processes.values()):
        if process.is_alive():
            process.terminate()


def _trace(exc: BaseException) -> str:
    import traceback

    return "".join(traceback.format_exception(exc))


def _import_ray():
    try:
        import ray
    except ImportError:
        raise BackendError("--backend ray needs Ray: pip install 'biped_slide[ray]'") from None
    return ray


def run_ray(
    tasks: Sequence[RunTask],
    workers: int | None = None,
    runner: Runner = run_task,
    address: str | None = None,
) -> Iterator[dict]:
    """Run ``tasks`` as Ray remote tasks; yield each result as it finishes.

    Parameters
    ----------
    tasks : sequence of RunTask
    workers : int, optional
        CPUs of a Ray started here (default: the machine's cores); ignored when joining a cluster.
    runner : callable
        The function each task runs (picklable: a module-level function).
    address : str, optional
        A Ray cluster to join (``ray.init(address=...)``); default: ``RAY_ADDRESS`` if set, else a local Ray.
    """
    ray = _import_ray()
    started = False
    if not ray.is_initialized():
        if address or os.environ.get("RAY_ADDRESS"):
            ray.init(address=address or os.environ["RAY_ADDRESS"], log_to_driver=False)
        else:
            ray.init(num_cpus=workers or default_workers(), include_dashboard=False, log_to_driver=False)
        started = True
    remote = ray.remote(num_cpus=1, max_retries=1)(runner)
    refs = {remote.remote(t): t for t in tasks}
    waiting = list(refs)
    try:
        while waiting:
            done, waiting = ray.wait(waiting, num_returns=1)
            for ref in done:
                try:
                    result = ray.get(ref)
                except Exception as exc:  # a worker that died, a task Ray lost
                    task = refs[ref]
                    result = failure_result(task, f"{type(exc).__name__}: {str(exc).splitlines()[0]}", str(exc))
                yield result
    finally:
        for ref in waiting:
            ray.cancel(ref, force=True)
        if started:
            ray.shutdown()


def check_backend(backend: str, address: str | None = None) -> None:
    """Raise :class:`BackendError` (one line) for an unknown backend, an address without Ray, or Ray missing."""
    if backend not in BACKENDS:
        raise BackendError(f"unknown backend {backend!r}; choose one of {list(BACKENDS)}")
    if backend == "local" and address is not None:
        raise BackendError("a Ray address goes with --backend ray")
    if backend == "ray":
        _import_ray()


def execute(
    backend: str,
    tasks: Sequence[RunTask],
    workers: int | None = None,
    runner: Runner = run_task,
    address: str | None = None,
) -> Iterator[dict]:
    """Run ``tasks`` on ``backend`` (``local`` or ``ray``); yield results as they finish."""
    check_backend(backend, address)
    if backend == "local":
        return run_local(tasks, workers, runner)
    return run_ray(tasks, workers, runner, address)
