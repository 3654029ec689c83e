"""The vslearn.cva/1 model file: round trip, and clear errors on anything else."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vslearn.errors import BadInput
from vslearn.sysid import CVA, load_model
from vslearn.sysid.synthetic import random_system, simulate_system


@pytest.fixture
def fitted():
    system = random_system(2, 2, 3, 0, eigenvalues=[0.8, -0.4])
    u, y = simulate_system(system, 1000, 1, state_noise=0.1, output_noise=0.1)
    return CVA(l=2, n=2).fit(u, y, input_names=["u_v", "u_phi"], output_names=["a", "b", "c"]), u, y


def test_round_trip_keeps_predictions_and_fields(fitted, tmp_path):
    model, u, y = fitted
    path = model.save(tmp_path / "shooter_ball.json", observer="shooter", target="ball")
    loaded = load_model(path)
    np.testing.assert_allclose(loaded.predict(u, y)[2:], model.predict(u, y)[2:], rtol=1e-12)
    np.testing.assert_allclose(loaded.simulate(u, y)[2:], model.simulate(u, y)[2:], rtol=1e-10)
    raw = json.loads(path.read_text())
    assert (raw["observer"], raw["target"], raw["inputs"], raw["outputs"]) == (
        "shooter",
        "ball",
        ["u_v", "u_phi"],
        ["a", "b", "c"],
    )
    assert raw["n_windows"] == 1000 - 4 + 1 and raw["search"][0].keys() >= {
        "l",
        "n",
        "log_det_R",
        "aic",
    }
    assert not list(tmp_path.glob("*.part"))


def test_wrong_format_or_shapes_are_bad_input(fitted, tmp_path):
    model, _, _ = fitted
    raw = model.to_dict()
    (tmp_path / "policy.json").write_text(json.dumps({"format": "vslearn.policy/1"}))
    with pytest.raises(BadInput, match="expected vslearn.cva"):
        load_model(tmp_path / "policy.json")
    bad = dict(raw, A=[[1.0]])
    (tmp_path / "bad.json").write_text(
        json.dumps(json.loads(json.dumps(bad, default=lambda a: a.tolist())))
    )
    with pytest.raises(BadInput, match="'A' has shape"):
        load_model(tmp_path / "bad.json")
    (tmp_path / "v2.json").write_text(json.dumps({"format": "vslearn.cva/2"}))
    with pytest.raises(BadInput, match="not supported"):
        load_model(tmp_path / "v2.json")
    with pytest.raises(BadInput, match="no such file"):
        load_model(tmp_path / "missing.json")


def test_unfitted_model_cannot_predict():
    from vslearn.errors import VslearnError

    with pytest.raises(VslearnError, match="not fitted"):
        CVA(l=2).predict(np.zeros((10, 1)), np.zeros((10, 1)))
