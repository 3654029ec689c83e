"""``vslearn transfer``"""

from __future__ import annotations

from pathlib import Path

import typer

from vslearn.cli.app import ExecutorOpt, JsonOpt, SchedulerOpt, SeedOpt, WorkersOpt, app, emit_json


@app.command()
def transfer(
    models: Path = typer.Option(..., "--models", help="the simulation models (identify output)"),
    passer: Path = typer.Option(..., "--passer", help="the passer policy learned in simulation"),
    shooter: Path = typer.Option(..., "--shooter", help="the shooter policy learned in simulation"),
    out: Path = typer.Option(
        ..., "--out", help="folder for logs, models, policies, tables, report"
    ),
    world: str = typer.Option(
        "real", "--world", help="real, a profile FILE.toml, or a folder of real-robot logs"
    ),
    trials: int = typer.Option(
        100, "--trials", help="data-collection trials (80 % greedy, 20 % random)"
    ),
    eval_trials: int = typer.Option(50, "--eval-trials", help="greedy trials after re-learning"),
    select_trials: int = typer.Option(
        0,
        "--select-trials",
        help="not in the paper: before the evaluation the simulation and the re-learned pair "
        "each play this many greedy trials, and a robot keeps its re-learned policy only if "
        "that pair does as well at its task (0: deploy the re-learned policies)",
    ),
    task_trials: int | None = typer.Option(
        None,
        "--task-trials",
        help="not in the paper: greedy trials of each robot alone at its task (shooter in "
        "shoot, passer in pass), with its simulation and its deployed policy "
        "(default: --eval-trials; 0: skip)",
    ),
    epsilon: float = typer.Option(
        0.2, "--epsilon", help="share of random actions while collecting"
    ),
    scenario: str = typer.Option("pass_shoot", "--scenario", help="pass, shoot or pass_shoot"),
    relearn_env: str = typer.Option(
        "log",
        "--relearn-env",
        help="log (replay the new data), model, or sim (online in the target world)",
    ),
    relearn_episodes: int | None = typer.Option(
        None, "--relearn-episodes", help="training budget of the re-learning (default: train's)"
    ),
    prior_cap: float | None = typer.Option(
        None,
        "--prior-cap",
        help="the simulation Q counts as at most this many samples per state-action "
        "(default: its visit counts)",
    ),
    prior_min_count: int = typer.Option(
        5,
        "--prior-min-count",
        help="state-actions with fewer new transitions keep the simulation Q (--relearn-env log)",
    ),
    lmax: int = typer.Option(
        None,
        "--lmax",
        help="largest history length l of the re-identification "
        "(default: the simulation models' search range)",
    ),
    nmax: int = typer.Option(
        None,
        "--nmax",
        help="largest state order n of the re-identification (default: as in simulation)",
    ),
    seed: int = SeedOpt,
    executor: str = ExecutorOpt,
    scheduler: str | None = SchedulerOpt,
    workers: int | None = WorkersOpt,
    json_out: bool = JsonOpt,
) -> None:
    """Transfer policies from simulation: explore 80/20, re-identify, re-learn, evaluate (Tables 1, 2)."""
    from vslearn.stages.transfer import TransferConfig
    from vslearn.stages.transfer import transfer as run

    cfg = TransferConfig(
        models=str(models),
        passer=str(passer),
        shooter=str(shooter),
        out=str(out),
        world=world,
        trials=trials,
        eval_trials=eval_trials,
        select_trials=select_trials,
        task_trials=task_trials,
        epsilon=epsilon,
        seed=seed,
        scenario=scenario,
        relearn_env=relearn_env,
        relearn_episodes=relearn_episodes,
        prior_cap=prior_cap,
        prior_min_count=prior_min_count,
        lmax=lmax,
        nmax=nmax,
    )
    summary = run(cfg, executor, scheduler, workers)
    if json_out:
        emit_json(summary)
        return
    typer.echo((out / "report.md").read_text())
