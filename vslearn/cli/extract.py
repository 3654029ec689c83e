"""``vslearn extract INPUT... --out FILE.parquet``: camera images (or logged geometry) -> feature table."""

from __future__ import annotations

from pathlib import Path

import typer

from vslearn.cli.app import ExecutorOpt, JsonOpt, SchedulerOpt, WorkersOpt, app, emit_json
from vslearn.config import RUN_PANEL, with_config
from vslearn.stages.configs import ExtractConfig


@app.command()
@with_config(
    ExtractConfig,
    first=(
        "--out",
        "--source",
        "--colors",
        "--camera-topic",
        "--command-topic",
        "--reward-topic",
    ),
)
def extract(
    inputs: list[Path] = typer.Argument(
        ..., help="MCAP logs, ROS1 .bag files, ROS2 bag folders, image folders, or folders of them"
    ),
    out: Path = typer.Option(
        ...,
        "--out",
        help="the feature table to write (.parquet), or - for stdout (a pipe; the summary "
        "line goes to stderr)",
        rich_help_panel=RUN_PANEL,
    ),
    executor: str = ExecutorOpt,
    scheduler: str = SchedulerOpt,
    workers: int = WorkersOpt,
    json_out: bool = JsonOpt,
    config: ExtractConfig = None,
) -> None:
    """Turn camera frames into the Parquet feature table: one row per observer per frame."""
    from vslearn.errors import VslearnError
    from vslearn.logs.tables import is_stdio
    from vslearn.parallel import get_executor
    from vslearn.progress import log
    from vslearn.stages.extract import extract as run_extract

    piped = is_stdio(out)
    if piped and json_out:
        raise VslearnError("--json and --out - both write on stdout: choose one")
    with get_executor(executor, scheduler, workers) as ex:
        summary = run_extract(config, inputs, out, executor=ex)
    if json_out:
        emit_json(summary)
        return
    for item in summary["skipped_files"]:
        log(f"skipped {item['problem']}")
    visible = ", ".join(f"{t} {v:.1%}" for t, v in summary["visible"].items())
    commands = summary.get("command_columns")
    (log if piped else typer.echo)(
        f"{summary['out']}: {summary['rows']} rows from {summary['logs']} log(s)"
        f" ({summary['skipped']} skipped), observers {', '.join(summary['observers']) or '-'};"
        + (f" commands: {', '.join(commands)};" if commands else "")
        + f" visible: {visible}; {summary['frames_per_second']} frames/s"
    )
