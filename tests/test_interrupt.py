"""Ctrl-C (SIGINT) and a batch scheduler's SIGTERM: one line on stderr, exit 128 + signal, no
traceback (the workers' neither), no temporary file left, no process left."""

from __future__ import annotations

import os
import signal

import pytest

from tests.test_kill import hidden, session, start, wait_for
from vslearn.cli import interrupted_line

pytestmark = pytest.mark.skipif(
    not os.path.isdir("/proc/self/task"), reason="finds the processes of a run in /proc (Linux)"
)


@pytest.mark.parametrize(
    ("signum", "code", "group"),
    [(signal.SIGINT, 130, True), (signal.SIGTERM, 143, False)],
    ids=["ctrl-c-to-the-process-group", "sigterm-to-the-parent"],
)
def test_an_interrupted_collect_says_one_line_and_cleans_up(tmp_path, signum, code, group):
    out = tmp_path / "logs"
    args = ("collect", "--out", out, "--episodes", "6", "--steps", "150", "--workers", "2")
    proc = start(*args, cwd=tmp_path)
    try:

        def writing():
            assert proc.poll() is None, proc.stderr.read().decode()
            return list(out.glob(".*.part"))

        wait_for(writing, 120, "an episode being written")
        # a terminal's Ctrl-C reaches every process of the foreground group, workers too
        os.killpg(proc.pid, signum) if group else os.kill(proc.pid, signum)
        assert proc.wait(timeout=30) == code
        err = proc.stderr.read().decode()
        assert err == "vslearn: interrupted; rerun to resume\n"
        wait_for(lambda: not session(proc.pid), 5, "the workers to go")
        assert hidden(out) == []
    finally:
        for pid in session(proc.pid):
            os.kill(pid, signal.SIGKILL)
        proc.stderr.close()


@pytest.mark.parametrize(
    ("argv", "hint"),
    [
        (["collect", "--out", "x"], "rerun to resume"),
        (["--config", "c.toml", "pipeline"], "rerun to resume"),
        (["train", "--resume"], "rerun with --resume to resume"),
        (["extract", "x.mcap"], "rerun to start again"),
        (["evaluate"], "rerun to start again"),
    ],
)
def test_the_line_says_what_a_rerun_does(argv, hint):
    assert interrupted_line(argv) == f"vslearn: interrupted; {hint}"


def test_an_interrupt_inside_a_pipeline_step_is_reported_once_by_the_pipeline(
    tmp_path, monkeypatch, capsys
):
    import vslearn.stages.collect as collect_stage
    from vslearn.cli import run
    from vslearn.interrupts import Interrupted

    def interrupted(*args, **kwargs):
        raise Interrupted(signal.SIGINT)

    monkeypatch.setattr(collect_stage, "collect", interrupted)
    out = tmp_path / "run"
    before = signal.getsignal(signal.SIGINT)  # SIG_IGN in a job started with & by a shell
    assert run(["pipeline", "--out", str(out), "--budget", "smoke", "--workers", "1"]) == 130
    err = capsys.readouterr().err
    assert err.count("vslearn: interrupted") == 1 and "Traceback" not in err
    assert err.rstrip("\n").splitlines()[-1] == "vslearn: interrupted; rerun to resume"
    assert signal.getsignal(signal.SIGINT) is before  # given back
