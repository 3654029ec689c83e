"""The learner in the pymunk world: features -> models -> states every step; evaluation helper."""

from __future__ import annotations

import json

import numpy as np

from tests.helpers.rl import train_role, write_role_models
from vslearn.rl.evaluation import run_trials
from vslearn.rl.policy import load_policy


class Forward:
    calls = 0

    def reset(self):
        pass

    def act(self, observation, rng):
        self.calls += 1
        return 1


def test_sim_training_and_trials(tmp_path):
    models = write_role_models(tmp_path / "models", "passer", l=2)
    write_role_models(models, "shooter", l=1)
    s = train_role(
        models,
        "passer",
        tmp_path / "passer",
        episodes=6,
        warmup_episodes=2,
        seed=5,
        eval_points=2,
        eval_episodes=3,
        restarts=1,
    )
    assert s["complete"] and s["steps"] > 0
    import pyarrow.parquet as pq

    curves = pq.read_table(tmp_path / "passer" / "curves.parquet").to_pydict()
    assert curves["kind"].count("greedy") == 2 and "training" in curves["kind"]
    assert all(0.0 <= v <= 1.0 for v in curves["success_rate"])
    policy = load_policy(tmp_path / "passer")
    r1 = run_trials("pass", 4, seed=9, passer=policy)
    r2 = run_trials("pass", 4, seed=9, passer=tmp_path / "passer")
    assert r1["rows"] == r2["rows"]  # deterministic, folder or object alike
    assert r1["trials"] == 4 and r1["pass_success"] == sum(r["passed"] for r in r1["rows"])
    assert 0.0 <= r1["pass_rate"] <= 1.0
    # the shooter learns with the passer's policy fixed in the full play
    s = train_role(
        models,
        "shooter",
        tmp_path / "shooter",
        episodes=6,
        warmup_episodes=3,
        seed=5,
        eval_points=1,
        eval_episodes=2,
        restarts=1,
        split_episodes=0,  # the split is kept as learned (the guard is tested on its own)
        passer=tmp_path / "passer",
    )
    doc = json.loads((tmp_path / "shooter" / "policy.json").read_text())
    assert doc["training"]["partner"] == str(tmp_path / "passer")
    assert doc["training"]["split_guard"] is None
    assert doc["modules"][0]["kernel"]["count"] > 0 and doc["composite"] is not None
    # the area gate (0.5 x the largest |reward|: goal 1, collision -0.3) survives the folder
    gates = [k.gate for k in load_policy(tmp_path / "shooter").controller.kernels]
    assert np.allclose(gates, [0.5, 0.15]) and np.isclose(doc["modules"][1]["kernel"]["gate"], 0.15)
    both = run_trials("pass_shoot", 2, seed=1, passer=policy, shooter=tmp_path / "shooter")
    assert both["trials"] == 2


def test_trial_accounting_with_a_known_behaviour():
    fwd = Forward()
    r = run_trials("pass", 3, seed=2, passer=fwd, shooter="stationary")
    assert fwd.calls == sum(row["steps"] for row in r["rows"])
    assert r["pass_success"] == sum(row["passed"] for row in r["rows"])
    assert r["collisions"] == sum(row["collisions"] for row in r["rows"])
    rates = run_trials("pass", 3, seed=2, passer=Forward())
    assert rates["rows"] == r["rows"]
    assert np.isclose(r["pass_rate"], r["pass_success"] / 3)
