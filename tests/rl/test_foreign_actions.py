"""Your own robot's actions: the k-means action set of logged commands, its mapping, its
record, and the learner's pieces that read it (states, the task module, the config)."""

from __future__ import annotations

import numpy as np
import pytest

from vslearn.actions import (
    ACTION_NAMES,
    ROBOT_ACTIONS,
    ActionSet,
    action_index,
    command_inputs,
    kmeans_actions,
)
from vslearn.errors import VslearnError
from vslearn.rl.config import TrainConfig
from vslearn.rl.modular import ROLE_MODULES, TASK, role_modules, task_spec

COLUMNS = ("cmd_linear_x", "cmd_angular_z")


def _clusters(seed=0, n=300):
    rng = np.random.default_rng(seed)
    centres = np.array([[-1.0, 0.0], [0.0, 0.5], [1.0, 0.0], [0.0, -0.5]])
    labels = rng.integers(len(centres), size=n)
    return centres, labels, centres[labels] + 0.05 * rng.standard_normal((n, 2))


def test_kmeans_finds_the_centres_deterministically_and_maps_each_command_to_the_nearest():
    centres, labels, commands = _clusters()
    a = kmeans_actions(commands, COLUMNS, k=4, seed=3)
    b = kmeans_actions(commands, COLUMNS, k=4, seed=3)
    np.testing.assert_array_equal(a.vectors, b.vectors)
    assert len(a) == 4 and a.names == ("a0", "a1", "a2", "a3") and a.columns == COLUMNS
    # every true centre has a found centre next to it, and the order is by component
    for c in centres:
        assert np.min(np.linalg.norm(a.vectors - c, axis=1)) < 0.05
    assert list(a.vectors[:, 0]) == sorted(a.vectors[:, 0])
    # another seed finds the same centres (well separated clusters)
    np.testing.assert_allclose(kmeans_actions(commands, COLUMNS, 4, seed=11).vectors, a.vectors)
    # each command maps to its cluster's centre; NaN: no action
    idx = a.index_batch(commands)
    mapped = a.vectors[idx]
    np.testing.assert_allclose(mapped, centres[labels], atol=0.05)
    assert a.index_of([np.nan, 0.0]) == -1
    assert a.index_of(a.vectors[2]) == 2
    # the model inputs at an action are its centre's values, in the model's order
    np.testing.assert_array_equal(a.inputs(1, ["cmd_angular_z"]), a.vectors[1, [1]])
    np.testing.assert_array_equal(a.inputs(1, list(COLUMNS)), a.vectors[1])
    with pytest.raises(KeyError):
        a.inputs(0, ["u_v"])


def test_the_nearest_centre_is_in_standardised_units():
    # linear.x spans +-1, angular.z +-10: unscaled, z alone would decide
    rng = np.random.default_rng(0)
    c = np.stack([rng.choice([-1.0, 1.0], 400), 10 * rng.uniform(-1, 1, 400)], axis=1)
    a = kmeans_actions(c, COLUMNS, k=2, seed=0)
    assert sorted(np.sign(a.vectors[:, 0])) == [-1.0, 1.0]  # split on x, the clear gap
    assert a.index_of([1.0, -9.0]) == a.index_of([1.0, 9.0])


def test_the_action_set_round_trips_through_json_and_the_robot_set_keeps_its_api():
    _, _, commands = _clusters()
    a = kmeans_actions(commands, COLUMNS, k=3, seed=1)
    b = ActionSet.from_json(a.to_json())
    np.testing.assert_array_equal(a.vectors, b.vectors)
    assert (b.names, b.columns, b.kind) == (a.names, a.columns, "kmeans")
    np.testing.assert_array_equal(a.index_batch(commands), b.index_batch(commands))
    assert ActionSet.from_json(ROBOT_ACTIONS.to_json()) is ROBOT_ACTIONS
    assert ROBOT_ACTIONS.names == ACTION_NAMES and len(ROBOT_ACTIONS) == 7
    for v in (-1, 0, 1):
        for p in (-1, 0, 1):
            assert ROBOT_ACTIONS.index_of([v, p]) == action_index(v, p)
    u = np.array([[1.0, 1.0], [-1.0, 1.0]])
    names = ("u_v", "u_phi", "u_turn")
    np.testing.assert_array_equal(ROBOT_ACTIONS.model_inputs(u, names), command_inputs(u, names))


def test_too_few_distinct_commands_for_the_actions_is_refused():
    with pytest.raises(ValueError, match="distinct"):
        kmeans_actions(np.array([[0.0, 0.0], [1.0, 1.0], [np.nan, 0.0]]), COLUMNS, k=3)


def test_a_foreign_role_is_one_task_module_on_the_logged_reward():
    spec = role_modules("robot", ["ball"])[0]
    assert spec == task_spec(["ball"]) and spec.name == TASK and spec.targets == ("ball",)
    assert spec.reward([], 2.5) == 2.5 and spec.reward(["goal"], -1.0) == -1.0
    assert role_modules("shooter") is ROLE_MODULES["shooter"]
    assert ROLE_MODULES["shooter"][0].reward(["goal"], 7.0) == 1.0  # soccer: events only


def test_the_config_of_a_foreign_role():
    c = TrainConfig(role="robot", env="log")
    assert c.actions == 5 and c.phases() == [(TASK, 300)] and c.runs(TASK) == 1
    assert c.to_json()["actions"] == 5
    assert "actions" not in TrainConfig(role="passer", env="log").to_json()
    assert TrainConfig(role="robot", env="model", episodes=50, actions=3).phases() == [(TASK, 50)]
    with pytest.raises(VslearnError, match="passer or shooter"):
        TrainConfig(role="robot", env="sim")
    with pytest.raises(VslearnError, match="soccer robots have their 7"):
        TrainConfig(role="passer", env="log", actions=4)
    with pytest.raises(VslearnError, match="--actions"):
        TrainConfig(role="robot", env="log", actions=0)
