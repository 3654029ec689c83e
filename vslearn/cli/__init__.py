"""The ``vslearn`` command. Subcommand modules register themselves on :data:`app` when imported."""

from __future__ import annotations

import os
import sys

import click

from vslearn.cli.app import app
from vslearn.errors import VslearnError

# Each module adds its commands to `app`; a command is listed here only once it works.
from vslearn.cli import info  # noqa: E402,F401


def run(argv: list[str] | None = None) -> int:
    """Run the CLI on ``argv`` and return the exit code (0 ok, 2 bad input/usage, 1 unexpected)."""
    try:
        result = app(args=argv, prog_name="vslearn", standalone_mode=False)
    except click.exceptions.Exit as exc:
        return int(exc.exit_code)
    except click.exceptions.Abort:
        print("vslearn: aborted", file=sys.stderr)
        return 130
    except click.ClickException as exc:
        exc.show(file=sys.stderr)
        return 2
    except VslearnError as exc:
        print(f"vslearn: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("vslearn: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # an unexpected failure: say what, keep the traceback for debugging
        if os.environ.get("VSLEARN_DEBUG"):
            raise
        print(f"vslearn: unexpected error: {type(exc).__name__}: {exc} (set VSLEARN_DEBUG=1 for a traceback)",
              file=sys.stderr)
        return 1
    return int(result) if isinstance(result, int) else 0


def main() -> None:
    sys.exit(run(sys.argv[1:]))
