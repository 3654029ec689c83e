"""Rebasing a re-identified model onto the simulation model's state basis."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.helpers.rl import write_model
from vslearn.errors import VslearnError
from vslearn.rl.estimator import StateEstimator, batch_states, load_model
from vslearn.rl.rebase import rebase_model, save_rebased, similarity_transform


def _stream(seed: int, n_rows: int = 60, q: int = 4):
    rng = np.random.default_rng(seed)
    U = rng.integers(-1, 2, size=(n_rows, 2)).astype(float)
    Y = 5 + rng.standard_normal((n_rows, q))
    Y[rng.random(n_rows) < 0.15] = np.nan  # the target lost now and then
    episode = np.repeat([0, 1], [n_rows // 2, n_rows - n_rows // 2])
    step = np.concatenate([np.arange(n_rows // 2), np.arange(n_rows - n_rows // 2)])
    return U, Y, episode, step


def _well_conditioned(rng, n: int) -> np.ndarray:
    q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    return q @ np.diag(rng.uniform(0.5, 2.0, n)) * rng.choice([-1.0, 1.0], n)


@settings(max_examples=25, deadline=None)
@given(lag=st.integers(1, 3), n=st.integers(1, 4), seed=st.integers(0, 10_000))
def test_a_similarity_transform_changes_the_state_basis_and_no_prediction(
    tmp_path_factory, lag, n, seed
):
    model = load_model(write_model(tmp_path_factory.mktemp("m"), "passer", "ball", l=lag, n=n))
    T = _well_conditioned(np.random.default_rng(seed), n)
    moved = similarity_transform(model, T)
    U, Y, _, _ = _stream(seed)
    a, b = StateEstimator(model), StateEstimator(moved)
    for i in range(len(U)):
        u_prev = None if i == 0 else U[i - 1]
        s_a, s_b = a.update(u_prev, Y[i]), b.update(u_prev, Y[i])
        if s_a is None:
            assert s_b is None
            continue
        np.testing.assert_allclose(s_b, T @ s_a, atol=1e-9)
        np.testing.assert_allclose(b.predict_next(U[i]), a.predict_next(U[i]), atol=1e-9)
        if a.predict_output(U[i]) is not None:
            np.testing.assert_allclose(b.predict_output(U[i]), a.predict_output(U[i]), atol=1e-9)


def _grown(sim, seed: int, extra: int = 2):
    """A model of order sim.n + extra whose state holds sim's, mixed by a random basis."""
    rng = np.random.default_rng(seed)
    n = sim.n + extra
    width = sim.state_projection.shape[1]
    bigger = dataclasses.replace(
        sim,
        n=n,
        state_projection=np.vstack([sim.state_projection, rng.standard_normal((extra, width))]),
        A=0.5 * np.eye(n),
        B=np.vstack([sim.B, rng.standard_normal((extra, sim.m))]),
        C=np.hstack([sim.C, rng.standard_normal((sim.q, extra))]),
    )
    return similarity_transform(bigger, _well_conditioned(rng, n))


def _states(model, seed):
    U, Y, episode, step = _stream(seed, n_rows=400)
    return batch_states(model, U, Y, episode, step), (U, Y, episode, step)


def test_rebase_recovers_the_simulation_state_from_a_grown_rotated_model(tmp_path):
    sim = load_model(write_model(tmp_path, "passer", "ball", l=2, n=2))
    new = _grown(sim, seed=3)
    x_sim, stream = _states(sim, 1)
    x_new, _ = _states(new, 1)
    rebased = rebase_model(new, sim, x_new, x_sim)
    assert rebased.model.n == 4
    np.testing.assert_allclose(rebased.r2, 1.0, atol=1e-9)
    x_rb = batch_states(rebased.model, *stream)
    seen = np.all(np.isfinite(x_sim), axis=1)
    assert seen.sum() > 100
    np.testing.assert_allclose(x_rb[seen, :2] + rebased.offset, x_sim[seen], atol=1e-8)
    # the same model: its predictions are the identified one's
    a, b = StateEstimator(new), StateEstimator(rebased.model)
    U, Y = stream[0], stream[1]
    for i in range(40):
        a.update(None if i == 0 else U[i - 1], Y[i])
        b.update(None if i == 0 else U[i - 1], Y[i])
        if a.state() is not None:
            np.testing.assert_allclose(b.predict_next(U[i]), a.predict_next(U[i]), atol=1e-9)


def test_a_rebased_model_file_loads_and_says_what_it_was_rebased_onto(tmp_path):
    sim = load_model(write_model(tmp_path / "sim", "passer", "ball", l=2, n=2))
    new = _grown(sim, seed=5)
    x_sim, stream = _states(sim, 2)
    rebased = rebase_model(new, sim, _states(new, 2)[0], x_sim)
    saved = save_rebased(rebased, tmp_path / "passer_ball.json")
    loaded = load_model(saved.path)
    np.testing.assert_allclose(loaded.state_projection, rebased.model.state_projection)
    np.testing.assert_allclose(loaded.C, rebased.model.C)
    assert loaded.raw["basis"]["rebased_onto"] == "passer_ball.json"
    assert loaded.raw["basis"]["rows"] == rebased.rows
    from vslearn.stages.info import describe_json

    assert describe_json(saved.path)["basis"]["rebased_onto"] == "passer_ball.json"
    np.testing.assert_allclose(
        batch_states(loaded, *stream), batch_states(rebased.model, *stream), atol=1e-12
    )


def test_rebase_refuses_a_smaller_order_and_too_few_rows(tmp_path):
    sim = load_model(write_model(tmp_path, "passer", "ball", l=2, n=3))
    smaller = load_model(write_model(tmp_path / "s", "passer", "ball", l=2, n=2))
    x_sim, _ = _states(sim, 0)
    with pytest.raises(VslearnError, match="below the simulation"):
        rebase_model(smaller, sim, _states(smaller, 0)[0], x_sim)
    new = _grown(sim, seed=1)
    x_new, _ = _states(new, 0)
    lost = np.full_like(x_sim, np.nan)
    lost[:6] = x_sim[:6]
    with pytest.raises(VslearnError, match="too few"):
        rebase_model(new, sim, x_new, lost)
