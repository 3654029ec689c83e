"""``vslearn merge PARTS... --out OUT``: a job array's --shard outputs -> the whole run's."""

from __future__ import annotations

from pathlib import Path

import typer

from vslearn.cli.app import JsonOpt, app, emit_json, print_table
from vslearn.config import RUN_PANEL


@app.command()
def merge(
    parts: list[Path] = typer.Argument(
        ...,
        help="the outputs of every shard of one collect, extract or evaluate run "
        "(--shard I/N): their folders, or extract's .parquet files",
    ),
    out: Path = typer.Option(
        ...,
        "--out",
        help="the whole run's output: a new folder (collect), a .parquet or - for stdout "
        "(extract), a folder (evaluate)",
        rich_help_panel=RUN_PANEL,
    ),
    json_out: bool = JsonOpt,
) -> None:
    """Join the outputs of a job array's shards into what one run would have written."""
    from vslearn.errors import VslearnError
    from vslearn.logs.tables import is_stdio
    from vslearn.progress import log
    from vslearn.stages.merge import merge as run_merge

    if is_stdio(out) and json_out:
        raise VslearnError("--json and --out - both write on stdout: choose one")
    summary = run_merge(parts, out)
    if json_out:
        emit_json(summary)
        return
    scalars = {k: v for k, v in summary.items() if isinstance(v, int | float | str)}
    if is_stdio(out):
        log(", ".join(f"{k} {v}" for k, v in scalars.items()))
    else:
        print_table([scalars], title=f"merge -> {out}")
