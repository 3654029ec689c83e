"""``vslearn info PATH...``"""

from __future__ import annotations

from pathlib import Path

import typer

from vslearn.cli.app import JsonOpt, app, emit_json


@app.command()
def info(
    paths: list[Path] = typer.Argument(
        ...,
        help="logs (.mcap, .bag, ROS2 bag folders), folders of logs (one line each, then the totals), image folders, .parquet tables, model .json files or policy folders",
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
    bad = [
        f for r in results if r["kind"] == "folder of logs" for f in r["files"] if "problem" in f
    ]
    if bad:
        from vslearn.errors import BadInput

        more = f" (and {len(bad) - 1} more unreadable log(s))" if len(bad) > 1 else ""
        raise BadInput(bad[0]["path"], bad[0]["problem"] + more)


def _print_folder(result: dict) -> None:
    """One line per log, then the totals."""
    for f in result["files"]:
        if "problem" in f:
            typer.echo(f"{f['path']}: unreadable: {f['problem']}")
            continue
        images = ", ".join(f["image_topics"]) or "none"
        typer.echo(
            f"{f['path']}: {f['kind']}, {f['messages']} messages, {f['duration_s']} s, "
            f"{f['topics']} topics (images: {images})"
        )
    kinds = ", ".join(f"{n} {k}" for k, n in sorted(result["kinds"].items())) or "none"
    unreadable = f", {result['unreadable']} unreadable" if result["unreadable"] else ""
    typer.echo(
        f"{result['path']}: {result['logs']} logs ({kinds}{unreadable}), "
        f"{result['messages']} messages, {result['duration_s']} s"
    )


def _print(result: dict, indent: str = "") -> None:
    if result["kind"] == "folder of logs":
        _print_folder(result)
        return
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
