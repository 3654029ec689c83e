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
from vslearn.errors import VslearnError


def _columns(text: str | None) -> list[str] | None:
    if text is None:
        return None
    cols = [c.strip() for c in text.split(",") if c.strip()]
    return cols


def _targets(text: str | None) -> dict[str, list[str]] | None:
    """'shooter:ball,goal;passer:ball,goal,shooter' -> {observer: [targets]}."""
    if not text:
        return None
    out: dict[str, list[str]] = {}
    for part in text.split(";"):
        observer, sep, names = part.partition(":")
        if not sep or not names.strip():
            raise VslearnError(f"--targets: expected OBSERVER:T1,T2[;OBSERVER:...], got {part!r}")
        out[observer.strip()] = [t.strip() for t in names.split(",") if t.strip()]
    return out


@app.command()
def identify(
    inputs: list[Path] = typer.Argument(
        ..., help="feature tables (.parquet), logs or folders; in generic mode .parquet/.csv files"
    ),
    out: Path = typer.Option(..., "--out", help="folder for the model files"),
    lmax: int = typer.Option(10, "--lmax", help="largest past horizon l of the search"),
    nmax: int = typer.Option(10, "--nmax", help="largest state order n of the search"),
    criterion: str = typer.Option("aic", "--criterion", help="aic or bic: picks n at each l"),
    l: int = typer.Option(None, "--l", help="fixed past horizon l (no search over l)"),  # noqa: E741
    n: int = typer.Option(None, "--n", help="fixed state order n (no search over n)"),
    k: int = typer.Option(None, "--k", help="future horizon k (default: k = l)"),
    logdet_stop: float = typer.Option(
        0.0,
        "--logdet-stop",
        help="stop the l search once log|R| falls below this (the paper: 0; -inf: never)",
    ),
    future_inputs: str = typer.Option(
        "remove",
        "--future-inputs",
        help="remove (condition on future inputs, Larimore) or ignore (eq. 4 literally)",
    ),
    input_cols: str = typer.Option(
        None, "--inputs", help="generic mode: input columns, comma-separated"
    ),
    output_cols: str = typer.Option(
        None, "--outputs", help="generic mode: output columns, comma-separated"
    ),
    episode_column: str = typer.Option(
        None, "--episode-column", help="generic mode: windows never span a change of this column"
    ),
    name: str = typer.Option("model", "--name", help="generic mode: model file name (NAME.json)"),
    targets: str = typer.Option(
        None,
        "--targets",
        help="features mode: e.g. 'shooter:ball,goal,passer;passer:ball,shooter,goal'",
    ),
    validate: list[Path] = typer.Option(
        None, "--validate", help="held-out data: fit %, NRMSE and PNG plots"
    ),
    model_inputs: str = typer.Option(
        None,
        "--model-inputs",
        help="features mode: inputs from the command, u_v,u_phi (default) or u_v,u_phi,u_turn"
        " (u_turn = u_v * u_phi, the yaw-rate command; docs/identify.md)",
    ),
    executor: str = ExecutorOpt,
    scheduler: str = SchedulerOpt,
    workers: int = WorkersOpt,
    json_out: bool = JsonOpt,
) -> None:
    """Fit CVA local predictive models with the paper's l/AIC search; print Table 1."""
    from vslearn.stages.identify import SearchOptions
    from vslearn.stages.identify import identify as run_identify

    if future_inputs not in ("remove", "ignore"):
        raise VslearnError(f"--future-inputs must be remove or ignore, not {future_inputs!r}")
    options = SearchOptions(
        lmax=lmax,
        nmax=nmax,
        criterion=criterion.lower(),
        l=l,
        n=n,
        k=k,
        logdet_stop=logdet_stop,
        future_inputs=future_inputs,
    )
    result = run_identify(
        inputs,
        out,
        options=options,
        input_columns=_columns(input_cols),
        output_columns=_columns(output_cols),
        episode_column=episode_column,
        name=name,
        targets=_targets(targets),
        validate=validate or None,
        model_inputs=_columns(model_inputs),
        executor=executor,
        scheduler=scheduler,
        workers=workers,
    )
    if json_out:
        emit_json(result)
        return
    print_table(result["models"], title="Table 1: estimated l, n, log|R|, AIC")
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
