"""``-`` as a Parquet table on stdin or stdout: extract --out - | identify -, stdout clean."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

ROOT = Path(__file__).resolve().parents[2]


def vslearn(*args) -> list[str]:
    return [sys.executable, "-m", "vslearn", *map(str, args)]


def environment() -> dict[str, str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.pop("VSLEARN_QUIET", None)  # the log lines on, to see that they stay on stderr
    return env


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    from vslearn.cli import run

    out = tmp_path_factory.mktemp("pipes") / "logs"
    args = ["--episodes", "4", "--no-images", "--seed", "3", "--workers", "1"]
    assert run(["collect", "--out", str(out), *args]) == 0
    return out


def test_extract_into_identify_through_a_pipe(logs, tmp_path):
    extract = subprocess.Popen(
        vslearn("extract", logs, "--source", "features", "--out", "-", "--workers", "1"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=environment(),
    )
    identify = subprocess.run(
        vslearn(
            "identify", "-", "--out", tmp_path / "models", "--l", "1", "--workers", "1", "--json"
        ),
        stdin=extract.stdout,
        capture_output=True,
        env=environment(),
        timeout=120,
    )
    extract.stdout.close()
    extract_err = extract.stderr.read().decode()
    assert extract.wait(timeout=60) == 0, extract_err
    assert identify.returncode == 0, identify.stderr.decode()
    assert "rows from 4 log(s)" in extract_err  # the summary line went to stderr
    rows = json.loads(identify.stdout)["models"]
    assert len(rows) == 5 and all(r["windows"] > 0 for r in rows)
    assert (tmp_path / "models" / "shooter_goal.json").is_file()


def test_stdout_carries_only_the_table_a_file_would_hold(logs, tmp_path, cli):
    args = ["--source", "features", "--workers", "1"]
    assert cli("extract", logs, *args, "--out", tmp_path / "t.parquet")[0] == 0
    piped = subprocess.run(
        vslearn("extract", logs, *args, "--out", "-"), capture_output=True, env=environment()
    )
    assert piped.returncode == 0, piped.stderr.decode()
    assert piped.stdout == (tmp_path / "t.parquet").read_bytes()
    assert pq.read_table(io.BytesIO(piped.stdout)).num_rows > 0
    assert not list(tmp_path.glob(".*"))  # no temporary left beside the table either


def piped_stdin(monkeypatch, data: bytes) -> None:
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(data)))


def test_info_reads_a_table_on_stdin(logs, tmp_path, cli, monkeypatch):
    table = tmp_path / "t.parquet"
    assert cli("extract", logs, "--source", "features", "--out", table, "--workers", "1")[0] == 0
    piped_stdin(monkeypatch, table.read_bytes())
    code, out, err = cli("info", "-", "--json")
    assert code == 0, err
    doc = json.loads(out)
    described = doc[0] if isinstance(doc, list) else doc
    assert described["kind"] == "feature table" and described["logs"] == 4


@pytest.mark.parametrize(
    "data, needle",
    [(b"", "-: stdin is empty"), (b"not parquet", "-: stdin is not a readable Parquet table")],
)
def test_bad_stdin_is_one_line(data, needle, tmp_path, cli, monkeypatch):
    piped_stdin(monkeypatch, data)
    code, out, err = cli("identify", "-", "--out", tmp_path / "m")
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1
    assert out == "" and not (tmp_path / "m").exists()


def test_json_and_a_table_on_stdout_are_refused(logs, cli):
    code, out, err = cli("extract", logs, "--source", "features", "--out", "-", "--json")
    assert code == 2 and "--json and --out - both write on stdout" in err and out == ""
