"""Progress bars on stderr (rich), silent when stderr is not a terminal or VSLEARN_QUIET is set."""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Callable, Iterator


def _enabled() -> bool:
    return sys.stderr.isatty() and not os.environ.get("VSLEARN_QUIET")


@contextlib.contextmanager
def progress_bar(description: str, total: int | None) -> Iterator[Callable[[int], None]]:
    """Yield ``advance(n=1)``; shows a rich bar only on an interactive stderr."""
    if not _enabled():
        yield lambda n=1: None
        return
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )

    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        transient=True,
    ) as progress:
        task = progress.add_task(description, total=total)
        yield lambda n=1: progress.advance(task, n)


def log(message: str) -> None:
    """A progress or log line on stderr (results go to stdout)."""
    if not os.environ.get("VSLEARN_QUIET"):
        print(message, file=sys.stderr, flush=True)
