"""A run killed with SIGKILL (the OOM killer, a scheduler's last word) takes its workers with it,
and a rerun removes what it left and gives the result of a run that was never killed.

Each killed run is a real ``python -m vslearn`` in its own session, so every process it
started is found by its session id; the reruns and the reference runs are in-process.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from vslearn.cli import run

pytestmark = [
    pytest.mark.skipif(
        not Path("/proc/self/task").is_dir(), reason="finds the processes of a run in /proc (Linux)"
    ),
    pytest.mark.slow,  # each case runs a stage three times, once in a new interpreter
]

ROOT = Path(__file__).resolve().parents[1]


# --------------------------------------------------------------------------- processes
def start(*args, cwd: Path) -> subprocess.Popen:
    """``python -m vslearn ARGS`` in a new session (its id is the process's pid)."""
    env = dict(os.environ, VSLEARN_QUIET="1")
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    return subprocess.Popen(
        [sys.executable, "-m", "vslearn", *map(str, args)],
        cwd=cwd,
        env=env,
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )


def children(pid: int) -> list[int]:
    found = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            found += [int(c) for c in (task / "children").read_text().split()]
        except OSError:
            pass
    return found


def session(sid: int) -> list[int]:
    """The live (not zombie) processes of session ``sid``."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        state, _ppid, _pgrp, their_sid = stat.rsplit(")", 1)[1].split()[:4]
        if int(their_sid) == sid and state != "Z":
            found.append(int(entry.name))
    return found


def wait_for(condition, seconds: float, what: str):
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.02)
    pytest.fail(f"timed out waiting for {what}")


def kill_parent_when(proc: subprocess.Popen, ready, what: str) -> list[int]:
    """SIGKILL the parent alone once ``ready()``; returns the workers it had. Fails if any
    process of its session is still alive a few seconds later."""
    workers: list[int] = []
    try:

        def is_ready():
            if proc.poll() is not None:
                pytest.fail(f"the run ended before {what}: {proc.stderr.read().decode()}")
            workers[:] = children(proc.pid)
            return ready(workers)

        wait_for(is_ready, 120, what)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        left = session(proc.pid)
        deadline = time.monotonic() + 5
        while left and time.monotonic() < deadline:
            time.sleep(0.05)
            left = session(proc.pid)
        assert not left, f"processes of the killed run still alive: {left}"
    finally:
        for pid in session(proc.pid):  # only the processes this test started
            os.kill(pid, signal.SIGKILL)
        proc.stderr.close()
    return workers


# --------------------------------------------------------------------------- results
def digest(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` (hidden ones too) -> the hash of its bytes."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def hidden(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob(".*"))


COLLECT = ("--episodes", "3", "--steps", "80", "--seed", "3")


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> Path:
    """Three logged episodes with camera images (the input of extract)."""
    out = tmp_path_factory.mktemp("logs") / "logs"
    assert run(["collect", "--out", str(out), "--workers", "2", *COLLECT, "--json"]) == 0
    return out


# --------------------------------------------------------------------------- the stages
def test_collect_killed_leaves_no_worker_and_a_rerun_completes_it(tmp_path, logs):
    out = tmp_path / "logs"
    proc = start("collect", "--out", out, "--workers", "2", *COLLECT, cwd=tmp_path)
    workers = kill_parent_when(
        proc, lambda w: w and list(out.glob(".*.part")), "an episode being written"
    )
    assert workers and hidden(out)  # it had workers, and left their temporary files
    assert run(["collect", "--out", str(out), "--workers", "2", *COLLECT, "--json"]) == 0
    assert hidden(out) == []
    assert digest(out) == digest(logs)


def test_extract_killed_leaves_no_worker_and_a_rerun_gives_the_same_table(tmp_path, logs):
    ref, out = tmp_path / "ref" / "f.parquet", tmp_path / "out" / "f.parquet"
    out.parent.mkdir()
    args = ["--source", "images", "--workers", "2"]
    assert run(["extract", str(logs), "--out", str(ref), *args, "--json"]) == 0
    proc = start("extract", logs, "--out", out, *args, cwd=tmp_path)
    parts = lambda: list(out.parent.glob(".f.parquet.parts-*"))  # noqa: E731
    workers = kill_parent_when(proc, lambda w: w and parts(), "the parts being written")
    assert workers and parts()
    assert run(["extract", str(logs), "--out", str(out), *args, "--json"]) == 0
    assert hidden(out.parent) == []
    assert digest(out.parent) == digest(ref.parent)


def test_identify_killed_leaves_no_worker_and_a_rerun_gives_the_same_models(tmp_path):
    from tests.stages.test_identify import feature_table
    from vslearn.logs.tables import write_table_atomic

    table = write_table_atomic(feature_table(1, episodes=4), tmp_path / "train.parquet")
    args = [str(table), "--lmax", "5", "--nmax", "5", "--workers", "2"]
    ref, out = tmp_path / "ref", tmp_path / "out"
    assert run(["identify", *args, "--out", str(ref), "--json"]) == 0
    proc = start("identify", *args, "--out", out, cwd=tmp_path)
    assert kill_parent_when(proc, lambda w: len(w) == 2, "the fitting workers")
    assert run(["identify", *args, "--out", str(out), "--json"]) == 0
    assert digest(out) == digest(ref)


def test_evaluate_killed_leaves_no_worker_and_a_rerun_gives_the_same_results(tmp_path):
    args = ["--trials", "4", "--seed", "2", "--workers", "2"]
    ref, out = tmp_path / "ref", tmp_path / "out"
    assert run(["evaluate", "--out", str(ref), *args, "--json"]) == 0
    proc = start("evaluate", "--out", out, *args, cwd=tmp_path)
    assert kill_parent_when(proc, lambda w: len(w) == 2, "the playing workers")
    assert run(["evaluate", "--out", str(out), *args, "--json"]) == 0
    assert digest(out) == digest(ref)


def _policy(folder: Path) -> tuple[dict, dict]:
    """The policy's arrays and its JSON without the measured times."""
    with np.load(folder / "policy.npz") as data:
        arrays = {k: data[k].tolist() for k in data.files}
    doc = json.loads((folder / "policy.json").read_text())
    doc.get("training", {}).pop("wall_time_s", None)
    doc.pop("digest", None)  # a digest of the document, the times included
    return arrays, doc


def test_train_killed_then_resumed_ends_with_the_same_policy(tmp_path, models):
    from tests.helpers.rl import write_feature_table

    data = write_feature_table(tmp_path / "f.parquet", "passer", episodes=30)
    args = ["--models", str(models), "--role", "passer", "--env", "log", "--data", str(data)]
    args += ["--episodes", "200", "--checkpoint-every", "5", "--seed", "1"]
    ref, out = tmp_path / "ref", tmp_path / "out"
    assert run(["train", *args, "--out", str(ref), "--json"]) == 0
    proc = start("train", *args, "--out", out, cwd=tmp_path)
    # the run's checkpoint is in its staging folder beside --out (docs/formats.md)
    state = lambda: list(tmp_path.glob(".out.staging-*/checkpoint/state.json"))  # noqa: E731
    kill_parent_when(proc, lambda _: state(), "a checkpoint")
    assert not (out / "policy.json").exists()
    assert run(["train", *args, "--out", str(out), "--resume", "--json"]) == 0
    assert hidden(out) == []
    assert _policy(out) == _policy(ref)
