"""Ctrl-C and SIGTERM as one exception, so that the CLI says one line and exits 128 + signal.

:func:`signals_raise` turns SIGINT and SIGTERM (what batch schedulers send before SIGKILL)
into :class:`Interrupted` while the CLI runs. It is not a KeyboardInterrupt on purpose:
typer turns that into a silent exit 130 before our handler could speak; every ``finally``
and ``except BaseException`` (the atomic writes, the process pool) still runs on the way up.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

#: the signals a run stops on, cleanly
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(BaseException):  # noqa: N818 - it is not an error, the user asked for it
    """The run was asked to stop by ``signum``; the exit code is 128 + signum."""

    def __init__(self, signum: int = signal.SIGINT):
        super().__init__(signum)
        self.signum = int(signum)

    @property
    def exit_code(self) -> int:
        return 128 + self.signum

    def __reduce__(self):  # a worker's interrupt comes back to the parent through pickle
        return (Interrupted, (self.signum,))


def _raise(signum: int, frame) -> None:
    raise Interrupted(signum)


@contextlib.contextmanager
def signals_raise() -> Iterator[None]:
    """SIGINT and SIGTERM raise :class:`Interrupted` in the main thread inside the block (the
    previous handlers come back after it). Elsewhere than the main thread: nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, _raise) for s in STOP_SIGNALS}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def ignore_signals() -> None:
    """Ignore SIGINT and SIGTERM from now on: the interrupt is being handled, a second Ctrl-C
    must not cut the message short with a traceback."""
    if threading.current_thread() is threading.main_thread():
        for s in STOP_SIGNALS:
            signal.signal(s, signal.SIG_IGN)
