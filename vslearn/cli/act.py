"""``vslearn act --policy DIR TABLE [--out FILE.parquet]``: the policy's action on every frame."""

from __future__ import annotations

from pathlib import Path

import typer

from vslearn.cli.app import JsonOpt, app, emit_json


@app.command()
def act(
    table: Path = typer.Argument(
        ..., help="feature table (.parquet) of the policy's observer (vslearn extract)"
    ),
    policy: Path = typer.Option(..., "--policy", help="policy folder written by train"),
    out: Path = typer.Option(
        None, "--out", help="per-frame Parquet to write (default: TABLE's stem + .act.parquet)"
    ),
    plot: Path = typer.Option(
        None, "--plot", help="PNG of the chosen vs the logged action (default: --out as .png)"
    ),
    json_out: bool = JsonOpt,
) -> None:
    """Run a policy on every frame of a feature table beside the logged command: agreement."""
    from vslearn.stages.act import act as run_act

    summary = run_act(policy, table, out, plot)
    if json_out:
        emit_json(summary)
        return
    rate = summary["agreement"]
    typer.echo(
        f"{summary['out']}: {summary['frames']} frames of {summary['observer']}; agreement with "
        "the logged command's nearest action: "
        + ("n/a (no logged command)" if rate is None else f"{rate:.3f}")
        + f" over {summary['frames_with_logged_command']} frames"
        f" (chance 1/{len(summary['actions'])} = {summary['chance']:.3f})"
    )
    counts = ", ".join(
        f"{n} {c}/{lc}"
        for n, c, lc in zip(
            summary["actions"],
            summary["action_counts"],
            summary["logged_action_counts"],
            strict=True,
        )
    )
    typer.echo(f"actions (policy/logged frames): {counts}; plot: {summary['plot']}")
