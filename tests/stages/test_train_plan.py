"""``vslearn train``'s plan on stderr: its total is the episodes the run plays (learning and
greedy), the progress counts the same episodes, and the budgets are what the docs say."""

from __future__ import annotations

import json
import re

import pyarrow.parquet as pq
import pytest

from tests.helpers.rl import chase_factory, train_role, write_feature_table
from vslearn.rl.config import TrainConfig

TINY = """[train]
learner = "paper"
warmup_episodes = 2
eval_points = 1
eval_episodes = 2
select_episodes = 2
"""
SHORT = """[episode]
max_steps_pass = 15
max_steps_shoot = 15
max_steps_pass_shoot = 20
"""


@pytest.fixture
def batch_log(monkeypatch):
    """Progress lines as in a batch job: VSLEARN_QUIET unset, a line at every advance."""
    monkeypatch.delenv("VSLEARN_QUIET", raising=False)
    monkeypatch.setenv("VSLEARN_PROGRESS_INTERVAL", "0")


def _plan_total(err: str, unit: str = "episodes") -> int:
    return int(re.search(rf"plan, (\d+) {unit} in all", err).group(1))


def _progress(err: str, unit: str = "episodes") -> list[tuple[int, int]]:
    return [
        (int(d), int(t))
        for d, t in re.findall(rf"^train \w+ \(\w+\): (\d+)/(\d+) {unit} \(", err, re.M)
    ]


def _played(training: dict, config: dict) -> tuple[int, int]:
    """(learning, greedy) episodes a finished run recorded in its policy.json."""
    learning = sum(training["episodes"].values())
    greedy = (
        len(training["greedy_evaluations"]) * config["eval_episodes"]
        + len(training["restart_selection"]) * config["select_episodes"]
        + 2 * (training["split_guard"] or {}).get("episodes", 0)
    )
    return learning, greedy


def test_cli_plan_total_is_what_the_run_plays(cli, tmp_path, models, batch_log):
    (tmp_path / "tiny.toml").write_text(TINY)
    (tmp_path / "short.toml").write_text(SHORT)  # short episodes: a fast test
    out = tmp_path / "shooter"
    code, _, err = cli(
        "train",
        "--models",
        models,
        "--role",
        "shooter",
        "--out",
        out,
        "--episodes",
        "4",
        "--restarts",
        "2",
        "--split-episodes",
        "1",
        "--config",
        tmp_path / "tiny.toml",
        "--world",
        tmp_path / "short.toml",
        "--workers",
        "1",  # the restarts one after another: every episode on the progress lines
    )
    assert code == 0, err
    total = _plan_total(err)
    assert "(--episodes 4 per run, module phases x --restarts 2;" in err
    assert "  shoot: 2 runs x 2 = 4 learning + 4 greedy evaluation (2 x 2)" in err
    assert "  split guard: 2 greedy" in err
    assert "train: estimated time " in err and "an estimate" in err
    doc = json.loads((out / "policy.json").read_text())
    learning, greedy = _played(doc["training"], doc["config"])
    assert learning + greedy == total
    assert f"{learning} learning, {greedy} greedy" in err
    curves = pq.read_table(out / "curves.parquet").to_pydict()
    assert curves["kind"].count("training") == learning
    lines = _progress(err)
    assert lines[-1] == (total, total) and all(t == total for _, t in lines)
    assert [d for d, _ in lines[:-1]] == list(range(1, total + 1))  # every episode counted
    assert "; now shoot, run 1/2" in err and "; now split guard" in err
    # after each greedy evaluation the lines show its success, as a batch log reads it
    for ev in doc["training"]["greedy_evaluations"]:
        assert f"; greedy success {ev['success_rate']:.2f} ({ev['phase']})" in err
    assert "now shoot, run 1/2\n" in err  # before the first evaluation: none to show


def test_cli_progress_of_restarts_learned_at_once_counts_each_run_as_it_ends(
    cli, tmp_path, models, batch_log
):
    (tmp_path / "tiny.toml").write_text(TINY)
    (tmp_path / "short.toml").write_text(SHORT)
    args = ["train", "--models", models, "--role", "shooter", "--out", tmp_path / "p"]
    args += ["--episodes", "4", "--restarts", "2", "--split-episodes", "1", "--workers", "2"]
    code, _, err = cli(
        *args, "--config", tmp_path / "tiny.toml", "--world", tmp_path / "short.toml"
    )
    assert code == 0, err
    total = _plan_total(err)
    lines = _progress(err)
    assert lines[-1] == (total, total) and all(t == total for _, t in lines)
    done = [d for d, _ in lines[:-1]]
    # shoot: 2 runs of 2 learning + 2 evaluation + 2 selection episodes, reported as each ends
    assert done[:2] == [6, 12] and done == sorted(done) and done[-1] == total
    assert "; now shoot, runs 1-2/2 at once" in err and "; now split guard" in err


def test_cli_log_env_plan_counts_sweeps(cli, tmp_path, models, batch_log):
    data = write_feature_table(tmp_path / "f.parquet", "shooter")
    args = ["--models", models, "--role", "shooter", "--env", "log", "--data", data]
    code, _, err = cli("train", *args, "--out", tmp_path / "p", "--episodes", "3")
    assert code == 0, err
    assert "train shooter (log): plan, 9 sweeps in all" in err
    assert "train: the time is estimated after the first 1 sweep " in err
    assert _progress(err, "sweeps")[-1] == (9, 9)


def test_resumed_run_counts_from_its_checkpoint(tmp_path, models, batch_log, capsys):
    kw = dict(
        env_factory=chase_factory,
        episodes=6,
        restarts=2,
        warmup_episodes=2,
        eval_points=1,
        eval_episodes=2,
        select_episodes=2,
        split_episodes=1,
    )
    out = tmp_path / "p"
    first = train_role(models, "shooter", out, stop_after=5, **kw)
    assert not first["complete"]
    err = capsys.readouterr().err
    total = _plan_total(err)
    assert _progress(err)[-1][0] < total
    done = train_role(models, "shooter", out, resume=True, **kw)
    err = capsys.readouterr().err
    assert done["complete"] and _plan_total(err) == total
    assert _progress(err)[-1] == (total, total)
    config = json.loads((out / "policy.json").read_text())["config"]
    assert sum(_played(done, config)) == total


def test_default_budgets_are_the_documented_ones():
    from pathlib import Path

    docs = (Path(__file__).resolve().parents[2] / "docs" / "learning.md").read_text()
    shooter = TrainConfig(role="shooter", learner="paper").plan()
    passer = TrainConfig(role="passer", learner="paper").plan()
    assert (shooter["learning"], shooter["greedy"], shooter["total"]) == (9600, 5100, 14700)
    assert (passer["learning"], passer["greedy"], passer["total"]) == (6000, 2100, 8100)
    assert "8100 and 14700 episodes by default" in docs
    one = TrainConfig(role="passer", restarts=1, split_episodes=0, learner="paper").plan()
    assert one["learning"] == 2000 and one["phases"][0]["selection_episodes"] == 0
    log = TrainConfig(role="shooter", env="log").plan()
    assert log["unit"] == "sweeps" and log["total"] == log["learning"] == 900


@pytest.mark.parametrize("span", [1, 2, 3, 9, 10, 11, 25, 2400])
def test_evaluations_per_run_match_the_learner(span):
    from vslearn.rl.learner import _eval_due

    config = TrainConfig(role="passer")
    due = sum(_eval_due(config, e, span) for e in range(span))
    assert config.evaluations_per_run(span) == due


def test_a_ppo_run_in_a_batch_log_gives_its_plan_and_its_own_lines(
    cli, tmp_path, models, batch_log
):
    """One plan line, then the run's own progress lines (its greedy success once there is
    one), none of the maps inside it: a batch log of a default run stays readable."""
    (tmp_path / "tiny.toml").write_text(
        "[train.ppo]\nbatch_episodes = 5\neval_every = 1\neval_episodes = 2\nminibatch = 32\n"
    )
    (tmp_path / "short.toml").write_text(SHORT)
    code, _, err = cli(
        "train", "--models", models, "--role", "shooter", "--out", tmp_path / "p",
        "--episodes", "10", "--config", tmp_path / "tiny.toml", "--world", tmp_path / "short.toml",
        "--workers", "2",
    )  # fmt: skip
    assert code == 0, err
    assert "plan, 10 learning episodes in updates of 5, + about 2 greedy evaluations" in err
    lines = re.findall(r"^train shooter \(sim, ppo\): (\d+)/(\d+) episodes", err, re.M)
    assert lines and lines[-1] == ("10", "10")
    assert "greedy success" in err
    assert "rollouts" not in err and "greedy evaluation:" not in err
