"""``vslearn evaluate``"""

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
def evaluate(
    out: Path = typer.Option(
        ..., "--out", help="folder for results.parquet, summary.json, report.md"
    ),
    passer: str | None = typer.Option(
        None, "--passer", help="passer policy folder (or a behaviour name)"
    ),
    shooter: str | None = typer.Option(
        None, "--shooter", help="shooter policy folder (or a behaviour name)"
    ),
    world: str = typer.Option("sim", "--world", help="sim, real or a profile FILE.toml"),
    trials: int = typer.Option(100, "--trials", help="number of trials"),
    scenario: str = typer.Option("pass_shoot", "--scenario", help="pass, shoot or pass_shoot"),
    baseline: str = typer.Option(
        "scripted", "--baseline", help="behaviour of a role without a policy"
    ),
    training: list[Path] = typer.Option(
        [], "--training", help="training folders whose learning curves go in the report"
    ),
    samples: int = typer.Option(
        1, "--samples", help="trials filmed for the report (top view, camera strips)"
    ),
    seed: int = SeedOpt,
    executor: str = ExecutorOpt,
    scheduler: str | None = SchedulerOpt,
    workers: int | None = WorkersOpt,
    json_out: bool = JsonOpt,
) -> None:
    """Play trials of the given policies and report success rates (the paper's Table 2)."""
    from vslearn.stages.evaluate import SUMMARY_KEYS
    from vslearn.stages.evaluate import evaluate as run

    summary = run(
        out,
        passer,
        shooter,
        world,
        trials,
        seed,
        scenario,
        baseline,
        training,
        samples,
        executor,
        scheduler,
        workers,
    )
    if json_out:
        emit_json(summary)
        return
    print_table(
        [{k: summary[k] for k in SUMMARY_KEYS}],
        title=f"evaluate -> {out}",
    )
