"""The one error type users see: printed by the CLI as one line, exit code 2."""

from __future__ import annotations

from pathlib import Path


class VslearnError(Exception):
    """Bad usage or bad input. The message is the whole story: no traceback is shown."""


class BadInput(VslearnError):
    """A file (or folder) that cannot be used; the message names it."""

    def __init__(self, path: str | Path, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")

    def __reduce__(self):
        # raised in a worker process, it must come back whole (path and problem)
        return (type(self), (self.path, self.problem))
