"""The ``vslearn`` command. Subcommand modules register themselves on :data:`app` when imported."""

from __future__ import annotations

import contextlib
import importlib
import os
import sys

import typer

from vslearn.cli.app import app
from vslearn.errors import VslearnError
from vslearn.interrupts import Interrupted, ignore_signals, signals_raise

try:  # typer >= 0.20 vendors click
    from typer._click import exceptions as _click_exc
except ImportError:  # pragma: no cover - older typer on real click
    from click import exceptions as _click_exc

#: The subcommand modules, in the order of the chain (and of `vslearn --help`). Each module
#: adds its commands to `app` when imported; a command is listed here only once it works.
COMMANDS = (
    "info",
    "collect",
    "extract",
    "identify",
    "train",
    "act",
    "evaluate",
    "transfer",
    "pipeline",
    "merge",
)
for _name in COMMANDS:
    importlib.import_module(f"vslearn.cli.{_name}")


#: what a rerun does after an interrupt, per command (the others start again)
RERUN_HINTS = {
    "collect": "rerun to resume",
    "pipeline": "rerun to resume",
    "train": "rerun with --resume to resume",
    "transfer": "rerun to start again (the episodes it collected are kept)",
}

_depth = 0  # run() inside run() (pipeline steps): only the outermost reports an interrupt


def interrupted_line(argv: list[str] | None) -> str:
    """The one stderr line of an interrupted run of ``argv``."""
    args = sys.argv[1:] if argv is None else argv
    command = next((a for a in args if a in COMMANDS), None)
    return f"vslearn: interrupted; {RERUN_HINTS.get(command, 'rerun to start again')}"


def run(argv: list[str] | None = None) -> int:
    """Run the CLI on ``argv`` and return the exit code (0 ok, 2 bad input/usage, 1 unexpected,
    130 or 143 interrupted by SIGINT or SIGTERM)."""
    global _depth
    _depth += 1
    try:
        with signals_raise() if _depth == 1 else contextlib.nullcontext():
            return _run(argv)
    finally:
        _depth -= 1


def _run(argv: list[str] | None) -> int:
    try:
        result = app(args=argv, prog_name="vslearn", standalone_mode=False)
    except typer.Exit as exc:
        return int(getattr(exc, "exit_code", 0) or 0)
    except typer.Abort:
        print("vslearn: aborted", file=sys.stderr)
        return 130
    except _click_exc.NoArgsIsHelpError as exc:
        exc.show(file=sys.stderr) if hasattr(exc, "show") else None
        return 0
    except _click_exc.ClickException as exc:
        exc.show(file=sys.stderr)
        return 2
    except VslearnError as exc:
        print(f"vslearn: error: {exc}", file=sys.stderr)
        return 2
    except (Interrupted, KeyboardInterrupt) as exc:
        if _depth > 1:
            raise
        ignore_signals()  # a second Ctrl-C must not cut this line short
        print(interrupted_line(argv), file=sys.stderr)
        return exc.exit_code if isinstance(exc, Interrupted) else 130
    except Exception as exc:  # an unexpected failure: say what, keep the traceback for debugging
        if os.environ.get("VSLEARN_DEBUG"):
            raise
        print(
            f"vslearn: unexpected error: {type(exc).__name__}: {exc} (set VSLEARN_DEBUG=1 for a traceback)",
            file=sys.stderr,
        )
        return 1
    return int(result) if isinstance(result, int) else 0


def main() -> None:
    sys.exit(run(sys.argv[1:]))
