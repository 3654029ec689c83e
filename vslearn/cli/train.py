"""``vslearn train --models DIR --role passer|shooter --out DIR``"""

from __future__ import annotations

from pathlib import Path

import typer

from vslearn.cli.app import ExecutorOpt, JsonOpt, SchedulerOpt, WorkersOpt, app, emit_json
from vslearn.config import ADVANCED, RUN_PANEL, with_config
from vslearn.rl.config import TrainConfig

EXECUTION = f"{ADVANCED}: execution"


@app.command()
@with_config(
    TrainConfig,
    first=("--models", "--role", "--out", "--passer", "--env", "--data", "--episodes", "--seed"),
)
def train(
    models: Path = typer.Option(
        ..., "--models", help="model folder written by identify", rich_help_panel=RUN_PANEL
    ),
    out: Path = typer.Option(
        ..., "--out", help="policy folder to write", rich_help_panel=RUN_PANEL
    ),
    passer: Path = typer.Option(
        None,
        "--passer",
        help="the fixed passer policy folder (when training the shooter)",
        rich_help_panel=RUN_PANEL,
    ),
    data: Path = typer.Option(
        None,
        "--data",
        help="feature-table Parquet (for --env log and model)",
        rich_help_panel=RUN_PANEL,
    ),
    resume: bool = typer.Option(
        False,
        "--resume",
        help="continue the interrupted run of --out from its checkpoint",
        rich_help_panel=EXECUTION,
    ),
    checkpoint_every: int = typer.Option(
        None,
        "--checkpoint-every",
        help="episodes between checkpoints (default: a tenth of the run)",
        rich_help_panel=EXECUTION,
    ),
    seeds: str = typer.Option(
        None,
        "--seeds",
        help="a sweep: one training per seed (e.g. 0,1,2 or 0-3) into --out/seed-K, in "
        "parallel on the executor, and --out/sweep.json",
        rich_help_panel=EXECUTION,
    ),
    executor: str = ExecutorOpt,
    scheduler: str | None = SchedulerOpt,
    workers: int | None = WorkersOpt,
    json_out: bool = JsonOpt,
    config: TrainConfig = None,
) -> None:
    """Learn a robot's behaviour on the states of its CVA models: by PPO (the soccer robots in
    the world) or by the paper's modular Q-learning (every env, your own robot)."""
    from vslearn.stages.train import train as run_train

    inputs = dict(data=data, passer=passer, resume=resume, checkpoint_every=checkpoint_every)
    execution = dict(executor=executor, scheduler=scheduler, workers=workers)
    if seeds is not None:
        _sweep(config, models, out, seeds, json_out, **inputs, **execution)
        return
    summary = run_train(config, models, out, **inputs, **execution)
    if json_out:
        emit_json(summary)
        return
    typer.echo(f"policy: {summary['policy']}")
    typer.echo(
        f"role: {summary['role']}  env: {summary['env']}  steps: {summary['steps']}  "
        f"Q updates: {summary['q_updates']}  wall time: {summary['wall_time_s']:.1f} s"
    )
    for name, p in summary["phases"].items():
        rate = p["final_success_rate"]
        kept = p.get("kept_snapshot")
        typer.echo(
            f"  {name:<10} episodes {p['episodes']:>6}  "
            f"final success {'n/a' if rate is None else f'{rate:.2f}'}  "
            f"final return {p['final_mean_return']:.3f}"
            + (
                f"  kept Q of episode {kept['episode']} (greedy {kept['score']:.2f})"
                if kept
                else ""
            )
        )
    split = summary.get("split_guard")
    if split:
        typer.echo(
            f"  split guard: {split['kept']} kept ({split['episodes']} {split['scenario']} "
            f"episodes: split {split['with_split']}, module alone {split['module_alone']})"
        )


def _sweep(config, models, out, seeds, json_out: bool, **run) -> None:
    """``train --seeds``: one training per seed on the executor (``run``: the stage's inputs
    and execution options)."""
    from vslearn.errors import VslearnError
    from vslearn.stages.train_sweep import SWEEP_FILE, parse_seeds, seed_folder, train_seeds

    if config.seed != 0:
        raise VslearnError("--seeds replaces --seed: give one of them")
    seed_list = parse_seeds(seeds)
    summary = train_seeds(config, models, out, seed_list, **run)
    if json_out:
        emit_json(summary)
        return
    typer.echo(f"sweep: {out / SWEEP_FILE}  role: {summary['role']}  env: {summary['env']}")
    for seed in seed_list:
        run = summary["runs"][str(seed)]
        if not run.get("complete"):
            typer.echo(f"  seed {seed:<4} stopped at episode {run['episodes_done']}")
            continue
        rates = "  ".join(
            f"{name} {_rate(p['final_success_rate'])}" for name, p in run["phases"].items()
        )
        typer.echo(f"  seed {seed:<4} {seed_folder(out, seed)}  final success: {rates}")
    for name, p in summary["phases"].items():
        if p["final_success_mean"] is not None:
            typer.echo(
                f"  {name:<10} mean final success {p['final_success_mean']:.2f} "
                f"(std {p['final_success_std']:.2f} over {len(seed_list)} seeds)"
            )


def _rate(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.2f}"
