"""The defaults that serve: a unit-free l search and a stable A (public API and CLI)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vslearn.sysid import CVA, CVASearch, load_model
from vslearn.sysid.synthetic import random_system, simulate_system


def data(seed=0, n_samples=2000, scale=1.0, noise=0.1):
    system = random_system(3, 2, 2, seed, eigenvalues=[0.9, 0.55, -0.45])
    u, y = simulate_system(system, n_samples, seed + 50, state_noise=noise, output_noise=noise)
    return u, scale * y


def unstable_data(n_samples=400, seed=0):
    """An open-loop unstable plant (eigenvalues 1.01 and 0.5): the fitted A is unstable."""
    system = random_system(2, 1, 1, seed, eigenvalues=[1.01, 0.5])
    return simulate_system(system, n_samples, seed + 1, state_noise=0.05, output_noise=0.05)


# ---------------------------------------------------------------- the l search


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e3])
def test_the_default_search_finds_the_order_in_any_units(scale):
    u, y = data(scale=scale)
    search = CVASearch(lmax=8, nmax=6).fit(u, y)
    assert search.best_l_ > 1 and search.best_n_ == 3
    assert "log|R|" not in search.stop_reason_


def test_the_papers_literal_rule_a_is_still_there_and_fires_on_small_outputs():
    u, y = data(scale=0.01)
    search = CVASearch(lmax=8, nmax=6, logdet_stop=0.0).fit(u, y)
    assert search.best_l_ == 1 and "log|R| < 0 at l=1" in search.stop_reason_
    assert search.best_n_ < 3  # at l = 1 the order is bounded by q = 2


def test_rule_b_compares_the_criterion_per_window_across_l():
    u, y = data(seed=1, scale=1e3)
    search = CVASearch(lmax=8, nmax=6).fit(u, y)
    per = [r["per_window"] for r in search.path_]
    for row in search.path_:
        assert row["per_window"] == pytest.approx(
            (row["aic"]) / row["n_windows"], rel=1e-9, abs=1e-9
        )
    if "stopped decreasing" in search.stop_reason_:
        assert per[-1] >= per[-2] and search.best_l_ == search.path_[-2]["l"]
    assert all(a > b for a, b in zip(per[:-2], per[1:-1], strict=False))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 50),
    exponents=st.lists(st.floats(-6.0, 6.0), min_size=2, max_size=2),
    criterion=st.sampled_from(["aic", "bic"]),
)
def test_scaling_the_outputs_does_not_change_the_chosen_l_and_n(seed, exponents, criterion):
    # several episodes: N_w falls by 2 per episode and per l, so a criterion compared in
    # total (not per window) would shift with the units by that change times log_scale
    system = random_system(3, 2, 2, seed, eigenvalues=[0.85, 0.5, -0.4])
    u, y = simulate_system(system, 900, seed + 1, state_noise=0.2, output_noise=0.2)
    episodes = np.repeat(np.arange(6), 150)
    scales = 10.0 ** np.asarray(exponents)
    one = CVASearch(lmax=5, nmax=5, criterion=criterion).fit(u, y, episodes)
    other = CVASearch(lmax=5, nmax=5, criterion=criterion).fit(u, y * scales, episodes)
    assert (other.best_l_, other.best_n_) == (one.best_l_, one.best_n_)
    assert other.stop_reason_ == one.stop_reason_


# ---------------------------------------------------------------- a stable A


def test_an_unstable_fitted_a_is_reflected_inside_the_unit_circle():
    u, y = unstable_data()
    off = CVA(l=3, n=2, stabilise="off").fit(u, y)
    on = CVA(l=3, n=2).fit(u, y)
    before, after = off.eigenvalues(), on.eigenvalues()
    assert np.max(np.abs(before)) > 1.0 > np.max(np.abs(after))
    # the stable eigenvalue stays, the unstable one moves to min(1/|lambda|, 0.999)
    inside = before[np.abs(before) < 1]
    assert np.allclose(np.sort(np.abs(after))[: inside.size], np.sort(np.abs(inside)))
    big = np.max(np.abs(before))
    assert np.max(np.abs(after)) == pytest.approx(min(1 / big, 0.999), rel=1e-9)
    info = on.info_
    assert info["stabilised"] is True and info["stabilise"] == "reflect"
    assert info["spectral_radius_fitted"] == pytest.approx(big)
    assert info["spectral_radius"] == pytest.approx(np.max(np.abs(after)))
    assert info["state_residual_increase"] >= 0.0
    assert off.info_["stabilised"] is False
    # the output equation does not contain A: one-step predictions are the same
    np.testing.assert_allclose(on.predict(u, y)[3:], off.predict(u, y)[3:])
    np.testing.assert_array_equal(on.C_, off.C_)
    np.testing.assert_array_equal(on.D_, off.D_)
    # the free run stays bounded
    uu = np.tile(u, (10, 1))
    free = on.simulate(uu, np.tile(y, (10, 1)))
    assert np.isfinite(free[3:]).all() and np.abs(free[3:]).max() < 1e3 * np.abs(y).max()


def test_stable_models_are_left_as_fitted():
    u, y = data(seed=2)
    on = CVASearch(lmax=5, nmax=5).fit(u, y)
    off = CVASearch(lmax=5, nmax=5, stabilise="off").fit(u, y)
    assert on.best_.info_["stabilised"] is False and on.best_.info_["spectral_radius"] < 1
    np.testing.assert_array_equal(on.best_.A_, off.best_.A_)
    np.testing.assert_array_equal(on.best_.B_, off.best_.B_)


def test_the_search_stabilises_its_chosen_model_and_the_file_records_it(tmp_path):
    u, y = unstable_data(seed=3)
    search = CVASearch(lmax=4, nmax=4).fit(u, y)
    assert search.best_.info_["stabilised"] is True
    assert np.max(np.abs(search.best_.eigenvalues())) < 1
    path = search.best_.save(tmp_path / "m.json")
    doc = json.loads(path.read_text())
    assert doc["stabilised"] is True and doc["spectral_radius_fitted"] > 1 > doc["spectral_radius"]
    back = load_model(path)
    np.testing.assert_allclose(back.A_, search.best_.A_)
    assert back.info_["stabilised"] is True
    # a file without the fields (written before them) still reads
    for key in ("stabilise", "stabilised", "spectral_radius_fitted", "spectral_radius"):
        doc.pop(key)
    doc.pop("state_residual_increase")
    doc.pop("digest")  # nor a digest (vslearn writes one since)
    (tmp_path / "old.json").write_text(json.dumps(doc))
    old = load_model(tmp_path / "old.json")
    np.testing.assert_allclose(old.predict(u, y)[8:], search.predict(u, y)[8:])


def test_stabilise_rejects_an_unknown_method():
    from vslearn.errors import VslearnError

    with pytest.raises(VslearnError, match="--stabilise"):
        CVASearch(stabilise="clip")
    with pytest.raises(ValueError, match="stabilise"):
        CVA(l=2, stabilise="clip").fit(*data())


# ---------------------------------------------------------------- the CLI


def _csv(path, u, y):
    names = [f"u{j + 1}" for j in range(u.shape[1])] + [f"y{j + 1}" for j in range(y.shape[1])]
    rows = (",".join(repr(float(v)) for v in row) for row in np.c_[u, y])
    path.write_text(",".join(names) + "\n" + "\n".join(rows))
    return path


def test_cli_stabilises_by_default_and_stabilise_off_keeps_the_fitted_a(cli, tmp_path):
    u, y = unstable_data(seed=3)
    csv = _csv(tmp_path / "d.csv", u, y)
    common = ("identify", csv, "--inputs", "u1", "--outputs", "y1", "--lmax", "4", "--nmax", "4")
    code, _, stderr = cli(*common, "--out", tmp_path / "on")
    assert code == 0, stderr
    on = json.loads((tmp_path / "on" / "model.json").read_text())
    assert on["stabilised"] is True and on["spectral_radius"] < 1 < on["spectral_radius_fitted"]
    code, _, stderr = cli(*common, "--stabilise", "off", "--out", tmp_path / "off")
    assert code == 0, stderr
    off = json.loads((tmp_path / "off" / "model.json").read_text())
    assert off["stabilised"] is False and off["stabilise"] == "off"
    assert np.max(np.abs(np.linalg.eigvals(np.array(off["A"])))) > 1
    assert (on["l"], on["n"]) == (off["l"], off["n"])
    code, _, stderr = cli(*common, "--stabilise", "clip", "--out", tmp_path / "bad")
    assert code == 2 and "--stabilise" in stderr


def test_cli_logdet_stop_0_is_the_papers_rule(cli, tmp_path):
    u, y = data(scale=0.01)
    csv = _csv(tmp_path / "d.csv", u, y)
    common = ("identify", csv, "--inputs", "u1,u2", "--outputs", "y1,y2", "--lmax", "6")
    code, _, stderr = cli(*common, "--out", tmp_path / "new", "--nmax", "6")
    assert code == 0, stderr
    new = json.loads((tmp_path / "new" / "model.json").read_text())
    code, _, stderr = cli(*common, "--out", tmp_path / "paper", "--nmax", "6", "--logdet-stop", "0")
    assert code == 0, stderr
    paper = json.loads((tmp_path / "paper" / "model.json").read_text())
    assert paper["l"] == 1 and "log|R| < 0" in paper["stop_reason"]
    assert new["l"] > 1 and new["n"] == 3
