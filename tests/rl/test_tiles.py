"""Tile coding (``--tilings``): shifted bins, a Q that averages them, and policies that use it."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.helpers.rl import chase_factory, train_role, write_feature_table
from vslearn.errors import BadInput
from vslearn.logs.artifacts import load_npz, save_npz_atomic
from vslearn.rl.discretise import Discretiser, TargetBins, fit_edges, tile_shifts
from vslearn.rl.modular import ModularController, Module, ModuleSpec
from vslearn.rl.policy import load_policy
from vslearn.rl.qlearning import QTable, Schedule, batch_update


@pytest.mark.parametrize("tilings", [2, 5, 8])
def test_each_component_is_shifted_by_every_fraction_once(tilings):
    shifts = np.array([tile_shifts(tilings, t, 4) for t in range(tilings)])  # (T, components)
    assert np.all(shifts[0] == 0.0)  # tiling 0: the plain bins
    assert np.all((shifts >= -0.5) & (shifts < 0.5))
    for c in range(4):  # odd strides: the T tilings take T distinct shifts
        assert len(np.unique(np.round(shifts[:, c] * tilings))) == tilings
    if tilings > 2:  # and components do not move in step
        assert not np.array_equal(shifts[:, 0], shifts[:, 1])


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=8, max_size=60),
    st.integers(2, 6),
    st.floats(-0.5, 0.4999),
)
def test_shifted_edges_stay_between_the_plain_ones(values, bins, shift):
    x = np.array(values)[:, None]
    plain = fit_edges(x, 1, bins)[0]
    moved = fit_edges(x, 1, bins, shift=[shift])[0]
    assert np.array_equal(fit_edges(x, 1, bins, shift=[0.0])[0], plain)
    lo = np.r_[x.min(), plain][:-1] if shift < 0 else plain
    hi = plain if shift < 0 else np.r_[plain[1:], x.max()]
    assert np.all(moved >= lo - 1e-9) and np.all(moved <= hi + 1e-9)
    assert np.all(np.diff(moved) >= 0)


def _bandit_edges(bins, tilings, x):
    return [
        fit_edges(x[:, None], 1, bins, shift=tile_shifts(tilings, t, 1)) for t in range(tilings)
    ]


@pytest.mark.parametrize("method", ["replay", "online"])
def test_tilings_place_a_decision_boundary_finer_than_one_tiling(method):
    """x uniform on [0, 1); action 0 pays 1 below 0.37, action 1 above. Two bins put the
    boundary at the median; eight shifted copies of them find it within a sixteenth."""
    rng = np.random.default_rng(0)
    x = rng.uniform(0.0, 1.0, 20_000)
    a = rng.integers(0, 2, len(x))
    reward = ((x < 0.37) == (a == 0)).astype(np.float64)
    grid = np.linspace(0.005, 0.995, 199)
    wrong = {}
    for tilings in (1, 8):
        tiles = [Discretiser([TargetBins("x", e)]) for e in _bandit_edges(2, tilings, x)]
        codes = np.stack([d.index({"x": x[:, None]}) for d in tiles], axis=-1)
        table = QTable(tiles[0].n_states, 2, tilings=tilings)
        states = codes if tilings > 1 else codes[:, 0]
        if method == "replay":
            batch_update(table, states, a, reward, Schedule())
        else:
            for s, u, r in zip(states, a, reward, strict=True):
                table.update(tuple(s) if tilings > 1 else int(s), int(u), r, Schedule())
        g = np.stack([d.index({"x": grid[:, None]}) for d in tiles], axis=-1)
        greedy = table.rows(g if tilings > 1 else g[:, 0]).argmax(axis=1)
        wrong[tilings] = grid[greedy != (grid >= 0.37)]
    assert wrong[1].min() >= 0.37 - 0.01 and wrong[1].max() >= 0.45  # all of [0.37, 0.5)
    assert len(wrong[8]) and np.abs(wrong[8] - 0.37).max() < 1 / 16
    assert len(wrong[8]) < len(wrong[1]) / 3


def test_composite_of_tiled_modules_starts_at_the_sum_of_their_q():
    rng = np.random.default_rng(2)
    specs = [
        ModuleSpec("a", ("p",), (("goal", 1.0),), "shoot", "goal"),
        ModuleSpec("b", ("q",), (), "shoot", None),
    ]
    modules = []
    for spec in specs:
        tiles = [
            Discretiser([TargetBins(f"r/{spec.targets[0]}", np.array([[k - 0.5, k + 0.5]]))])
            for k in range(3)
        ]
        q = QTable(tiles[0].n_states, 7, rng.normal(size=(3 * tiles[0].n_states, 7)), tilings=3)
        modules.append(Module(spec, "r", tiles[0], q, tiles[1:]))
    ctl = ModularController(modules)
    ctl.init_composite()
    states = {"r/p": rng.normal(size=(50, 1)), "r/q": rng.normal(size=(50, 1))}
    idx = [m.index_batch(states) for m in modules]
    assert idx[0].shape == (50, 3)
    np.testing.assert_allclose(
        ctl.composite.rows(ctl.composite_index(idx)),
        modules[0].q.rows(idx[0]) + modules[1].q.rows(idx[1]),
    )
    one = {"r/p": states["r/p"][7], "r/q": states["r/q"][7]}
    single = ctl.composite_index([m.index(one) for m in modules])
    assert isinstance(single, tuple) and ctl.value(
        -1, [m.index(one) for m in modules]
    ) == pytest.approx(ctl.composite.rows(ctl.composite_index(idx))[7].max())


def test_a_tiled_shooter_trains_saves_and_acts_as_it_learned(tmp_path, models):
    kw = dict(episodes=90, env_factory=chase_factory, warmup_episodes=4, eval_episodes=5, tilings=3)
    kw.update(select_episodes=8, split_episodes=8)  # through the restarts and the split guard
    train_role(models, "shooter", tmp_path / "a", seed=3, **kw)
    train_role(models, "shooter", tmp_path / "b", seed=3, **kw)
    a, b = load_npz(tmp_path / "a" / "policy.npz"), load_npz(tmp_path / "b" / "policy.npz")
    assert sorted(a) == sorted(b)
    for k in a:  # deterministic per seed
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    doc = json.loads((tmp_path / "a" / "policy.json").read_text())
    assert [m["tilings"] for m in doc["modules"]] == [3, 3] and doc["config"]["tilings"] == 3
    n = doc["modules"][0]["n_states"]
    assert a["q__shoot"].shape == (3 * n, 7) and "edges__shoot__1__2" in a
    assert a["q__composite"].shape[0] == 3 * doc["composite"]["n_states"]
    assert not np.array_equal(a["edges__shoot__0"], a["edges__shoot__0__1"])
    policy = load_policy(tmp_path / "a")
    assert policy.controller.tilings == 3
    features = {
        "ball": {"visible": True, "area": 9.0, "cx": 6.0, "cy": 6.1, "r": 6.2},
        "goal": {"visible": True, "area": 30.0, "cx": 80.0, "cy": 40.0, "r": 9.0},
        "robot": {"visible": False},
    }
    policy.reset()
    first = [policy.act(features) for _ in range(5)]
    policy.reset()
    assert [policy.act(features) for _ in range(5)] == first


def test_a_tiled_policy_warm_starts_and_learns_from_a_log(tmp_path, models):
    data = write_feature_table(tmp_path / "f.parquet", "shooter", episodes=30)
    kw = dict(env="log", data=data)
    tiled = dict(episodes=30, tilings=4, checkpoint_every=7, **kw)
    train_role(models, "shooter", tmp_path / "sim", **tiled)
    train_role(models, "shooter", tmp_path / "cut", stop_after=40, **tiled)
    train_role(models, "shooter", tmp_path / "cut", resume=True, **tiled)
    sim, cut = load_npz(tmp_path / "sim" / "policy.npz"), load_npz(tmp_path / "cut" / "policy.npz")
    for k in sim:  # a resumed tiled run ends as the uninterrupted one
        np.testing.assert_array_equal(sim[k], cut[k], err_msg=k)
    assert np.abs(sim["q__shoot"]).max() > 0
    warm = train_role(
        models, "shooter", tmp_path / "warm", episodes=1, init_policy=tmp_path / "sim", **kw
    )
    assert warm["complete"]
    doc = json.loads((tmp_path / "warm" / "policy.json").read_text())
    assert doc["config"]["tilings"] == 4  # the init policy's tilings are the default


def test_a_q_table_that_does_not_fit_its_tilings_is_bad_input(tmp_path, models):
    kw = dict(episodes=30, env_factory=chase_factory, warmup_episodes=3, eval_episodes=3, tilings=2)
    train_role(models, "passer", tmp_path / "p", restarts=1, **kw)  # any saved tiled policy
    arrays = load_npz(tmp_path / "p" / "policy.npz")
    arrays["q__pass"] = arrays["q__pass"][:-1]
    arrays["visits__pass"] = arrays["visits__pass"][:-1]
    save_npz_atomic(tmp_path / "p" / "policy.npz", **arrays)
    with pytest.raises(BadInput, match="policy.json"):
        load_policy(tmp_path / "p")
