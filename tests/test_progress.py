"""Progress on stderr: plain lines in a batch log (not a terminal), a rich bar on a terminal,
nothing with VSLEARN_QUIET; the executors report through it. Behaviour only: a fake clock,
never a measured time."""

from __future__ import annotations

import re
import sys

import pytest

from vslearn import progress
from vslearn.parallel import LocalExecutor

LINE = re.compile(
    r"^(?P<stage>[^:]+): (?P<done>\d+)/(?P<total>\d+) (?P<unit>\w+) \((?P<pct>\d+)%\)"
    r"(, (?P<rate>[\d.e+-]+) (?P=unit)/s)?(, (?P<eta>.+) left| , took .+)?"
)


class FakeClock:
    def __init__(self):
        self.now = 1000.0

    def __call__(self):
        return self.now


@pytest.fixture
def batch(monkeypatch):
    """stderr is not a terminal (pytest captures it), VSLEARN_QUIET unset, a fake clock."""
    monkeypatch.delenv("VSLEARN_QUIET", raising=False)
    monkeypatch.delenv("VSLEARN_PROGRESS_INTERVAL", raising=False)
    clock = FakeClock()
    monkeypatch.setattr(progress, "clock", clock)
    return clock


def _lines(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.strip()]


def test_batch_log_gets_a_line_at_most_every_interval_and_one_at_the_end(batch, capsys):
    with progress.progress_bar("train shooter (sim)", 1800, "episodes") as advance:
        for _ in range(9):  # 10 s apart, the default interval 30 s: lines at 30, 60, 90 s
            batch.now += 10
            advance(100)
    lines = _lines(capsys.readouterr().err)
    assert len(lines) == 4  # at 30, 60 and 90 s, and the end
    assert lines[0] == "train shooter (sim): 300/1800 episodes (17%), 10.0 episodes/s, 2m 30s left"
    assert lines[1].startswith("train shooter (sim): 600/1800 episodes (33%), 10.0 episodes/s, ")
    assert [LINE.match(x)["done"] for x in lines] == ["300", "600", "900", "900"]
    assert lines[-1] == "train shooter (sim): 900/1800 episodes (50%), 10.0 episodes/s, took 1m 30s"


def test_interval_from_the_environment(batch, capsys, monkeypatch):
    monkeypatch.setenv("VSLEARN_PROGRESS_INTERVAL", "0")
    with progress.progress_bar("collect", 3, "episodes") as advance:
        for _ in range(3):
            batch.now += 1
            advance()
    lines = _lines(capsys.readouterr().err)
    assert [LINE.match(x)["done"] for x in lines] == ["1", "2", "3", "3"]
    assert lines[0] == "collect: 1/3 episodes (33%), 1.00 episodes/s, 2s left"
    monkeypatch.setenv("VSLEARN_PROGRESS_INTERVAL", "not a number")
    assert progress.interval() == progress.DEFAULT_INTERVAL


def test_first_after_gives_an_early_line_and_completed_units_are_not_in_the_rate(batch, capsys):
    status = iter(["shoot, run 1/3", "shoot, run 2/3"])
    with progress.progress_bar(
        "train", 100, "episodes", completed=40, first_after=5, status=lambda: next(status)
    ) as advance:
        batch.now += 2
        advance(4)
        batch.now += 3
        advance(1)  # 5 done here in 5 s: the early line
        batch.now += 5
        advance(5)  # no line: the interval has not passed
    lines = _lines(capsys.readouterr().err)
    assert lines == [
        "train: 45/100 episodes (45%), 1.00 episodes/s, 55s left; now shoot, run 1/3",
        "train: 50/100 episodes (50%), 1.00 episodes/s, took 10s",
    ]


def test_quiet_prints_nothing_and_a_failure_prints_no_end_line(batch, capsys, monkeypatch):
    monkeypatch.setenv("VSLEARN_QUIET", "1")
    with progress.progress_bar("x", 2) as advance:
        advance(2)
    progress.log("a log line")
    assert capsys.readouterr().err == ""
    monkeypatch.delenv("VSLEARN_QUIET")
    with pytest.raises(RuntimeError), progress.progress_bar("x", 2) as advance:
        advance()
        raise RuntimeError("stop")
    assert capsys.readouterr().err == ""


def test_a_terminal_keeps_the_rich_bar(batch, monkeypatch):
    import io

    class Tty(io.StringIO):
        def isatty(self):
            return True

    fake = Tty()
    monkeypatch.setattr(sys, "stderr", fake)
    monkeypatch.setenv("VSLEARN_PROGRESS_INTERVAL", "0")
    with progress.progress_bar("collect", 4, "episodes") as advance:
        for _ in range(4):
            batch.now += 1
            advance()
    assert "episodes/s" not in fake.getvalue() and "(100%)" not in fake.getvalue()


def test_durations_and_rates_read_as_written():
    assert [progress.format_duration(s) for s in (0, 12.4, 446, 7260)] == [
        "0s",
        "12s",
        "7m 26s",
        "2h 01m",
    ]
    assert [progress.format_rate(r) for r in (0.04123, 3.1, 41.25, 412.4)] == [
        "0.0412",
        "3.10",
        "41.2",
        "412",
    ]


def _twice(x):
    return 2 * x


def test_the_executor_reports_in_units_of_its_items(batch, capsys):
    results = LocalExecutor(workers=1).map(
        _twice, [1, 2, 3], "trials (sim)", unit="trials", sizes=[4, 4, 2]
    )
    assert results == [2, 4, 6]
    lines = _lines(capsys.readouterr().err)
    # the first "wave" (one worker: one item) gives an early line, then the end
    assert [LINE.match(x)["done"] for x in lines] == ["4", "10"]
    assert lines[-1].startswith("trials (sim): 10/10 trials (100%)")
    with pytest.raises(ValueError):
        LocalExecutor(workers=1).map(_twice, [1, 2], sizes=[1])


def test_collect_and_evaluate_print_what_they_run_and_their_progress(cli, tmp_path, monkeypatch):
    monkeypatch.delenv("VSLEARN_QUIET", raising=False)
    args = ["--episodes", "2", "--steps", "5", "--no-images", "--workers", "1"]
    code, _, err = cli("collect", "--out", tmp_path / "logs", *args)
    assert code == 0, err
    assert "collect: 2 episode(s) x at most 5 steps (pass_shoot, world sim), 1 worker(s)" in err
    assert "collect: 2/2 episodes (100%)" in err
    code, _, err = cli("collect", "--out", tmp_path / "logs", *args)
    assert code == 0 and "collect:" not in err  # nothing left to run: no plan, no progress
    code, _, err = cli(
        "evaluate", "--trials", "3", "--out", tmp_path / "ev", "--workers", "1", "--samples", "0"
    )
    assert code == 0, err
    assert "evaluate: 3 trial(s) of pass_shoot in world sim" in err
    assert "evaluate (sim): 3/3 trials (100%)" in err
