"""One executor interface for every stage that fans out: local processes or a Dask cluster.

``get_executor("local" | "dask", scheduler=None, workers=None)`` returns an object whose
``map(fn, items, description, unit=..., sizes=...)`` returns the results in input order,
with progress on stderr (:func:`vslearn.progress.progress_bar`; ``sizes``: the units each
item counts for, e.g. the trials of a chunk). ``fn`` must be a picklable top-level function; tasks must be independent.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

from vslearn.errors import VslearnError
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


class LocalExecutor:
    """A process pool (or the calling process when workers == 1 or there is one task)."""

    name = "local"

    def __init__(self, workers: int | None = None):
        self.workers = workers or default_workers()

    def map(
        self,
        fn: Callable[[Any], Any],
        items: Iterable[Any],
        description: str = "working",
        unit: str = "items",
        sizes: Sequence[int] | None = None,
    ) -> list[Any]:
        items = list(items)
        sizes = _sizes(items, sizes)
        results: list[Any] = [None] * len(items)
        with progress_bar(
            description, sum(sizes), unit, first_after=_first_wave(sizes, self.workers)
        ) as advance:
            if self.workers <= 1 or len(items) <= 1:
                for i, item in enumerate(items):
                    results[i] = fn(item)
                    advance(sizes[i])
                return results
            with ProcessPoolExecutor(max_workers=min(self.workers, len(items))) as pool:
                futures = {pool.submit(fn, item): i for i, item in enumerate(items)}
                try:
                    for future in as_completed(futures):
                        results[futures[future]] = future.result()
                        advance(sizes[futures[future]])
                except BaseException:
                    for f in futures:
                        f.cancel()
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
            with progress_bar(
                description, sum(sizes), unit, first_after=_first_wave(sizes, workers)
            ) as advance:
                for future in dask_completed(futures):
                    results[index[future.key]] = future.result()
                    advance(sizes[index[future.key]])
        except BaseException:
            self.client.cancel(futures)  # a shared cluster: no work left running for nobody
            raise
        return results

    def close(self) -> None:
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def get_executor(kind: str = "local", scheduler: str | None = None, workers: int | None = None):
    if kind == "local":
        if scheduler:
            raise VslearnError("--scheduler goes with --executor dask")
        return LocalExecutor(workers)
    if kind == "dask":
        return DaskExecutor(scheduler, workers)
    raise VslearnError(f"unknown executor {kind!r} (choose from {', '.join(EXECUTORS)})")
