"""One executor interface for every stage that fans out: local processes or a Dask cluster.

``get_executor("local" | "dask", scheduler=None, workers=None)`` returns an object whose
``map(fn, items, description)`` returns the results in input order, with a progress bar
on stderr. ``fn`` must be a picklable top-level function; tasks must be independent.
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


class LocalExecutor:
    """A process pool (or the calling process when workers == 1 or there is one task)."""

    name = "local"

    def __init__(self, workers: int | None = None):
        self.workers = workers or default_workers()

    def map(
        self, fn: Callable[[Any], Any], items: Iterable[Any], description: str = "working"
    ) -> list[Any]:
        items = list(items)
        results: list[Any] = [None] * len(items)
        with progress_bar(description, total=len(items)) as advance:
            if self.workers <= 1 or len(items) <= 1:
                for i, item in enumerate(items):
                    results[i] = fn(item)
                    advance()
                return results
            with ProcessPoolExecutor(max_workers=min(self.workers, len(items))) as pool:
                futures = {pool.submit(fn, item): i for i, item in enumerate(items)}
                try:
                    for future in as_completed(futures):
                        results[futures[future]] = future.result()
                        advance()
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
    """A dask.distributed client: a given scheduler address, or a LocalCluster of processes."""

    name = "dask"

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
    ) -> list[Any]:
        from dask.distributed import as_completed as dask_completed

        items = list(items)
        futures = self.client.map(fn, items, pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        results: list[Any] = [None] * len(items)
        with progress_bar(description, total=len(items)) as advance:
            for future in dask_completed(futures):
                results[index[future.key]] = future.result()
                advance()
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
