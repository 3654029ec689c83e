"""The paper's l/AIC search (section 4.3): stopping rules, AIC/BIC, fixed (l, n)."""

from __future__ import annotations

import numpy as np
import pytest

from vslearn.sysid import CVA, CVASearch, n_parameters
from vslearn.sysid.synthetic import random_system, simulate_system


def data(seed=0, n_samples=2000, scale=1.0, noise=0.1):
    system = random_system(3, 2, 2, seed, eigenvalues=[0.9, 0.55, -0.45])
    u, y = simulate_system(system, n_samples, seed + 50, state_noise=noise, output_noise=noise)
    return u, scale * y


def test_lambda_counts_theta_and_r():
    assert n_parameters(3, 2, 4) == (3 + 4) * (3 + 2) + 4 * 5 // 2


def test_rule_a_stops_at_the_first_l_with_negative_log_det_r():
    u, y = data()  # outputs of order 1, noise 0.1: log|R| < 0 already at l = 1
    search = CVASearch(lmax=6, nmax=6, logdet_stop=0.0).fit(u, y)  # the paper's threshold
    assert search.best_l_ == 1 and search.path_[0]["log_det_R"] < 0
    assert "log|R| < 0" in search.stop_reason_
    assert {r["l"] for r in search.table_} == {1}


def test_rule_b_continues_while_aic_decreases_then_keeps_the_previous_l():
    u, y = data(scale=1000.0)  # large units: log|R| stays > 0, so only rule (b) applies
    search = CVASearch(lmax=8, nmax=6).fit(u, y)
    aics = [r["aic"] for r in search.path_]
    assert all(r["log_det_R"] > 0 for r in search.path_)
    if "stopped decreasing" in search.stop_reason_:
        assert aics[-1] >= aics[-2]
        assert search.best_l_ == search.path_[-2]["l"]
    assert all(a > b for a, b in zip(aics[:-2], aics[1:-1], strict=False))
    assert search.best_n_ == 3


def test_aic_is_minimal_over_n_at_the_chosen_l():
    u, y = data(1)
    search = CVASearch(lmax=5, nmax=6, logdet_stop=-np.inf).fit(u, y)
    rows = [r for r in search.table_ if r["l"] == search.best_l_]
    assert search.best_.aic_ == min(r["aic"] for r in rows)
    assert search.best_.search_ == search.table_
    # every n was tried at every l (rank permitting), with the windows used
    assert all(r["n_windows"] == 2000 - 2 * r["l"] + 1 for r in search.table_)


def test_bic_picks_no_larger_order_than_aic():
    u, y = data(2, n_samples=1500)
    a = CVASearch(lmax=4, nmax=8, logdet_stop=-np.inf, early_stop=False).fit(u, y)
    b = CVASearch(lmax=4, nmax=8, logdet_stop=-np.inf, early_stop=False, criterion="bic").fit(u, y)
    assert b.best_n_ <= a.best_n_


def test_fixed_l_and_n_match_the_plain_estimator():
    u, y = data(3)
    s = CVASearch(ls=[3], orders=[2]).fit(u, y)
    m = CVA(l=3, n=2).fit(u, y)
    assert (s.best_l_, s.best_n_) == (3, 2)
    np.testing.assert_allclose(s.best_.A_, m.A_)
    np.testing.assert_allclose(s.predict(u, y)[3:], m.predict(u, y)[3:])


def test_one_svd_per_l_gives_the_same_models_as_separate_fits():
    u, y = data(4)
    s = CVASearch(ls=[2], nmax=4, early_stop=False).fit(u, y)
    for row in s.table_:
        single = CVA(l=2, n=row["n"]).fit(u, y)
        assert single.log_det_R_ == pytest.approx(row["log_det_R"], rel=1e-12)


def test_search_stops_at_the_largest_l_the_data_allow():
    u, y = data(5, n_samples=120)
    s = CVASearch(lmax=20, nmax=3, logdet_stop=-np.inf, early_stop=False).fit(u, y)
    assert s.stop_reason_.startswith("too few windows")
    assert max(r["l"] for r in s.table_) < 20
