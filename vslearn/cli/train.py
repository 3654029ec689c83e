"""``vslearn train --models DIR --role passer|shooter --out DIR``"""

from __future__ import annotations

from pathlib import Path

import typer

from vslearn.cli.app import JsonOpt, SeedOpt, app, emit_json


@app.command()
def train(
    models: Path = typer.Option(..., "--models", help="model folder written by identify"),
    role: str = typer.Option(..., "--role", help="passer or shooter"),
    out: Path = typer.Option(..., "--out", help="policy folder to write"),
    env: str = typer.Option(
        "sim",
        "--env",
        help="sim (pymunk world), log (replay --data), model (Dyna rollouts of the models)",
    ),
    data: Path = typer.Option(
        None, "--data", help="feature-table Parquet (for --env log and model)"
    ),
    episodes: int = typer.Option(
        None,
        "--episodes",
        help="episodes over all phases (--env log: sweeps per phase); default: a few minutes",
    ),
    passer: Path = typer.Option(
        None, "--passer", help="the fixed passer policy folder (when training the shooter)"
    ),
    init_policy: Path = typer.Option(
        None,
        "--init-policy",
        help="initialise the Q tables from this policy of the same role (e.g. sim -> real)",
    ),
    init_mode: str = typer.Option(
        "map",
        "--init-mode",
        help="with --init-policy: map its Q onto the --models' states (from the --data rows), "
        "continue the policy itself (--models: its own models/ folder), or rebase: continue "
        "it on the --models whose order grew, expressed in its state basis (needs --data)",
    ),
    prior_cap: float = typer.Option(
        None,
        "--prior-cap",
        help="with --init-policy: its Q counts as at most this many samples per state-action",
    ),
    prior_min_count: int = typer.Option(
        5,
        "--prior-min-count",
        help="--env log with --init-policy: state-actions with fewer logged transitions keep "
        "the initial Q",
    ),
    area_min_spread: float = typer.Option(
        0.5,
        "--area-min-spread",
        help="shooter: a module takes over only where its Q spread at the state is at least "
        "this times its largest |reward| (0: the kernel distance alone decides)",
    ),
    restarts: int = typer.Option(
        3,
        "--restarts",
        help="online: learn each module this many times from its start and keep the best "
        "greedy snapshot of all the runs (the module phases cost this many times the episodes)",
    ),
    split_episodes: int = typer.Option(
        200,
        "--split-episodes",
        help="shooter: keep the modular split only if it scores at least its shoot module "
        "alone over this many fresh shoot episodes (0: always keep it)",
    ),
    seed: int = SeedOpt,
    resume: bool = typer.Option(False, "--resume", help="continue from the checkpoint in --out"),
    checkpoint_every: int = typer.Option(
        None,
        "--checkpoint-every",
        help="episodes between checkpoints (default: a tenth of the run)",
    ),
    dims: int = typer.Option(2, "--dims", help="CVA state components used per target"),
    bins: str = typer.Option(
        None,
        "--bins",
        help="bins per state component, or a comma list per component, at data quantiles; "
        "the second count goes to the component that carries the image column "
        "(default: 2,5 for both roles: distance, column)",
    ),
    lost_codes: int = typer.Option(
        None,
        "--lost-codes",
        help="codes for a lost target: 3 (unseen, lost on the low / high image side; "
        "the default) or 1",
    ),
    tilings: int = typer.Option(
        None,
        "--tilings",
        help="tile coding: T copies of the bins, each shifted by a fraction of a bin; "
        "Q is their mean (default 1: plain tabular Q; with --init-policy: its own)",
    ),
    world: str = typer.Option(
        "sim", "--world", help="world profile for --env sim: sim, real or FILE.toml"
    ),
    exploration: str = typer.Option(
        "epsilon-greedy",
        "--exploration",
        help="epsilon-greedy (decaying) or semi-uniform (fixed --epsilon)",
    ),
    epsilon: float = typer.Option(
        0.3,
        "--epsilon",
        help="initial (epsilon-greedy) or fixed (semi-uniform) exploration probability",
    ),
    gamma: float = typer.Option(0.95, "--gamma", help="discount factor"),
    shaping: float = typer.Option(
        None,
        "--shaping",
        help="weight of the potential-based reward shaping from the image features "
        "(the ball in line with the goal or the shooter, and near); 0 = the paper's rewards "
        "only; default 0.3, or the --init-policy's own",
    ),
    json_out: bool = JsonOpt,
) -> None:
    """Learn a robot's behaviour by modular Q-learning on the states of its CVA models."""
    from vslearn.rl.qlearning import Schedule
    from vslearn.stages.train import train as run_train

    schedule = Schedule(gamma=gamma, exploration=exploration, epsilon0=epsilon)
    summary = run_train(
        models,
        role,
        out,
        env=env,
        data=data,
        episodes=episodes,
        passer=passer,
        seed=seed,
        resume=resume,
        checkpoint_every=checkpoint_every,
        dims=dims,
        bins=bins,
        lost_codes=lost_codes,
        tilings=tilings,
        world=world,
        schedule=schedule,
        shaping=shaping,
        init_policy=init_policy,
        init_mode=init_mode,
        prior_cap=prior_cap,
        prior_min_count=prior_min_count,
        area_min_spread=area_min_spread,
        restarts=restarts,
        split_episodes=split_episodes,
    )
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
