"""Output folders through the CLI: a killed or failed run leaves the last good output byte for
byte, a second writer is refused with one line, a stale lock is taken over, a planted symlink
is not followed, collect keeps a folder to one set of settings, transfer cleans up."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.helpers.rl import train_role, write_feature_table
from vslearn.logs import outputs

ROOT = Path(__file__).resolve().parents[2]


def snapshot(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` (relative name -> bytes): equal means byte for byte."""
    return {
        str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()
    }


def one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def train_args(models, data, out, episodes):
    return ["train", "--models", models, "--role", "passer", "--out", out, "--env", "log"] + [
        "--data",
        data,
        "--episodes",
        str(episodes),
        "--checkpoint-every",
        "2",
    ]


@pytest.mark.slow
def test_a_killed_train_leaves_the_previous_policy_and_resume_finds_its_checkpoint(
    cli, models, tmp_path, monkeypatch
):
    data = write_feature_table(tmp_path / "f.parquet", "passer", episodes=30)
    policy = tmp_path / "policy"
    code, _, err = cli(*train_args(models, data, policy, 4))
    assert code == 0, err
    before = snapshot(policy)
    argv = [str(a) for a in train_args(models, data, policy, 120)]
    run = subprocess.Popen(
        [sys.executable, "-m", "vslearn", *argv],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env={**os.environ, "PYTHONPATH": str(ROOT), "VSLEARN_QUIET": "1"},
    )
    deadline = time.monotonic() + 300
    try:
        while not list(tmp_path.glob(".policy.staging-*/checkpoint/state.json")):
            assert run.poll() is None, run.stderr.read().decode()
            assert time.monotonic() < deadline, "no checkpoint written"
            time.sleep(0.02)
    finally:
        run.send_signal(signal.SIGKILL)
        run.wait()
    assert run.returncode == -signal.SIGKILL
    assert snapshot(policy) == before  # the last good policy, byte for byte
    # the rerun with --resume continues the killed run's staging folder (its lock is stale)
    monkeypatch.delenv("VSLEARN_QUIET")
    code, _, err = cli(*argv, "--resume", "--json")
    assert code == 0, err
    assert "taking over the lock of pid" in err and "train: resuming from" in err
    assert json.loads((policy / "policy.json").read_text())["training"]["phases"]
    assert snapshot(policy) != before
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []


def test_a_train_that_fails_before_its_first_checkpoint_leaves_no_trace(models, tmp_path):
    from tests.helpers.rl import ChaseEnv

    data = write_feature_table(tmp_path / "f.parquet", "passer", episodes=30)
    policy = tmp_path / "policy"
    train_role(models, "passer", policy, env="log", data=data, episodes=3, seed=1)
    before = snapshot(policy)

    class FullDisk(ChaseEnv):
        """Fails mid-learning, after the warm-up."""

        calls = 0

        def step(self, action):
            FullDisk.calls += 1
            if FullDisk.calls > 150:
                raise OSError(28, "No space left on device")
            return super().step(action)

    with pytest.raises(OSError, match="No space left"):
        train_role(
            models,
            "passer",
            policy,
            env_factory=lambda role, m, config: FullDisk(role, m, config),
            warmup_episodes=2,
            episodes=200,
            checkpoint_every=1000,
        )
    assert FullDisk.calls > 150  # it got as far as learning
    assert snapshot(policy) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.parquet", "models", "policy"]


def test_identify_failing_part_way_leaves_the_old_model_set_whole(cli, tmp_path, monkeypatch):
    import vslearn.logs.artifacts as artifacts

    table = write_feature_table(tmp_path / "f.parquet", "passer", episodes=30)
    models = tmp_path / "models"
    models.mkdir()
    (models / "passer_ball.json").write_text('{"old": "model"}\n')
    (models / "passer_goal.json").write_text('{"old": "model"}\n')
    before = snapshot(models)
    written = []
    real = artifacts.write_json_atomic

    def full_disk_after_one(path, obj):
        if written:
            raise OSError(28, "No space left on device", str(path))
        written.append(path)
        return real(path, obj)

    monkeypatch.setattr(artifacts, "write_json_atomic", full_disk_after_one)
    args = ("identify", table, "--out", models, "--lmax", "2", "--nmax", "2", "--workers", "1")
    code, _, err = cli(*args)
    assert code == 2 and "cannot write (no space left on the device)" in one_error_line(err)
    assert len(written) == 1  # one new model was written before the disk filled up
    assert snapshot(models) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.parquet", "models"]
    # with room on the disk, the new set replaces the old one as a whole
    monkeypatch.setattr(artifacts, "write_json_atomic", real)
    code, _, err = cli(*args)
    assert code == 0, err
    assert "old" not in (models / "passer_ball.json").read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.parquet", "models"]


COMMANDS = {
    "collect": lambda out: ["collect", "--out", out, "--episodes", "1"],
    "extract": lambda out: ["extract", out.parent / "logs", "--out", out],
    "identify": lambda out: ["identify", out.parent / "f.parquet", "--out", out],
    "train": lambda out: ["train", "--models", out.parent / "m", "--role", "passer", "--out", out],
    "evaluate": lambda out: ["evaluate", "--out", out, "--trials", "2"],
    "transfer": lambda out: (
        ["transfer", "--models", "m", "--passer", "p", "--shooter", "s"] + ["--out", out]
    ),
    "pipeline": lambda out: ["pipeline", "--out", out, "--budget", "smoke"],
    "act": lambda out: ["act", out.parent / "f.parquet", "--policy", "p", "--out", out],
}


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_a_second_writer_gets_one_line_and_exit_2(cli, tmp_path, command):
    out = tmp_path / ("out.parquet" if command in ("extract", "act") else "out")
    with outputs.locked_output(out, "collect"):
        code, _, err = cli(*COMMANDS[command](out))
        assert code == 2
        assert one_error_line(err) == (
            f"vslearn: error: {out}: in use by pid {os.getpid()} "
            "(vslearn collect); wait for it or stop it, or write to another folder"
        )
        assert not out.exists()


def test_a_stale_lock_is_taken_over(cli, tmp_path):
    out = tmp_path / "ev"
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        text=True,
        capture_output=True,
        check=True,
    )
    lock = {"pid": int(dead.stdout), "command": "vslearn evaluate --out ev"}
    outputs.lock_path(out).write_text(json.dumps(lock))
    code, _, err = cli("evaluate", "--out", out, "--trials", "2", "--workers", "1")
    assert code == 0, err
    assert (out / "summary.json").is_file() and not outputs.lock_path(out).exists()


def test_a_symlink_planted_at_the_lock_name_is_not_followed(cli, tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    outputs.lock_path(tmp_path / "ev").symlink_to(victim)
    code, _, err = cli("evaluate", "--out", tmp_path / "ev", "--trials", "2")
    assert code == 2 and "is a symlink" in one_error_line(err)
    assert victim.read_text() == "precious" and not (tmp_path / "ev").exists()


def test_evaluate_into_a_folder_of_other_files_is_refused(cli, tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    code, _, err = cli("evaluate", "--out", tmp_path, "--trials", "2", "--workers", "1")
    assert code == 2 and "holds 'notes.txt', which is not part of an evaluation folder" in err
    assert one_error_line(err) and sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]


def collect_args(out, episodes, seed):
    return ["collect", "--out", out, "--episodes", str(episodes), "--steps", "5"] + [
        "--no-images",
        "--seed",
        str(seed),
        "--workers",
        "1",
    ]


def test_collect_refuses_a_folder_with_episodes_of_other_settings(cli, tmp_path):
    logs = tmp_path / "logs"
    assert cli(*collect_args(logs, 2, seed=1))[0] == 0
    (logs / "episode_00000.mcap").unlink()  # a run that stopped: episode 1 only
    before = snapshot(logs)
    code, _, err = cli(*collect_args(logs, 1, seed=2))
    line = one_error_line(err)
    assert code == 2 and line.startswith(f"vslearn: error: {logs}: holds episodes of other")
    assert "episode_00001.mcap: seed 1 here, 2 now" in line
    assert snapshot(logs) == before
    # the same settings go on filling the folder
    assert cli(*collect_args(logs, 2, seed=1))[0] == 0
    assert sorted(p.name for p in logs.iterdir()) == ["episode_00000.mcap", "episode_00001.mcap"]


def test_a_transfer_that_exits_2_leaves_its_folder_as_it_was(cli, models, tmp_path):
    for role in ("passer", "shooter"):
        data = write_feature_table(tmp_path / f"{role}.parquet", role, episodes=10)
        train_role(models, role, tmp_path / role, env="log", data=data, episodes=2, seed=1)
    logs = tmp_path / "logs"  # one short log: too little to re-identify the models
    assert cli(*collect_args(logs, 1, seed=1))[0] == 0
    out = tmp_path / "transfer"
    out.mkdir()
    (out / "summary.json").write_text('{"previous": "run"}\n')
    (out / "report.md").write_text("# the previous transfer\n")
    before = snapshot(out)
    code, _, err = cli(
        "transfer",
        "--models",
        models,
        "--passer",
        tmp_path / "passer",
        "--shooter",
        tmp_path / "shooter",
        "--world",
        logs,
        "--out",
        out,
        "--workers",
        "1",
    )
    assert code == 2 and "features.parquet" in one_error_line(err)  # failed after extract
    assert snapshot(out) == before  # its logs, table and models removed, the old files kept
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
