"""``vslearn identify INPUT... --out DIR``: CVA local predictive models (the paper's Table 1)."""

from __future__ import annotations

from pathlib import Path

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
from vslearn.sysid.config import IdentifyConfig


@app.command()
@with_config(
    IdentifyConfig,
    first=("--out", "--lmax", "--nmax", "--criterion", "--validate"),
)
def identify(
    inputs: list[Path] = typer.Argument(
        ...,
        help="feature tables (.parquet), logs or folders; in generic mode .parquet/.csv files",
    ),
    out: Path = typer.Option(
        ..., "--out", help="folder for the model files", rich_help_panel=RUN_PANEL
    ),
    validate: list[Path] = typer.Option(
        None,
        "--validate",
        help="held-out data: fit %, NRMSE and PNG plots",
        rich_help_panel=RUN_PANEL,
    ),
    executor: str = ExecutorOpt,
    scheduler: str = SchedulerOpt,
    workers: int = WorkersOpt,
    json_out: bool = JsonOpt,
    config: IdentifyConfig = None,
) -> None:
    """Fit CVA local predictive models with the paper's l/AIC search; print Table 1."""
    from vslearn.stages.identify import identify as run_identify

    result = run_identify(
        config,
        inputs,
        out,
        validate=validate or None,
        executor=executor,
        scheduler=scheduler,
        workers=workers,
    )
    if json_out:
        emit_json(result)
        return
    print_table(result["models"], title="Table 1: estimated l, n, log|R|, AIC")
    typer.echo(
        "log|R| is in the outputs' own units and AIC grows with the windows used: compare "
        "the (l, n) of one target, not the values against another data set's "
        "(docs/identify.md, Method)"
    )
    if result["validation"]:
        rows = []
        for v in result["validation"]:
            for j, col in enumerate(v["outputs"]):
                rows.append(
                    {
                        "observer": v["observer"] or "-",
                        "target": v["target"],
                        "output": col,
                        "one-step fit %": round(v["one_step_fit"][j], 2),
                        "free-run fit %": round(v["free_run_fit"][j], 2),
                        "one-step NRMSE": round(v["one_step_nrmse"][j], 4),
                    }
                )
        print_table(rows, title="Validation")
