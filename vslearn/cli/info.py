"""``vslearn info PATH...``"""

from __future__ import annotations

from pathlib import Path

import typer

from vslearn.cli.app import JsonOpt, app, emit_json


@app.command()
def info(
    paths: list[Path] = typer.Argument(
        ...,
        help="logs (.mcap, .bag, ROS2 bag folders), image folders, .parquet tables, model .json files or policy folders",
    ),
    json_out: bool = JsonOpt,
) -> None:
    """Say what a log, bag, folder, table or model holds: the first command to run on your own data."""
    from vslearn.stages.info import describe

    results = [describe(p) for p in paths]
    if json_out:
        emit_json(results if len(results) > 1 else results[0])
        return
    for result in results:
        _print(result)


def _print(result: dict, indent: str = "") -> None:
    typer.echo(f"{indent}{result['path']}: {result['kind']}")
    for key, value in result.items():
        if key in ("path", "kind", "topics", "columns", "files", "metadata"):
            continue
        typer.echo(f"{indent}  {key}: {value}")
    for topic in result.get("topics", []):
        size = f"  {topic['image_size']}" if "image_size" in topic else ""
        typer.echo(f"{indent}  {topic['topic']:<40} {topic['type']:<32} {topic['count']:>8}{size}")
    if "columns" in result:
        typer.echo(f"{indent}  columns: " + ", ".join(c["name"] for c in result["columns"]))
    for name, values in result.get("metadata", {}).items():
        typer.echo(
            f"{indent}  metadata {name}: " + ", ".join(f"{k}={v}" for k, v in values.items())
        )
    for sub in result.get("files", []):
        _print(sub, indent + "  ")
