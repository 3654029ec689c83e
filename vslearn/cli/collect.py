"""``vslearn collect``: log episodes of the soccer world as MCAP files."""

from __future__ import annotations

import typer

from vslearn.cli.app import (
    ExecutorOpt,
    JsonOpt,
    SchedulerOpt,
    WorkersOpt,
    app,
    emit_json,
    print_table,
)
from vslearn.config import RUN_PANEL, with_config
from vslearn.stages.collect import CollectConfig


@app.command()
@with_config(
    CollectConfig,
    first=("--out", "--episodes", "--world", "--behaviour", "--scenario", "--images", "--seed"),
)
def collect(
    list_worlds: bool = typer.Option(
        False,
        "--list-worlds",
        help="list the shipped world profiles and exit",
        rich_help_panel=RUN_PANEL,
    ),
    executor: str = ExecutorOpt,
    scheduler: str = SchedulerOpt,
    workers: int = WorkersOpt,
    json_out: bool = JsonOpt,
    config: CollectConfig = None,
) -> None:
    """Run episodes in the pymunk soccer world and log cameras, features, commands and truth."""
    if list_worlds:
        from vslearn.world.profiles import list_profiles

        profiles = list_profiles()
        if json_out:
            emit_json(profiles)
        else:
            print_table([{"world": p["name"], "description": p["description"]} for p in profiles])
        return
    from vslearn.stages.collect import collect as run_collect

    summary = run_collect(config, executor=executor, scheduler=scheduler, workers=workers)
    if json_out:
        emit_json(summary)
    else:
        print_table(
            [{k: v for k, v in summary.items() if k not in ("behaviours", "out")}],
            title=f"collect -> {summary['out']}",
        )
