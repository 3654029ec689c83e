"""The ``vslearn.cva/1`` model file of DESIGN.md: everything needed to predict with numpy alone."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vslearn.errors import BadInput
from vslearn.logs.artifacts import read_versioned_json, write_json_atomic

FORMAT = "vslearn.cva/1"
FAMILY = "vslearn.cva"

_MATRICES = ("A", "B", "C", "D")


def model_to_dict(model, observer: str | None = None, target: str | None = None) -> dict:
    """The contract fields first, then extras (criterion values, R, canonical correlations)."""
    model._check()
    info = dict(getattr(model, "info_", {}))
    l = model.state_projection_.shape[1] // (model.m_ + model.q_)  # noqa: E741
    return {
        "format": FORMAT,
        "observer": observer if observer is not None else info.get("observer"),
        "target": target if target is not None else info.get("target"),
        "inputs": list(model.inputs_),
        "outputs": list(model.outputs_),
        "l": int(l),
        "k": int(model.k_),
        "n": int(model.n_),
        "log_det_R": float(model.log_det_R_),
        "aic": float(model.aic_),
        "n_samples": int(model.n_samples_),
        "n_windows": int(model.n_windows_),
        "input_mean": model.input_mean_,
        "input_scale": model.input_scale_,
        "output_mean": model.output_mean_,
        "output_scale": model.output_scale_,
        "past_mean": model.past_mean_,
        "state_projection": model.state_projection_,
        "A": model.A_,
        "B": model.B_,
        "C": model.C_,
        "D": model.D_,
        "search": [
            {
                "l": int(r["l"]),
                "n": int(r["n"]),
                "log_det_R": float(r["log_det_R"]),
                "aic": float(r["aic"]),
                "bic": float(r.get("bic", np.nan)),
            }
            for r in model.search_
        ],
        # extras (allowed by the contract: extend only by adding)
        "bic": float(model.bic_),
        "criterion": info.get("criterion", getattr(model, "criterion", "aic")),
        "n_windows_dropped": int(model.n_windows_dropped_),
        "future_inputs": model.future_inputs_,
        "R": model.R_,
        "canonical_correlations": model.canonical_correlations_,
        **{k: v for k, v in info.items() if k not in ("observer", "target", "criterion")},
    }


def save_model(
    model, path: str | Path, observer: str | None = None, target: str | None = None
) -> Path:
    return write_json_atomic(path, model_to_dict(model, observer, target))


def _matrix(data: dict, key: str, shape: tuple[int, ...], path) -> np.ndarray:
    try:
        value = np.array(data[key], dtype=np.float64)
    except KeyError:
        raise BadInput(path, f"model file has no {key!r}") from None
    except (TypeError, ValueError):
        raise BadInput(path, f"{key!r} is not a numeric array") from None
    if value.size == 0:
        value = value.reshape(shape)
    if value.shape != shape:
        raise BadInput(path, f"{key!r} has shape {value.shape}, expected {shape}")
    if not np.isfinite(value).all():
        raise BadInput(path, f"{key!r} holds non-finite values")
    return value


def model_from_dict(data: dict, path: str | Path = "<model>"):
    """Rebuild a fitted :class:`~vslearn.sysid.cva.CVA` from a model dict (checks every shape)."""
    from vslearn.sysid.cva import CVA

    try:
        inputs, outputs = list(data["inputs"]), list(data["outputs"])
        l, k, n = int(data["l"]), int(data["k"]), int(data["n"])  # noqa: E741
    except (KeyError, TypeError, ValueError) as exc:
        raise BadInput(path, f"model file lacks or mistypes a required field ({exc})") from None
    m, q = len(inputs), len(outputs)
    model = CVA(l=l, k=k, n=n)
    model.k_, model.n_ = k, n
    model.inputs_, model.outputs_ = inputs, outputs
    model.input_mean_ = _matrix(data, "input_mean", (m,), path)
    model.input_scale_ = _matrix(data, "input_scale", (m,), path)
    model.output_mean_ = _matrix(data, "output_mean", (q,), path)
    model.output_scale_ = _matrix(data, "output_scale", (q,), path)
    model.past_mean_ = _matrix(data, "past_mean", (l * (m + q),), path)
    model.state_projection_ = _matrix(data, "state_projection", (n, l * (m + q)), path)
    shapes = {"A": (n, n), "B": (n, m), "C": (q, n), "D": (q, m)}
    model.A_, model.B_, model.C_, model.D_ = (
        _matrix(data, key, shapes[key], path) for key in _MATRICES
    )
    if np.any(model.input_scale_ <= 0) or np.any(model.output_scale_ <= 0):
        raise BadInput(path, "input_scale/output_scale must be positive")
    model.R_ = (
        np.array(data["R"], dtype=np.float64)
        if data.get("R") is not None
        else np.full((q, q), np.nan)
    )
    model.log_det_R_ = float(data.get("log_det_R") if data.get("log_det_R") is not None else np.nan)
    model.aic_ = float(data.get("aic") if data.get("aic") is not None else np.nan)
    model.bic_ = float(data.get("bic") if data.get("bic") is not None else np.nan)
    model.n_samples_ = int(data.get("n_samples", 0))
    model.n_windows_ = int(data.get("n_windows", 0))
    model.n_windows_dropped_ = int(data.get("n_windows_dropped", 0))
    model.future_inputs_ = data.get("future_inputs", "remove")
    model.canonical_correlations_ = np.array(
        [] if data.get("canonical_correlations") is None else data["canonical_correlations"],
        dtype=np.float64,
    )
    model.search_ = list(data.get("search", []))
    model.info_ = {"observer": data.get("observer"), "target": data.get("target")}
    if data.get("criterion"):
        model.info_["criterion"] = data["criterion"]
    return model


def load_model(path: str | Path):
    """Read a ``vslearn.cva/1`` file (BadInput on anything else)."""
    return model_from_dict(read_versioned_json(path, FAMILY, (1,)), path)
