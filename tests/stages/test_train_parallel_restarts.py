"""``train``'s restarts learned at once on an executor: the same policy, the same selection
record, and resume across a phase boundary equal to an uninterrupted run."""

from __future__ import annotations

import functools
import json
import os
from pathlib import Path

import numpy as np
import pytest

from tests.helpers.rl import ChaseEnv, train_role, without_timing
from vslearn.logs.artifacts import load_npz

POLICY_TIMING = {"wall_time_s", "digest"}  # a document's digest covers its times


def _pid_env(folder: Path, role, models, config):
    """A ChaseEnv that notes the process that built it (the parent, or a worker)."""
    (folder / f"{os.getpid()}").touch()
    return ChaseEnv(role, models, config)


def _factory(tmp_path: Path, name: str):
    folder = tmp_path / f"pids-{name}"
    folder.mkdir()
    return folder, functools.partial(_pid_env, folder)


def _same_result(a: Path, b: Path) -> None:
    """policy.npz byte for byte, policy.json apart from its timing fields."""
    qa, qb = load_npz(a / "policy.npz"), load_npz(b / "policy.npz")
    assert sorted(qa) == sorted(qb)
    for k in qa:
        np.testing.assert_array_equal(qa[k], qb[k], err_msg=k)
    assert (a / "policy.npz").read_bytes() == (b / "policy.npz").read_bytes()
    ja = without_timing(json.loads((a / "policy.json").read_text()), POLICY_TIMING)
    jb = without_timing(json.loads((b / "policy.json").read_text()), POLICY_TIMING)
    assert ja == jb


KW = dict(
    episodes=60, warmup_episodes=3, seed=5, eval_episodes=4, select_episodes=6, split_episodes=6
)


@pytest.mark.parametrize("role", ["passer", "shooter"])
def test_parallel_restarts_equal_the_sequential_run(tmp_path, models, role):
    seq_pids, seq_env = _factory(tmp_path, "seq")
    par_pids, par_env = _factory(tmp_path, "par")
    seq = train_role(models, role, tmp_path / "seq", env_factory=seq_env, workers=1, **KW)
    par = train_role(models, role, tmp_path / "par", env_factory=par_env, workers=2, **KW)
    assert len(list(seq_pids.iterdir())) == 1  # one process learned every run
    assert len(list(par_pids.iterdir())) > 1  # the workers built their own environments
    assert [s["run"] for s in par["restart_selection"]][:3] == [0, 1, 2]
    assert par["restart_selection"] == seq["restart_selection"]
    assert par["greedy_evaluations"] == seq["greedy_evaluations"]
    assert without_timing(par["phases"], POLICY_TIMING) == without_timing(
        seq["phases"], POLICY_TIMING
    )
    assert (par["steps"], par["q_updates"]) == (seq["steps"], seq["q_updates"])
    _same_result(tmp_path / "seq", tmp_path / "par")


@pytest.mark.parametrize("stop", [108, 120, 122])  # shooter: shoot ends at 3 x 36 = 108
def test_resume_across_parallel_runs_equals_the_uninterrupted_run(tmp_path, models, stop):
    """Stopped at the end of the shoot phase (108: its three runs learned at once), at the
    end of avoid's first two runs (120: 108 + 2 x 6, learned at once), or inside avoid's last
    run (122), then resumed with workers."""
    _, env = _factory(tmp_path, "env")
    kw = dict(KW, checkpoint_every=10, env_factory=env)
    train_role(models, "shooter", tmp_path / "full", workers=1, **kw)
    part = train_role(models, "shooter", tmp_path / "cut", workers=2, stop_after=stop, **kw)
    assert not part["complete"] and part["episodes_done"] == stop
    done = train_role(models, "shooter", tmp_path / "cut", workers=2, resume=True, **kw)
    assert done["complete"]
    _same_result(tmp_path / "full", tmp_path / "cut")


@pytest.mark.slow
def test_dask_restarts_equal_the_sequential_run(tmp_path, models):
    pytest.importorskip("distributed")
    _, env = _factory(tmp_path, "env")
    kw = dict(KW, env_factory=env)
    train_role(models, "passer", tmp_path / "seq", workers=1, **kw)
    train_role(models, "passer", tmp_path / "dask", executor="dask", workers=2, **kw)
    _same_result(tmp_path / "seq", tmp_path / "dask")


def test_cli_restarts_on_workers_equal_one_worker(cli, tmp_path, models, monkeypatch):
    """Through the CLI, on the real sim world: --workers 2 against --workers 1."""
    few = tmp_path / "few.toml"
    few.write_text(
        "[train]\nlearner = 'paper'\nwarmup_episodes = 2\neval_points = 2\neval_episodes = 2\n"
        "select_episodes = 3\n"
    )
    outs = []
    for workers in ("1", "2"):
        out = tmp_path / f"w{workers}"
        args = ["train", "--models", models, "--role", "passer", "--out", out]
        args += ["--episodes", "6", "--restarts", "2", "--config", few, "--workers", workers]
        code, _, err = cli(*args)
        assert code == 0, err
        outs.append(out)
    _same_result(*outs)


def test_an_env_factory_that_cannot_be_pickled_learns_the_restarts_in_turn(tmp_path, models):
    pids, env = _factory(tmp_path, "lambda")
    train_role(models, "passer", tmp_path / "seq", env_factory=env, workers=1, **KW)
    unpicklable = lambda role, m, config: env(role, m, config)  # noqa: E731
    train_role(models, "passer", tmp_path / "lam", env_factory=unpicklable, workers=2, **KW)
    assert len(list(pids.iterdir())) == 1  # no worker built an environment
    _same_result(tmp_path / "seq", tmp_path / "lam")
