"""collect's log times: from a fixed documented start by default, or the one given."""

from __future__ import annotations

import json

import pytest

from vslearn.logs.readers import open_log
from vslearn.stages.collect import DEFAULT_START, iso_time, start_time_ns


def collect(cli, out, *extra):
    code, _, err = cli(
        "collect", "--out", out, "--episodes", "2", "--steps", "5", "--seed", "3",
        "--no-images", "--workers", "1", *extra,
    )  # fmt: skip
    assert code == 0, err


def times(path):
    log = open_log(path)
    meta = log.metadata()["vslearn"]
    return log, meta, [m.t_ns for m in log.messages(topics=["/episode"])]


def test_logs_start_at_the_documented_date_episodes_end_to_end(cli, tmp_path):
    collect(cli, tmp_path / "a")
    jan_2026 = 1_767_225_600 * 10**9  # 2026-01-01T00:00:00Z
    assert start_time_ns(DEFAULT_START) == jan_2026
    for index in (0, 1):
        log, meta, stamps = times(tmp_path / "a" / f"episode_{index:05d}.mcap")
        start = jan_2026 + index * (5 + 1) * 100_000_000  # max steps 5: 6 messages per topic
        assert json.loads(meta["start_time_ns"]) == start == stamps[0]
        assert meta["start_time"] == iso_time(start) and meta["run_start_time"] == DEFAULT_START
        assert stamps == [start + k * 100_000_000 for k in range(len(stamps))]
        assert log.time_range_ns()[0] == start
    assert times(tmp_path / "a" / "episode_00001.mcap")[1]["start_time"] == (
        "2026-01-01T00:00:00.6Z"
    )
    # the default is fixed: a second run gives the same bytes
    collect(cli, tmp_path / "b")
    for name in ("episode_00000.mcap", "episode_00001.mcap"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()


def test_a_given_start_time_and_now(cli, tmp_path, monkeypatch):
    collect(cli, tmp_path / "given", "--start-time", "2024-06-30T12:00:00+02:00")
    _, meta, stamps = times(tmp_path / "given" / "episode_00000.mcap")
    assert meta["start_time"] == "2024-06-30T10:00:00Z" and stamps[0] == start_time_ns(
        "2024-06-30T10:00:00"
    )
    # another start time into the same folder: refused
    code, _, err = cli(
        "collect", "--out", tmp_path / "given", "--episodes", "2", "--steps", "5", "--seed",
        "3", "--no-images", "--workers", "1",
    )  # fmt: skip
    assert code == 2 and "start time" in err
    import time

    monkeypatch.setattr(time, "time_ns", lambda: 1_800_000_000_123_456_789)
    collect(cli, tmp_path / "now", "--start-time", "now")
    _, meta, _ = times(tmp_path / "now" / "episode_00000.mcap")
    assert json.loads(meta["start_time_ns"]) == 1_800_000_000_123_000_000  # to the ms
    assert meta["run_start_time"] == "2027-01-15T08:00:00.123Z"


@pytest.mark.parametrize("bad", ["yesterday", "1969-12-31T23:59:59Z"])
def test_a_bad_start_time_is_one_line(cli, tmp_path, bad):
    code, _, err = cli("collect", "--out", tmp_path / "x", "--start-time", bad)
    assert code == 2 and "--start-time" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()
