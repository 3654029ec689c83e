"""Potential-based shaping: bounded potentials, and the optimal Q moves by exactly -Phi(s)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.helpers.rl import ChaseEnv, train_role, write_feature_table, write_role_models
from vslearn.errors import VslearnError
from vslearn.rl.config import TrainConfig
from vslearn.rl.discretise import Discretiser, TargetBins
from vslearn.rl.estimator import load_models
from vslearn.rl.learner import episode_rng, run_episode
from vslearn.rl.modular import ROLE_MODULES, ModularController, Module
from vslearn.rl.qlearning import Schedule
from vslearn.rl.shaping import module_potential


@pytest.fixture(scope="module")
def passer_models(tmp_path_factory):
    folder = write_role_models(tmp_path_factory.mktemp("m") / "models", "passer", l=1)
    return load_models(folder)


def _frame(models, ball, partner):
    """Model outputs of one frame: ``ball`` = (r, cx) or None, ``partner`` = cx or None."""
    out = {}
    for key, value in (("passer/ball", ball), ("passer/shooter", partner)):
        m = models[key]
        if value is None:
            out[key] = np.full(m.q, np.nan)
            continue
        y = np.array(m.output_mean, dtype=np.float64)
        cols = {c.rsplit("_", 1)[1]: i for i, c in enumerate(m.outputs)}
        if key == "passer/ball":
            y[cols["r"]], y[cols["cx"]] = value
        else:
            y[cols["cx"]] = value
        out[key] = y
    return out


finite = st.floats(-50, 50, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(r=finite, cx=finite, partner=finite, weight=st.floats(0.01, 2.0))
def test_potential_is_bounded_and_zero_without_the_ball(passer_models, r, cx, partner, weight):
    phi = module_potential("passer", "pass", passer_models, weight)
    value = phi(_frame(passer_models, (r, cx), partner))
    assert 0.0 <= value <= weight
    assert phi(_frame(passer_models, None, partner)) == 0.0
    # in line with the partner is worth at least as much as off the line, at the same size
    assert phi(_frame(passer_models, (r, partner), partner)) >= value - 1e-12
    # a nearer (larger) ball is worth at least as much, on the same line
    assert phi(_frame(passer_models, (r + 1.0, cx), partner)) >= value - 1e-12
    rows = {
        k: np.vstack([_frame(passer_models, (r, cx), partner)[k]] * 2)
        for k in ("passer/ball", "passer/shooter")
    }
    np.testing.assert_allclose(phi.batch(rows), value)


def test_no_potential_without_weight_or_pair(passer_models):
    assert module_potential("passer", "pass", passer_models, 0.0) is None
    assert module_potential("shooter", "avoid", passer_models, 1.0) is None
    with pytest.raises(VslearnError, match="shaping must be >= 0"):
        Schedule(shaping=-0.1)


class ShapedChase(ChaseEnv):
    """The chase MDP with camera outputs: the ball grows and drifts off the partner's column
    as it comes nearer, so Phi differs from state to state."""

    def __init__(self, models):
        super().__init__("passer", models, max_steps=10**6)
        self.models = models
        self._frames = [_frame(models, (8.0 - pos, 2.0 * pos), 3.0) for pos in range(7)]

    def outputs(self):
        return self._frames[self.pos]


def _learn_chase(models, shaping: float):
    spec = ROLE_MODULES["passer"][0]
    edges = np.array([[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]])  # s[0] = pos + 0.5: one code per pos
    disc = Discretiser(
        [TargetBins("passer/ball", edges), TargetBins("passer/shooter", np.array([[1e9]]))]
    )
    controller = ModularController([Module(spec, "passer", disc)])
    sched = Schedule(gamma=0.9, alpha0=1.0, alpha_min=1.0, replay_backward=False, shaping=shaping)
    config = TrainConfig(role="passer", schedule=sched, learner="paper")
    env = ShapedChase(models)
    rows = [
        run_episode(env, controller, "pass", config, episode_rng(0, 0, e), 0.6) for e in range(150)
    ]
    phi, index = {}, {}
    potential = module_potential("passer", "pass", models, shaping)
    for pos in range(7):
        env.pos = pos
        phi[pos] = potential(env.outputs()) if potential is not None else 0.0
        index[pos] = disc.index_one(env._states())
    return controller.modules[0].q, rows, phi, index


def test_shaping_moves_the_optimal_q_by_minus_phi_and_keeps_the_policy(passer_models):
    """Ng, Harada and Russell's theorem on the held-action (SMDP) learner: with
    F = gamma**k Phi(s') - Phi(s) and Phi = 0 at the end, Q*_shaped(s, a) = Q*(s, a) - Phi(s)."""
    q0, rows0, _, _ = _learn_chase(passer_models, 0.0)
    q1, rows1, phi, index = _learn_chase(passer_models, 0.8)
    assert len(set(np.round(list(phi.values())[1:], 6))) == 6  # Phi differs per state
    for pos in range(1, 7):  # pos 0 ends the episode
        s = index[pos]
        assert q0.visits[s].min() > 0
        np.testing.assert_allclose(q1.q[s], q0.q[s] - phi[pos], atol=1e-9)
        assert q1.q[s].argmax() == q0.q[s].argmax()
    # the curves report the task's own return (+1 pass, -0.3 per collision), not the shaped one
    for row in rows0 + rows1:
        collisions = (float(row["success"]) - row["return"]) / 0.3
        assert abs(collisions - round(collisions)) < 1e-9 and round(collisions) >= 0


def test_log_env_with_shaping_is_recorded_and_deterministic(tmp_path):
    models = write_role_models(tmp_path / "models", "passer", l=1)
    data = write_feature_table(tmp_path / "f.parquet", "passer", episodes=10)
    kw = dict(env="log", data=data, episodes=15, schedule=Schedule(shaping=0.4))
    a = train_role(models, "passer", tmp_path / "a", **kw)
    train_role(models, "passer", tmp_path / "b", **kw)
    plain = train_role(models, "passer", tmp_path / "c", env="log", data=data, episodes=15)
    from vslearn.logs.artifacts import load_npz

    qa, qb, qc = (load_npz(tmp_path / n / "policy.npz") for n in "abc")
    for k in qa:
        np.testing.assert_array_equal(qa[k], qb[k])
    assert any(not np.array_equal(qa[k], qc[k]) for k in qa)
    assert a["complete"] and plain["complete"]
    import json

    doc = json.loads((tmp_path / "a" / "policy.json").read_text())
    assert doc["config"]["schedule"]["shaping"] == 0.4


def test_models_without_the_features_are_one_clear_line(cli, tmp_path):
    models = write_role_models(tmp_path / "models", "passer", l=1)
    path = models / "passer_ball.json"
    doc = json.loads(path.read_text())
    doc["outputs"] = [c.replace("ball_cx", "ball_visible") for c in doc["outputs"]]
    path.write_text(json.dumps(doc))
    data = write_feature_table(tmp_path / "f.parquet", "passer", episodes=4)
    args = ["train", "--models", models, "--role", "passer", "--env", "log", "--data", data]
    code, _, err = cli(*args, "--out", tmp_path / "p", "--episodes", "2")
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "passer_ball.json" in err and "--shaping 0" in err
    assert not (tmp_path / "p").exists()
    code, _, err = cli(*args, "--out", tmp_path / "q", "--episodes", "2", "--shaping", "0")
    assert code == 0, err


def test_a_warm_start_keeps_the_shaping_its_q_was_learned_with(tmp_path):
    models = write_role_models(tmp_path / "models", "passer", l=1)
    data = write_feature_table(tmp_path / "f.parquet", "passer", episodes=10)
    kw = dict(env="log", data=data, episodes=5)
    train_role(models, "passer", tmp_path / "sim", shaping=0.5, **kw)
    train_role(models, "passer", tmp_path / "warm", init_policy=tmp_path / "sim", **kw)
    train_role(models, "passer", tmp_path / "own", init_policy=tmp_path / "sim", shaping=0.0, **kw)
    weight = {
        n: json.loads((tmp_path / n / "policy.json").read_text())["config"]["schedule"]["shaping"]
        for n in ("sim", "warm", "own")
    }
    assert weight == {"sim": 0.5, "warm": 0.5, "own": 0.0}
    # a configuration written before shaping existed was learned on the paper's rewards
    assert Schedule.from_json({"gamma": 0.9}).shaping == 0.0 and Schedule().shaping == 0.3


def test_negative_shaping_is_one_line_and_exit_2(cli, tmp_path):
    models = write_role_models(tmp_path / "models", "passer", l=1)
    out = tmp_path / "p"
    code, _, err = cli(
        "train", "--models", models, "--role", "passer", "--out", out, "--shaping", "-1"
    )
    assert code == 2 and "shaping must be >= 0" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()
