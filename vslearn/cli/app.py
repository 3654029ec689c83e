"""The typer app and the options every stage shares. No logic beyond parsing and printing."""

from __future__ import annotations

import json
import sys
from typing import Any

import typer

app = typer.Typer(
    name="vslearn",
    help="Learn pass-and-shoot behaviour from robot camera logs: collect, extract, identify, train, evaluate, transfer.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)

EXECUTION = "Advanced: execution"
ExecutorOpt = typer.Option(
    "local",
    "--executor",
    help="local (process pool on all cores) or dask",
    rich_help_panel=EXECUTION,
)
SchedulerOpt = typer.Option(
    None,
    "--scheduler",
    help="Dask scheduler address (default: a LocalCluster)",
    rich_help_panel=EXECUTION,
)
WorkersOpt = typer.Option(
    None, "--workers", help="worker processes (default: all cores)", rich_help_panel=EXECUTION
)
JsonOpt = typer.Option(
    False, "--json", help="print machine-readable JSON on stdout", rich_help_panel="Run"
)


def emit_json(obj: Any) -> None:
    from vslearn.logs.artifacts import to_json_text

    sys.stdout.write(to_json_text(obj))


def print_table(rows: list[dict], title: str | None = None) -> None:
    """A rich table of dict rows on stdout (plain text when stdout is not a terminal)."""
    from rich.console import Console
    from rich.table import Table

    if not rows:
        return
    table = Table(title=title, show_lines=False)
    for key in rows[0]:
        table.add_column(str(key))
    for row in rows:
        table.add_row(*[_fmt(v) for v in row.values()])
    Console(width=max(100, 20 * len(rows[0]))).print(table)


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def dumps(obj: Any) -> str:
    return json.dumps(obj, indent=2)


def _version(value: bool) -> None:
    if value:
        from vslearn import __version__

        typer.echo(f"vslearn {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="print the version and exit"
    ),
) -> None:
    """vslearn: vision-based RL from camera logs (CVA local predictive models + modular Q-learning)."""
