"""Progress on stderr: a rich bar on a terminal, plain lines in a batch log, nothing with
VSLEARN_QUIET set.

When stderr is not a terminal (a batch job, ``2> log.txt``), :func:`progress_bar` prints
``stage: done/total unit (pct), rate unit/s, ETA left`` at most every
``VSLEARN_PROGRESS_INTERVAL`` seconds (default 30), and one line at the end, so that a log
tells progress from a hang. Results go to stdout; every line here goes to stderr.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from collections.abc import Callable, Iterator

#: seconds between two plain progress lines (VSLEARN_PROGRESS_INTERVAL overrides)
DEFAULT_INTERVAL = 30.0

#: the clock of the plain lines (tests replace it)
clock = time.monotonic


def quiet() -> bool:
    return bool(os.environ.get("VSLEARN_QUIET"))


def interval() -> float:
    """Seconds between plain progress lines: VSLEARN_PROGRESS_INTERVAL, default 30."""
    raw = os.environ.get("VSLEARN_PROGRESS_INTERVAL")
    if not raw:
        return DEFAULT_INTERVAL
    try:
        return max(0.0, float(raw))
    except ValueError:
        return DEFAULT_INTERVAL


def format_duration(seconds: float) -> str:
    """12s, 7m 26s, 2h 05m."""
    s = max(0, int(round(seconds)))
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m {s % 60:02d}s"
    return f"{s // 3600}h {s % 3600 // 60:02d}m"


def format_rate(rate: float) -> str:
    """3 significant figures: 0.0412, 3.10, 412."""
    if rate >= 100:
        return f"{rate:.0f}"
    if rate >= 10:
        return f"{rate:.1f}"
    if rate >= 1:
        return f"{rate:.2f}"
    return f"{rate:.3g}"


class PlainProgress:
    """``advance(n=1)`` that prints a line at most every ``every`` seconds, one after the
    first ``first_after`` units (an early rate and ETA), and one by :meth:`finish`."""

    def __init__(
        self,
        description: str,
        total: int | None,
        unit: str = "items",
        completed: int = 0,
        every: float | None = None,
        first_after: int | None = None,
        write: Callable[[str], None] | None = None,
        status: Callable[[], str] | None = None,
    ):
        self.description, self.total, self.unit = description, total, unit
        self.start_done = self.done = int(completed)
        self.every = interval() if every is None else every
        self.first_after = first_after
        self.write = write or _stderr
        self.status = status
        self.t0 = self.last = clock()

    def __call__(self, n: int = 1) -> None:
        self.done += n
        now = clock()
        early = self.first_after is not None and self.done - self.start_done >= self.first_after
        if early:
            self.first_after = None
        if early or now - self.last >= self.every:
            self.last = now
            self.write(self.line(now))

    def line(self, now: float | None = None, final: bool = False) -> str:
        now = clock() if now is None else now
        elapsed = now - self.t0
        counted = self.done - self.start_done
        rate = counted / elapsed if elapsed > 0 else None
        if self.total:
            text = f"{self.done}/{self.total} {self.unit} ({100 * self.done / self.total:.0f}%)"
        else:
            text = f"{self.done} {self.unit}"
        parts = [text]
        if rate is not None and counted > 0:
            parts.append(f"{format_rate(rate)} {self.unit}/s")
        if final:
            parts.append(f"took {format_duration(elapsed)}")
        elif self.total and rate:
            parts.append(f"{format_duration((self.total - self.done) / rate)} left")
        text = f"{self.description}: " + ", ".join(parts)
        if self.status is not None and not final:
            text += f"; now {self.status()}"
        return text

    def finish(self) -> None:
        self.write(self.line(final=True))


def _stderr(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


@contextlib.contextmanager
def progress_bar(
    description: str,
    total: int | None,
    unit: str = "items",
    *,
    completed: int = 0,
    first_after: int | None = None,
    status: Callable[[], str] | None = None,
) -> Iterator[Callable[[int], None]]:
    """Yield ``advance(n=1)``: a rich bar on an interactive stderr, plain lines on any other
    (see the module), nothing with VSLEARN_QUIET set. ``completed``: units already done (a
    resumed run; not counted in the rate); ``first_after``: in plain lines, one line after
    this many units whatever the interval (an early rate and ETA); ``status()``: where the
    work is, appended to the plain lines ("now shoot, run 2/3")."""
    if quiet():
        yield lambda n=1: None
        return
    if not sys.stderr.isatty():
        plain = PlainProgress(
            description, total, unit, completed, first_after=first_after, status=status
        )
        yield plain
        plain.finish()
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
        TextColumn(unit),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        transient=True,
    ) as progress:
        task = progress.add_task(description, total=total, completed=completed)
        yield lambda n=1: progress.advance(task, n)


def log(message: str) -> None:
    """A progress or log line on stderr (results go to stdout)."""
    if not quiet():
        _stderr(message)
