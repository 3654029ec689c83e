"""Your own robot's logs end to end: a foreign bag -> extract -> identify -> train --env log
-> act; the learned policy against the optimal action of the bag's known law."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from tests.helpers.foreign_bags import GAIN_X, GAIN_Y, write_foreign_bag
from vslearn.logs.tables import read_feature_table, table_inputs, write_table_atomic
from vslearn.rl.policy import Policy

COMMANDS = ["cmd_linear_x", "cmd_angular_z"]
CENTRE = (80.0, 60.0)  # the image centre of the helper's 160 x 120 frames


def _column(table, name):
    return np.asarray(
        [np.nan if v is None else v for v in table.column(name).to_pylist()], np.float64
    )


def _distance(cx, cy):
    return (np.abs(cx - CENTRE[0]) + np.abs(cy - CENTRE[1])) / 10.0


def _reward_table(path):
    """The extracted table with its reward column replaced by -|ball - image centre| (L1, in
    tens of pixels): row k's reward is the outcome of the command held at k - 1 (the log
    convention), and under the bag's law the best action brings the ball nearest the centre.
    The helper's own rewards are random, with no optimal action."""
    table = pq.read_table(path)
    reward = -_distance(_column(table, "ball_cx"), _column(table, "ball_cy"))
    table = table.set_column(table.schema.get_field_index("reward"), "reward", pa.array(reward))
    write_table_atomic(table, path)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """(folder, table, models, policy) of one run of the chain on a 40 s ROS1 bag."""
    from vslearn.cli import run

    root = tmp_path_factory.mktemp("own")
    truth = write_foreign_bag(root / "f.bag", "ros1", seconds=40.0, seed=1)
    table = root / "t.parquet"
    args = ["extract", str(truth["path"]), "--camera-topic", "/my/cam=robot"]
    args += ["--command-topic", "/my/cmd_vel", "--reward-topic", "/my/reward", "--out", str(table)]
    assert run(args) == 0
    _reward_table(table)
    assert table_inputs(read_feature_table(table)) == COMMANDS
    models = root / "models"  # identify's defaults: every target the table shows
    assert run(["identify", str(table), "--out", str(models)]) == 0
    assert sorted(p.name for p in models.glob("*.json")) == ["robot_ball.json"]
    policy = root / "pol"
    args = ["train", "--models", str(models), "--role", "robot", "--env", "log"]
    args += ["--data", str(table), "--out", str(policy), "--bins", "5", "--json"]
    assert run(args) == 0
    return root, table, models, policy


def test_the_policy_folder_records_its_actions_and_its_reward(trained):
    _, table, _, policy = trained
    doc = json.loads((policy / "policy.json").read_text())
    assert doc["role"] == "robot" and doc["env"] == "log"
    assert [m["name"] for m in doc["modules"]] == ["task"]
    assert doc["modules"][0]["rewards"] == {"reward": 1.0}
    actions = doc["actions"]
    assert actions["kind"] == "kmeans" and actions["columns"] == COMMANDS
    assert actions["names"] == [f"a{i}" for i in range(5)] and len(actions["vectors"]) == 5
    assert actions["source"]["k"] == 5
    assert doc["reward"]["column"] == "reward" and doc["reward"]["table"] == str(table)
    assert sum(doc["reward"]["logged_action_counts"]) > 300
    loaded = Policy.load(policy)
    assert loaded.role == "robot" and len(loaded.actions) == 5
    assert loaded.controller.modules[0].q.q.shape[1] == 5


def test_act_agrees_with_the_optimal_action_of_the_known_law_far_above_chance(trained, cli):
    root, table, _, policy = trained
    out = root / "act.parquet"
    code, stdout, err = cli("act", table, "--policy", policy, "--out", out)
    assert code == 0, err
    assert "agreement with the logged command's nearest action" in stdout
    assert "chance 1/5 = 0.200" in stdout
    assert out.is_file() and out.with_suffix(".png").stat().st_size > 1000
    frames = pq.read_table(out)
    t = read_feature_table(table)
    assert frames.num_rows == t.num_rows
    assert frames.column("step").to_pylist() == t.column("step").to_pylist()
    vectors = np.asarray(json.loads((policy / "policy.json").read_text())["actions"]["vectors"])
    chosen = np.asarray(frames.column("action").to_pylist())
    np.testing.assert_array_equal(
        np.stack([_column(frames, f"action_{c}") for c in COMMANDS], axis=1), vectors[chosen]
    )
    # the optimal action of each frame under cx' = cx + 8 linear.x, cy' = cy + 5 angular.z:
    # the one whose next ball position is nearest the centre (the next reward's best)
    cx, cy = _column(t, "ball_cx"), _column(t, "ball_cy")
    nxt_x = cx[:, None] + GAIN_X * vectors[None, :, 0]
    nxt_y = cy[:, None] + GAIN_Y * vectors[None, :, 1]
    optimal = np.argmin(_distance(nxt_x, nxt_y), axis=1)
    agreement = float(np.mean(chosen == optimal))
    chance = 1.0 / len(vectors)
    assert agreement > 2.5 * chance, (agreement, chance)  # measured: 0.7 (chance 0.2)
    # the logged commands are random: their nearest actions agree with the optimum by chance
    logged = np.asarray(frames.column("logged_action").to_pylist())
    ok = logged >= 0
    assert np.mean(logged[ok] == optimal[ok]) < 1.6 * chance
    # the printed agreement is the one with the logged action, as in the Parquet
    agree = frames.column("agree").to_pylist()
    rate = np.mean([a for a in agree if a is not None])
    assert f"{rate:.3f}" in stdout and agree.count(None) == int((~ok).sum())


def test_the_control_loop_call_is_the_batch_action(trained):
    """Policy.command(row), frame by frame with the logged command carried out, is the action
    act computed for the table (where the greedy choice is unique)."""
    root, table, _, policy = trained
    from vslearn.rl.envs import logged_transitions
    from vslearn.rl.policy import greedy_batch

    pol = Policy.load(policy)
    data = logged_transitions(table, "robot", pol.models, actions=pol.actions)
    assert list(data.extra["rows"]) == list(range(data.n))  # one episode, in step order
    batch, _, _ = greedy_batch(pol.controller, data.states)
    module = pol.controller.modules[0]
    q = module.q.rows(module.index_batch(data.states))
    unique = np.sum(q == q.max(axis=1, keepdims=True), axis=1) == 1
    rows = read_feature_table(table).to_pylist()
    pol.reset()
    chosen = []
    for k, row in enumerate(rows):
        if k:  # the command the robot carried out: the logged one
            pol.carried_out([rows[k - 1][c] for c in COMMANDS])
        command = pol.command(row)
        chosen.append(pol.actions.index_of(command))
        assert command.shape == (2,)
    assert unique.mean() > 0.9
    np.testing.assert_array_equal(np.asarray(chosen)[unique], batch[unique])


def test_train_model_env_runs_for_your_own_robot(trained):
    root, table, models, _ = trained
    from vslearn.cli import run

    out = root / "pol_model"
    args = ["train", "--models", str(models), "--role", "robot", "--env", "model"]
    args += ["--data", str(table), "--out", str(out), "--episodes", "20", "--actions", "3"]
    assert run(args) == 0
    doc = json.loads((out / "policy.json").read_text())
    assert doc["env"] == "model" and len(doc["actions"]["vectors"]) == 3


def test_bad_input_is_one_line_naming_the_file(trained, cli, tmp_path):
    root, table, models, policy = trained
    code, _, err = cli("act", root / "f.bag", "--policy", policy)
    assert code == 2 and "f.bag" in err and "vslearn extract" in err
    assert len(err.strip().splitlines()) == 1
    code, _, err = cli("act", table, "--policy", tmp_path / "nope")
    assert code == 2 and "nope" in err and len(err.strip().splitlines()) == 1
    code, _, err = cli(
        "train",
        "--models",
        models,
        "--role",
        "rob",
        "--env",
        "log",
        "--data",
        table,
        "--out",
        tmp_path / "p",
    )
    assert code == 2 and "no model of observer 'rob'" in err
    # a table without logged commands cannot give your own robot its actions
    plain = pq.read_table(table)
    plain = plain.replace_schema_metadata({})
    write_table_atomic(plain, tmp_path / "plain.parquet")
    code, _, err = cli(
        "train", "--models", models, "--role", "robot", "--env", "log",
        "--data", tmp_path / "plain.parquet", "--out", tmp_path / "p",
    )  # fmt: skip
    assert code == 2 and "plain.parquet" in err and "--command-topic" in err
