"""``vslearn transfer``"""

from __future__ import annotations

from pathlib import Path

import typer

from vslearn.cli.app import ExecutorOpt, JsonOpt, SchedulerOpt, WorkersOpt, app, emit_json
from vslearn.config import with_config
from vslearn.stages.configs import TransferConfig


@app.command()
@with_config(
    TransferConfig,
    param="cfg",
    first=("--models", "--passer", "--shooter", "--out", "--world", "--trials", "--eval-trials"),
)
def transfer(
    executor: str = ExecutorOpt,
    scheduler: str | None = SchedulerOpt,
    workers: int | None = WorkersOpt,
    json_out: bool = JsonOpt,
    cfg: TransferConfig = None,
) -> None:
    """Transfer policies from simulation: explore 80/20, re-identify, re-learn, evaluate (Tables 1, 2)."""
    from vslearn.stages.transfer import transfer as run

    summary = run(cfg, executor, scheduler, workers)
    if json_out:
        emit_json(summary)
        return
    typer.echo((Path(cfg.out) / "report.md").read_text())
