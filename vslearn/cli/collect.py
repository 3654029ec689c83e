"""``vslearn collect``: log episodes of the soccer world as MCAP files."""

from __future__ import annotations

from pathlib import Path

import typer

from vslearn.cli.app import (
    ExecutorOpt,
    JsonOpt,
    SchedulerOpt,
    SeedOpt,
    WorkersOpt,
    app,
    emit_json,
    print_table,
)


@app.command()
def collect(
    out: Path = typer.Option(
        None, "--out", help="folder for episode_00000.mcap, ... (a rerun skips complete episodes)"
    ),
    episodes: int = typer.Option(10, "--episodes", help="number of episodes"),
    world: str = typer.Option("sim", "--world", help="world profile: sim, real or FILE.toml"),
    behaviour: str = typer.Option(
        "random", "--behaviour", help="random, stationary, scripted, chaser or kicker (both robots)"
    ),
    passer: str = typer.Option(
        None, "--passer-behaviour", help="the passer's behaviour (default: --behaviour)"
    ),
    shooter: str = typer.Option(
        None, "--shooter-behaviour", help="the shooter's behaviour (default: --behaviour)"
    ),
    scenario: str = typer.Option("pass_shoot", "--scenario", help="pass, shoot or pass_shoot"),
    images: bool = typer.Option(True, "--images/--no-images", help="log the camera frames"),
    seed: int = SeedOpt,
    steps: int = typer.Option(
        None, "--steps", help="maximum steps per episode (default: the scenario's)"
    ),
    policy: list[Path] = typer.Option(
        None,
        "--policy",
        help="a policy folder (vslearn train): its robot plays it; repeat for both",
    ),
    epsilon: float = typer.Option(
        0.0,
        "--epsilon",
        help="with --policy: a random action with this probability (the paper: 0.2)",
    ),
    list_worlds: bool = typer.Option(
        False, "--list-worlds", help="list the shipped world profiles and exit"
    ),
    executor: str = ExecutorOpt,
    scheduler: str = SchedulerOpt,
    workers: int = WorkersOpt,
    json_out: bool = JsonOpt,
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
    if out is None:
        from vslearn.errors import VslearnError

        raise VslearnError("--out DIR is required")
    from vslearn.stages.collect import CollectConfig, resolve_policies
    from vslearn.stages.collect import collect as run_collect

    config = CollectConfig(
        out=str(out),
        episodes=episodes,
        world=world,
        behaviour=behaviour,
        passer_behaviour=passer,
        shooter_behaviour=shooter,
        scenario=scenario,
        images=images,
        seed=seed,
        steps=steps,
        policies=resolve_policies(policy or []),
        epsilon=epsilon,
    )
    summary = run_collect(config, executor=executor, scheduler=scheduler, workers=workers)
    if json_out:
        emit_json(summary)
    else:
        print_table(
            [{k: v for k, v in summary.items() if k not in ("behaviours", "out")}],
            title=f"collect -> {summary['out']}",
        )
