"""vslearn pipeline: the chain's command lines, the rerun that keeps unchanged steps, and one
real run of the smoke budget through the CLI with its report."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import typer

from vslearn.stages.pipeline import BUDGETS, STATE_FILE, PipelineConfig, plan, run_pipeline


def _commands():
    from vslearn.cli import app

    return typer.main.get_command(app).commands


@pytest.mark.parametrize("budget", sorted(BUDGETS))
def test_every_step_is_a_valid_command_line(tmp_path, budget):
    """Each budget's lines parse as the commands' own options (a typo fails here, not after
    an hour of the paper budget)."""
    config = PipelineConfig(out=str(tmp_path / "run"), budget=budget, seed=3)
    steps = plan(config, ["--executor", "local", "--workers", "1"])
    commands = _commands()
    seen = set()
    for step in steps:
        command = commands[step.argv[0]]
        command.make_context(step.argv[0], list(step.argv[1:]))  # raises on a bad option
        assert set(step.reads) <= seen, f"{step.name} reads a later step"
        seen.add(step.name)
    names = [s.name for s in steps]
    assert names == [
        "collect_pass",
        "collect_shoot",
        "identify",
        "train_passer",
        "train_shooter",
        "evaluate",
        "transfer",
    ]
    shooter = steps[names.index("train_shooter")].argv
    assert shooter[shooter.index("--passer") + 1] == str(tmp_path / "run" / "passer")


def test_unknown_budget_is_a_usage_error(cli, tmp_path):
    code, _, err = cli("pipeline", "--out", tmp_path / "x", "--budget", "huge")
    assert code == 2
    assert "--budget" in err and "quick" in err


class FakeRunner:
    """Stands in for the CLI: records the command lines and writes each step's outputs."""

    def __init__(self, out: Path, fail: str | None = None):
        self.out, self.fail, self.calls = out, fail, []

    def __call__(self, argv: list[str]) -> int:
        self.calls.append(argv)
        if self.fail and argv[0] == self.fail:
            return 2
        target = Path(argv[argv.index("--out") + 1])
        target.mkdir(parents=True, exist_ok=True)
        (target / "made").write_text(" ".join(argv))
        return 0


def _no_report(monkeypatch):
    import vslearn.report.pipeline as report

    monkeypatch.setattr(report, "write_pipeline_report", lambda out, *a: out / "report.md")


def test_rerun_keeps_unchanged_steps_and_redoes_changed_ones(tmp_path, monkeypatch):
    _no_report(monkeypatch)
    out = tmp_path / "run"
    first = FakeRunner(out)
    run_pipeline(PipelineConfig(out=str(out), budget="smoke"), first)
    assert [c[0] for c in first.calls] == [
        "collect",
        "collect",
        "identify",
        "train",
        "train",
        "evaluate",
        "transfer",
    ]
    again = FakeRunner(out)
    result = run_pipeline(PipelineConfig(out=str(out), budget="smoke"), again)
    assert again.calls == [] and result["failed"] is None and result["ran"] == []

    # a lost output is redone, and only what reads it after it
    (out / "evaluate" / "made").unlink()
    (out / "evaluate").rmdir()
    partial = FakeRunner(out)
    run_pipeline(PipelineConfig(out=str(out), budget="smoke"), partial)
    assert [c[0] for c in partial.calls] == ["evaluate"]

    # another seed changes every command line: everything is redone
    reseeded = FakeRunner(out)
    run_pipeline(PipelineConfig(out=str(out), budget="smoke", seed=1), reseeded)
    assert len(reseeded.calls) == 7

    forced = FakeRunner(out)
    run_pipeline(PipelineConfig(out=str(out), budget="smoke", seed=1, force=True), forced)
    assert len(forced.calls) == 7


def test_a_failed_step_stops_the_chain_and_a_rerun_goes_on_from_it(tmp_path, monkeypatch):
    _no_report(monkeypatch)
    out = tmp_path / "run"
    failing = FakeRunner(out, fail="train")
    result = run_pipeline(PipelineConfig(out=str(out), budget="smoke"), failing)
    assert result["failed"] == {"step": "train_passer", "code": 2}
    assert [c[0] for c in failing.calls] == ["collect", "collect", "identify", "train"]
    state = json.loads((out / STATE_FILE).read_text())["steps"]
    assert state["train_passer"]["status"] == "failed (exit 2)"
    rerun = FakeRunner(out)
    assert run_pipeline(PipelineConfig(out=str(out), budget="smoke"), rerun)["failed"] is None
    assert [c[0] for c in rerun.calls] == ["train", "train", "evaluate", "transfer"]


def test_a_redone_step_that_fails_keeps_its_last_good_output(tmp_path, monkeypatch):
    """The stages replace their folder whole only once they succeed: the pipeline must not
    delete it before a rerun of the step (collect's folder, which it adds to, excepted)."""
    _no_report(monkeypatch)
    out = tmp_path / "run"
    run_pipeline(PipelineConfig(out=str(out), budget="smoke"), FakeRunner(out))
    made = {p: p.read_text() for p in out.glob("*/made")}
    failing = FakeRunner(out, fail="transfer")
    result = run_pipeline(PipelineConfig(out=str(out), budget="smoke", target_world="sim"), failing)
    assert result["failed"]["step"] == "transfer"
    assert {p: p.read_text() for p in out.glob("*/made")} == made  # nothing lost


def test_a_changed_upstream_step_redoes_what_reads_it(tmp_path, monkeypatch):
    """The keys chain: a step whose input changed is redone although its own line is the
    same (the world profile feeds collect; identify's line does not name it)."""
    _no_report(monkeypatch)
    out = tmp_path / "run"
    run_pipeline(PipelineConfig(out=str(out), budget="smoke"), FakeRunner(out))
    other = FakeRunner(out)
    run_pipeline(PipelineConfig(out=str(out), budget="smoke", target_world="sim"), other)
    assert [c[0] for c in other.calls] == ["transfer"]
    state = json.loads((out / STATE_FILE).read_text())["steps"]
    assert set(state) == {s.name for s in plan(PipelineConfig(out=str(out), budget="smoke"))}


@pytest.mark.slow
def test_smoke_budget_runs_the_chain_and_writes_one_report(cli, tmp_path):
    out = tmp_path / "run"
    code, stdout, err = cli("pipeline", "--out", out, "--budget", "smoke", "--workers", "1")
    assert code == 0, err
    assert "report.md" in stdout
    text = (out / "report.md").read_text()
    headings = re.findall(r"^#+ (.*)$", text, re.MULTILINE)
    assert headings[1].startswith("Table 1") and headings[2].startswith("Table 2")
    links = re.findall(r"\]\(([^)#]+)\)", text)
    images = [link for link in links if link.endswith(".png")]
    assert images, "the report shows no picture"
    missing = [link for link in links if not (out / link).exists()]
    assert not missing, f"report links to missing files: {missing}"
    html = (out / "report.html").read_text()
    assert "<table>" in html and "<img" in html
    for step in ("collect_pass", "identify", "train_shooter", "transfer"):
        assert (out / "steps" / f"{step}.txt").is_file()
    assert "vslearn train --models" in text  # the command lines that made it

    before = {p: p.stat().st_mtime_ns for p in (out / "passer").iterdir()}
    code, stdout, err = cli(
        "pipeline", "--out", out, "--budget", "smoke", "--workers", "1", "--json"
    )
    assert code == 0, err
    assert json.loads(stdout)["ran"] == []
    assert {p: p.stat().st_mtime_ns for p in (out / "passer").iterdir()} == before


def test_changed_train_settings_redo_the_training_and_what_follows(tmp_path, monkeypatch):
    """The budget's settings without a flag reach train through its --config file: a change
    of them redoes the steps that read the file (and the later ones), not the collection."""
    import dataclasses

    import vslearn.stages.pipeline as pipeline

    _no_report(monkeypatch)
    out = tmp_path / "run"
    run_pipeline(PipelineConfig(out=str(out), budget="smoke"), FakeRunner(out))
    smoke = BUDGETS["smoke"]
    changed = dataclasses.replace(smoke, train_settings={**smoke.train_settings, "eval_points": 2})
    monkeypatch.setitem(pipeline.BUDGETS, "smoke", changed)
    again = FakeRunner(out)
    run_pipeline(PipelineConfig(out=str(out), budget="smoke"), again)
    assert [c[0] for c in again.calls] == ["train", "train", "evaluate", "transfer"]
