"""CVA on simulated systems of known order: order, eigenvalues, windows, degenerate data."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vslearn.sysid import (
    CVA,
    CVASearch,
    DegenerateChannelError,
    InsufficientData,
    load_model,
    windows,
)
from vslearn.sysid.synthetic import random_system, simulate_system

EIG = [0.9, 0.55, -0.45]


def data(seed: int, n_samples: int = 2000, noise: float = 0.1, eig=EIG, q: int = 2):
    system = random_system(len(eig), 2, q, seed, eigenvalues=eig)
    u, y = simulate_system(system, n_samples, seed + 1000, state_noise=noise, output_noise=noise)
    return system, u, y


def test_true_order_is_found_for_most_seeds():
    found = []
    for seed in range(8):
        _, u, y = data(seed)
        search = CVASearch(lmax=6, nmax=6, logdet_stop=-np.inf).fit(u, y)
        found.append(search.best_n_)
    assert sum(n == 3 for n in found) >= 6, found


def test_eigenvalues_are_recovered():
    system, u, y = data(3, n_samples=6000, noise=0.05, eig=[0.9, 0.5 + 0.3j, 0.5 - 0.3j])
    model = CVA(l=5, n=3).fit(u, y)
    est = np.sort_complex(model.eigenvalues())
    true = np.sort_complex(system.eigenvalues)
    assert np.max(np.abs(est - true)) < 0.03, (est, true)


def test_one_step_prediction_beats_free_run_and_is_close_to_noise_floor():
    system, u, y = data(5, n_samples=4000)
    model = CVA(l=4, n=3).fit(u, y)
    uv, yv = simulate_system(system, 2000, 77, state_noise=0.1, output_noise=0.1)
    one = model.predict(uv, yv)
    free = model.simulate(uv, yv)
    err_one = np.nanmean((yv - one) ** 2)
    err_free = np.nanmean((yv - free) ** 2)
    assert err_one < err_free
    assert err_one < 0.2 * np.var(yv)


def _recipe(model: dict, u: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The DESIGN.md prediction recipe with plain numpy, straight from the JSON dict."""
    l = model["l"]  # noqa: E741
    ut = (u - np.array(model["input_mean"])) / np.array(model["input_scale"])
    yt = (y - np.array(model["output_mean"])) / np.array(model["output_scale"])
    P = np.array(model["state_projection"])
    pm = np.array(model["past_mean"])
    C, D = np.array(model["C"]), np.array(model["D"])
    out = np.full(y.shape, np.nan)
    for t in range(l, len(y)):
        p = np.concatenate(
            [ut[t - j] for j in range(1, l + 1)] + [yt[t - j] for j in range(1, l + 1)]
        )
        mu = P @ (p - pm)
        out[t] = np.array(model["output_mean"]) + np.array(model["output_scale"]) * (
            C @ mu + D @ ut[t]
        )
    return out


def test_predict_matches_the_contract_recipe_from_the_json_file(tmp_path):
    system, u, y = data(2, n_samples=1500)
    model = CVA(l=3, n=3).fit(u, y)
    path = model.save(tmp_path / "m.json", observer="shooter", target="ball")
    raw = json.loads(path.read_text())
    assert raw["format"] == "vslearn.cva/1"
    for key in (
        "observer",
        "target",
        "inputs",
        "outputs",
        "l",
        "k",
        "n",
        "log_det_R",
        "aic",
        "n_samples",
        "n_windows",
        "input_mean",
        "input_scale",
        "output_mean",
        "output_scale",
        "past_mean",
        "state_projection",
        "A",
        "B",
        "C",
        "D",
        "search",
    ):
        assert key in raw, key
    assert np.array(raw["state_projection"]).shape == (3, 3 * 4)
    uv, yv = simulate_system(system, 300, 9, state_noise=0.1, output_noise=0.1)
    expected = _recipe(raw, uv, yv)
    got = load_model(path).predict(uv, yv)
    assert np.isnan(got[:3]).all()
    np.testing.assert_allclose(got[3:], expected[3:], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(model.predict(uv, yv)[3:], expected[3:], rtol=1e-9, atol=1e-9)


def test_state_update_matches_the_contract():
    system, u, y = data(4, n_samples=3000, noise=0.02)
    model = CVA(l=4, n=3).fit(u, y)
    mu = model.transform(u, y)
    us = (u - model.input_mean_) / model.input_scale_
    nxt = mu[:-1] @ model.A_.T + us[:-1] @ model.B_.T
    ok = np.isfinite(mu[1:]).all(axis=1) & np.isfinite(nxt).all(axis=1)
    resid = mu[1:][ok] - nxt[ok]
    assert np.mean(resid**2) < 0.1 * np.mean(mu[1:][ok] ** 2)


def test_windows_never_span_episodes():
    _, u1, y1 = data(6, n_samples=700)
    _, u2, y2 = data(7, n_samples=500)
    u, y = np.vstack([u1, u2]), np.vstack([y1, y2])
    ep = np.r_[np.zeros(700), np.ones(500)]
    a = CVA(l=3, n=2).fit(u, y, episodes=ep)
    assert a.n_windows_ == (700 - 3 - 3 + 1) + (500 - 3 - 3 + 1)
    # the same data with the episodes swapped, or separated by a NaN row, give the same model
    b = CVA(l=3, n=2).fit(np.vstack([u2, u1]), np.vstack([y2, y1]), episodes=ep[::-1])
    gap = np.full((1, 2), np.nan)
    c = CVA(l=3, n=2).fit(np.vstack([u1, gap, u2]), np.vstack([y1, gap, y2]))
    for other in (b, c):
        assert other.n_windows_ == a.n_windows_
        np.testing.assert_allclose(
            np.abs(other.state_projection_), np.abs(a.state_projection_), atol=1e-8
        )
        np.testing.assert_allclose(other.log_det_R_, a.log_det_R_, rtol=1e-9)
    assert c.n_windows_dropped_ == 6  # the windows that would have covered the NaN row
    # predictions restart after a boundary: the first l rows of each episode are unknown
    pred = a.predict(u, y, episodes=ep)
    assert np.isnan(pred[700:703]).all() and np.isfinite(pred[703]).all()


def test_nan_and_inf_rows_drop_windows_and_are_counted():
    _, u, y = data(8, n_samples=1000)
    y = y.copy()
    y[100, 0] = np.nan
    y[500, 1] = np.inf
    model = CVA(l=2, n=2).fit(u, y)
    assert model.n_windows_dropped_ == 2 * (2 + 2)
    assert model.n_windows_ == 1000 - 4 + 1 - 8
    assert model.n_samples_ == 998


@settings(max_examples=60, deadline=None)
@given(
    valid=st.lists(st.booleans(), min_size=1, max_size=40),
    labels=st.lists(st.integers(0, 2), min_size=40, max_size=40),
    before=st.integers(1, 3),
    after=st.integers(0, 3),
)
def test_window_starts_match_brute_force(valid, labels, before, after):
    valid = np.array(valid)
    ep = np.array(labels[: valid.size])
    brk = windows.episode_breaks(valid.size, ep)
    ids = windows.run_ids(valid, brk)
    got = windows.window_starts(ids, before, after)
    epi = np.cumsum(brk)
    expected = [
        t
        for t in range(before, valid.size - after + 1)
        if valid[t - before : t + after].all() and len(set(epi[t - before : t + after])) == 1
    ]
    assert got.tolist() == expected


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), before=st.integers(1, 3), after=st.integers(1, 3))
def test_window_moments_match_explicit_stacks(seed, before, after):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(60, 3))
    starts = np.sort(rng.choice(np.arange(before, 60 - after + 1), size=20, replace=False))
    total, gram = windows.window_moments(x, starts, before, after)
    z = np.stack([x[t - before : t + after].ravel() for t in starts])
    np.testing.assert_allclose(total, z.sum(0), atol=1e-10)
    np.testing.assert_allclose(gram, z.T @ z, atol=1e-10)


def test_constant_and_duplicated_channels_raise_a_clear_error():
    _, u, y = data(9, n_samples=800)
    with pytest.raises(DegenerateChannelError, match="'y2' is constant"):
        CVA(l=2).fit(u, np.c_[y[:, 0], np.full(800, 3.0)])
    with pytest.raises(DegenerateChannelError, match="'y3' duplicates 'y1'"):
        CVA(l=2).fit(u, np.c_[y, 2.0 * y[:, 0] + 1.0])
    with pytest.raises(DegenerateChannelError, match="input column 'u2' is constant"):
        CVA(l=2).fit(np.c_[u[:, 0], np.zeros(800)], y)


def test_rank_deficient_outputs_do_not_break_the_fit():
    _, u, y = data(10, n_samples=800)
    y3 = np.c_[y, y[:, 0] - 0.5 * y[:, 1]]  # a linear combination: R is singular
    model = CVA(l=2).fit(u, y3)
    assert np.isfinite(model.log_det_R_) and np.isfinite(model.A_).all()


def test_too_few_samples_for_l():
    _, u, y = data(11, n_samples=40)
    with pytest.raises(InsufficientData, match="l=5"):
        CVA(l=5).fit(u, y)


def test_no_inputs_is_a_time_series_model():
    system = random_system(2, 1, 2, 12, eigenvalues=[0.8, -0.5])
    _, y = simulate_system(system, 2000, 3, state_noise=0.3, output_noise=0.05)
    model = CVA(l=3, n=2).fit(None, y)
    assert model.B_.shape == (2, 0) and model.D_.shape == (2, 0)
    assert np.isfinite(model.predict(None, y)[3:]).all()
    np.testing.assert_allclose(np.sort(model.eigenvalues().real), [-0.5, 0.8], atol=0.1)


def test_free_run_of_a_noise_free_system_is_nearly_exact():
    # not exact to rounding: the contract's predictor has no intercept, and the window means
    # differ from the sample means by edge effects of order l/N
    system = random_system(2, 2, 2, 13, eigenvalues=[0.7, -0.3])
    u, y = simulate_system(system, 1500, 4, state_noise=0.0, output_noise=0.0)
    model = CVA(l=3, n=2).fit(u, y)
    free = model.simulate(u, y)
    assert np.nanmax(np.abs(free - y)) < 5e-3 * np.abs(y).max()


def test_fit_is_reproducible():
    _, u, y = data(14)
    a, b = CVA(l=3).fit(u, y), CVA(l=3).fit(u, y)
    from vslearn.logs.artifacts import to_json_text

    assert to_json_text(a.to_dict()) == to_json_text(b.to_dict())


@settings(max_examples=15, deadline=None)
@given(
    gain=st.floats(1e-3, 1e4),
    offset=st.floats(-1e4, 1e4),
    ugain=st.floats(1e-2, 1e2),
)
def test_predictions_are_invariant_to_the_units_of_the_channels(gain, offset, ugain):
    _, u, y = data(15, n_samples=600)
    base = CVA(l=2, n=2).fit(u, y)
    scaled = CVA(l=2, n=2).fit(ugain * u - 3.0, gain * y + offset)
    pred = scaled.predict(ugain * u - 3.0, gain * y + offset)
    np.testing.assert_allclose(
        pred[2:],
        gain * base.predict(u, y)[2:] + offset,
        rtol=1e-6,
        atol=1e-6 * (gain + abs(offset)),
    )
    # log|R| is in the outputs' own units: it moves by q log(gain^2)
    assert scaled.log_det_R_ == pytest.approx(base.log_det_R_ + 2 * 2 * np.log(gain), abs=1e-6)
