"""One executor interface for every stage that fans out: local processes or a Dask cluster.

``get_executor("local" | "dask", scheduler=None, workers=None)`` returns an object whose
``map(fn, items, description, unit=..., sizes=..., advance=...)`` returns the results in
input order, with progress on stderr (:func:`vslearn.progress.progress_bar`; ``sizes``: the
units each item counts for, e.g. the trials of a chunk; ``advance``: report them to a bar
the caller already shows instead, e.g. the restarts of one training). ``fn`` must be a picklable top-level function; tasks must be independent.

The local workers die with their parent (docs/formats.md "Interruptions"): on Linux the
kernel kills them when it goes (``PR_SET_PDEATHSIG``), elsewhere a thread of theirs watches
it. They ignore SIGINT: a Ctrl-C (sent to the whole process group) is the parent's to handle,
which then stops them with SIGTERM; a worker's SIGTERM unwinds its task (removing its
temporary files) without a traceback.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any

from vslearn.errors import VslearnError
from vslearn.interrupts import Interrupted
from vslearn.progress import progress_bar

EXECUTORS = ("local", "dask")


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _sizes(items: list, sizes: Sequence[int] | None) -> list[int]:
    if sizes is None:
        return [1] * len(items)
    if len(sizes) != len(items):
        raise ValueError(f"{len(sizes)} sizes for {len(items)} items")
    return [int(s) for s in sizes]


def _first_wave(sizes: list[int], workers: int) -> int | None:
    """The units of the first ``workers`` items: a progress line once they are done gives an
    early rate and ETA (None when that is the whole run)."""
    first = sum(sizes[: max(1, workers)])
    return first if first < sum(sizes) else None


def _progress(advance, description: str, total: int, unit: str, first_after: int | None):
    """The caller's ``advance`` (its bar already shows), else a bar of the map's own."""
    if advance is not None:
        return contextlib.nullcontext(advance)
    return progress_bar(description, total, unit, first_after=first_after)


#: seconds between two looks at the parent, where the kernel cannot kill a worker with it
PARENT_POLL_SECONDS = 0.5

#: seconds between two looks at the signals while the parent waits for its workers
WAKE_SECONDS = 0.2

#: seconds the workers get to unwind their tasks on an interrupt before they are killed
STOP_GRACE_SECONDS = 2.0


def _die_with_parent_signal() -> bool:
    """Ask the kernel to SIGKILL this process when its parent goes (Linux); False elsewhere.
    (Strictly: when the parent's thread that started us ends; the pool starts its workers
    from the thread that calls ``map``, which outlives the pool.)"""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes

    PR_SET_PDEATHSIG = 1
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent: int) -> None:
    """The portable fallback: exit as soon as the parent is gone (we are re-parented)."""
    while os.getppid() == parent:
        time.sleep(PARENT_POLL_SECONDS)
    os._exit(1)


#: in a worker: whether a task is running (a SIGTERM then unwinds it), and whether one came
_worker = {"in_task": False, "stopping": False}


def _on_stop_signal(signum: int, frame) -> None:
    """A worker's SIGTERM: unwind the running task (its temporary files are removed on the
    way) and take no other; an idle worker just exits."""
    _worker["stopping"] = True
    if _worker["in_task"]:
        raise Interrupted(signum)
    os._exit(128 + signum)


def _run_task(fn: Callable[[Any], Any], item: Any) -> Any:
    """What a worker runs for each item: ``fn(item)``, unless the run is being stopped."""
    if _worker["stopping"]:
        raise Interrupted(signal.SIGTERM)
    _worker["in_task"] = True
    try:
        return fn(item)
    finally:
        _worker["in_task"] = False


def _worker_init(parent: int | None) -> None:
    """Initializer of every local worker: die with ``parent`` (the pid that forked us; None:
    the one that did, e.g. a forkserver, which itself exits with the run) and leave the
    interrupts to it: Ctrl-C reaches the whole process group, the parent alone acts on it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _on_stop_signal)
    parent = os.getppid() if parent is None else parent
    if not _die_with_parent_signal():
        threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()
    if os.getppid() != parent:  # it died before the kernel was told to kill us with it
        os._exit(1)


def _as_completed(futures: Iterable[Any]) -> Iterator[Any]:
    """The futures as they complete, waking every :data:`WAKE_SECONDS`: a wait without a
    timeout blocks the main thread in a lock that signals do not interrupt, so a Ctrl-C would
    only be seen once the whole map is done."""
    pending = set(futures)
    while pending:
        done, pending = wait(pending, timeout=WAKE_SECONDS, return_when=FIRST_COMPLETED)
        yield from done


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """Stop the pool's workers now (an interrupt or a failure: no more results are wanted, and
    a long task must not hold the exit): SIGTERM unwinds their tasks, SIGKILL those that do
    not go within :data:`STOP_GRACE_SECONDS`. The pool is broken afterwards."""
    processes = list((getattr(pool, "_processes", None) or {}).values())  # shutdown drops it
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        with contextlib.suppress(OSError, ValueError):
            process.terminate()
    deadline = time.monotonic() + STOP_GRACE_SECONDS
    for process in processes:
        with contextlib.suppress(OSError, ValueError, AssertionError):
            process.join(max(0.0, deadline - time.monotonic()))
            if process.is_alive():
                process.kill()


class LocalExecutor:
    """A process pool (or the calling process when workers == 1 or there is one task).

    Each :meth:`map` starts its pool and stops it; inside :meth:`kept_pool` the maps share
    one pool, for a loop of many small maps (a learner's rollouts): the workers, and what
    they built for the run, outlive a map."""

    name = "local"

    def __init__(self, workers: int | None = None):
        self.workers = workers or default_workers()
        self._pool: ProcessPoolExecutor | None = None

    def _new_pool(self, tasks: int) -> ProcessPoolExecutor:
        context = multiprocessing.get_context()
        forked_by_us = context.get_start_method() != "forkserver"
        return ProcessPoolExecutor(
            max_workers=min(self.workers, tasks),
            mp_context=context,
            initializer=_worker_init,
            initargs=(os.getpid() if forked_by_us else None,),
        )

    @contextlib.contextmanager
    def kept_pool(self):
        """The maps inside share one pool of ``workers`` processes (none with one worker)."""
        if self.workers <= 1 or self._pool is not None:
            yield self
            return
        self._pool = self._new_pool(self.workers)
        try:
            yield self
        except BaseException:
            _stop_workers(self._pool)
            raise
        finally:
            pool, self._pool = self._pool, None
            pool.shutdown()

    def map(
        self,
        fn: Callable[[Any], Any],
        items: Iterable[Any],
        description: str = "working",
        unit: str = "items",
        sizes: Sequence[int] | None = None,
        advance: Callable[[int], None] | None = None,
    ) -> list[Any]:
        items = list(items)
        sizes = _sizes(items, sizes)
        results: list[Any] = [None] * len(items)
        with _progress(
            advance, description, sum(sizes), unit, _first_wave(sizes, self.workers)
        ) as advance:
            if self.workers <= 1 or (len(items) <= 1 and self._pool is None):
                for i, item in enumerate(items):
                    results[i] = fn(item)
                    advance(sizes[i])
                return results
            with contextlib.ExitStack() as stack:
                pool = self._pool or stack.enter_context(self._new_pool(len(items)))
                try:
                    futures = {pool.submit(_run_task, fn, item): i for i, item in enumerate(items)}
                    for future in _as_completed(futures):
                        results[futures[future]] = future.result()
                        advance(sizes[futures[future]])
                except BaseException:
                    _stop_workers(pool)
                    raise
        return results

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


class DaskExecutor:
    """A dask.distributed client: a given scheduler address, or a LocalCluster of processes.

    Every task is a pure function of its item (paths, settings and seeds), so running one
    again gives the same result: a task whose worker dies is run again on another worker by
    the scheduler (up to its ``distributed.scheduler.allowed-failures``), and a task that
    raises (a flaky shared file system, a worker short of memory) is retried ``retries``
    times before its error is the run's.
    """

    name = "dask"
    retries = 2

    def __init__(self, scheduler: str | None = None, workers: int | None = None):
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise VslearnError(
                "--executor dask needs dask.distributed: pip install 'vslearn[dask]'"
            ) from None
        self._cluster = None
        if scheduler:
            try:
                self.client = Client(scheduler, timeout="10s")
            except OSError as exc:
                raise VslearnError(
                    f"cannot reach the Dask scheduler at {scheduler}: {exc}"
                ) from None
        else:
            self._cluster = LocalCluster(
                n_workers=workers or default_workers(),
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
            )
            self.client = Client(self._cluster)

    def map(
        self,
        fn: Callable[[Any], Any],
        items: Sequence[Any] | Iterable[Any],
        description: str = "working",
        unit: str = "items",
        sizes: Sequence[int] | None = None,
        advance: Callable[[int], None] | None = None,
    ) -> list[Any]:
        from dask.distributed import as_completed as dask_completed

        items = list(items)
        sizes = _sizes(items, sizes)
        futures = self.client.map(fn, items, pure=False, retries=self.retries)
        index = {f.key: i for i, f in enumerate(futures)}
        results: list[Any] = [None] * len(items)
        try:
            workers = len(self.client.scheduler_info().get("workers", {})) or 1
        except Exception:  # noqa: BLE001 - only the timing of one progress line depends on it
            workers = 1
        try:
            with _progress(
                advance, description, sum(sizes), unit, _first_wave(sizes, workers)
            ) as advance:
                for future in dask_completed(futures):
                    results[index[future.key]] = future.result()
                    advance(sizes[index[future.key]])
        except BaseException:
            self.client.cancel(futures)  # a shared cluster: no work left running for nobody
            raise
        return results

    @contextlib.contextmanager
    def kept_pool(self):
        """Dask's workers outlive every map already (:meth:`LocalExecutor.kept_pool`)."""
        yield self

    def close(self) -> None:
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def check_executor(kind: str, scheduler: str | None, workers: int | None) -> None:
    """Bad execution options, one error each (a stage may call this before it reads or
    writes anything; :func:`get_executor` does)."""
    if kind not in EXECUTORS:
        raise VslearnError(f"unknown executor {kind!r} (choose from {', '.join(EXECUTORS)})")
    if scheduler and kind != "dask":
        raise VslearnError("--scheduler goes with --executor dask")
    if workers is not None and int(workers) < 1:
        raise VslearnError(f"--workers must be >= 1, got {workers}")


def get_executor(kind: str = "local", scheduler: str | None = None, workers: int | None = None):
    check_executor(kind, scheduler, workers)
    if kind == "local":
        return LocalExecutor(workers)
    return DaskExecutor(scheduler, workers)
