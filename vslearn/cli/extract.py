"""``vslearn extract INPUT... --out FILE.parquet``: camera images (or logged geometry) -> feature table."""

from __future__ import annotations

from pathlib import Path

import typer

from vslearn.cli.app import ExecutorOpt, JsonOpt, SchedulerOpt, WorkersOpt, app, emit_json


@app.command()
def extract(
    inputs: list[Path] = typer.Argument(
        ..., help="MCAP logs, ROS1 .bag files, ROS2 bag folders, image folders, or folders of them"
    ),
    out: Path = typer.Option(..., "--out", help="the feature table to write (.parquet)"),
    source: str = typer.Option(
        "images",
        "--source",
        help="images (colour segmentation of the frames) or features (the logged geometry)",
    ),
    camera_topic: list[str] = typer.Option(
        None,
        "--camera-topic",
        help="TOPIC=OBSERVER (repeatable): which camera topics to read and whose they are",
    ),
    colors: str = typer.Option(
        None,
        "--colors",
        help="colour profile: a shipped name (sim, real, msl) or a FILE.toml (default sim)",
    ),
    skip_bad: bool = typer.Option(
        False,
        "--skip-bad",
        help="skip unreadable inputs (counted in the summary) instead of stopping",
    ),
    executor: str = ExecutorOpt,
    scheduler: str = SchedulerOpt,
    workers: int = WorkersOpt,
    json_out: bool = JsonOpt,
) -> None:
    """Turn camera frames into the Parquet feature table: one row per observer per frame."""
    from vslearn.parallel import get_executor
    from vslearn.progress import log
    from vslearn.stages.extract import extract as run_extract
    from vslearn.stages.extract import parse_camera_topics

    mapping = parse_camera_topics(camera_topic)
    with get_executor(executor, scheduler, workers) as ex:
        summary = run_extract(
            inputs,
            out,
            source=source,
            colors=colors,
            camera_topics=mapping,
            executor=ex,
            skip_bad=skip_bad,
        )
    if json_out:
        emit_json(summary)
        return
    for item in summary["skipped_files"]:
        log(f"skipped {item['problem']}")
    visible = ", ".join(f"{t} {v:.1%}" for t, v in summary["visible"].items())
    typer.echo(
        f"{summary['out']}: {summary['rows']} rows from {summary['logs']} log(s)"
        f" ({summary['skipped']} skipped), observers {', '.join(summary['observers']) or '-'};"
        f" visible: {visible}; {summary['frames_per_second']} frames/s"
    )
