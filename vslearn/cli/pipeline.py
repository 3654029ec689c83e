"""``vslearn pipeline``"""

from __future__ import annotations

import typer

from vslearn.cli.app import ExecutorOpt, JsonOpt, SchedulerOpt, WorkersOpt, app, emit_json
from vslearn.config import with_config
from vslearn.stages.pipeline import PipelineConfig


@app.command()
@with_config(PipelineConfig, first=("--out", "--budget", "--world", "--target-world", "--seed"))
def pipeline(
    executor: str = ExecutorOpt,
    scheduler: str | None = SchedulerOpt,
    workers: int | None = WorkersOpt,
    json_out: bool = JsonOpt,
    config: PipelineConfig = None,
) -> None:
    """The paper's whole experiment in one command: collect, identify, train, evaluate, transfer, report."""
    from vslearn.cli import run
    from vslearn.stages.pipeline import run_pipeline

    execution = ["--executor", executor]
    execution += ["--scheduler", scheduler] if scheduler else []
    execution += ["--workers", str(workers)] if workers else []
    result = run_pipeline(config, run, execution)
    if json_out:
        emit_json(result)
    failed = result["failed"]
    if failed:
        typer.echo(
            f"vslearn: error: pipeline step {failed['step']} failed (exit {failed['code']}); "
            f"its message is above; finished steps are kept, rerun to go on",
            err=True,
        )
        raise typer.Exit(failed["code"])
    if not json_out:
        typer.echo(f"{result['report']} (and report.html): Tables 1 and 2, figures, commands")
