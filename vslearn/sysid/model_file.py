"""The ``vslearn.cva/1`` model file of DESIGN.md: everything needed to predict with numpy alone.

The one reader of model files: :func:`load_model` (one file) and :func:`load_models` (a
folder) give fitted :class:`~vslearn.sysid.cva.CVA` objects; the document's fields are
:meth:`CVA.to_dict <vslearn.sysid.cva.CVA.to_dict>` and :meth:`CVA.from_dict
<vslearn.sysid.cva.CVA.from_dict>`. This module imports :mod:`vslearn.sysid.cva`, never the
other way round.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from vslearn.errors import BadInput
from vslearn.logs.artifacts import read_json, read_versioned_json, to_json_text
from vslearn.sysid.cva import CRITERIA, CVA, FORMAT, FUTURE_INPUTS, STABILISE

FAMILY = FORMAT.partition("/")[0]
#: the format versions this vslearn reads (a later one gets its reader here)
VERSIONS = (1,)

__all__ = [
    "FAMILY",
    "FORMAT",
    "VERSIONS",
    "check_model_document",
    "is_model_file",
    "load_model",
    "load_models",
    "model_from_dict",
    "model_paths",
    "model_to_dict",
    "save_model",
]


def model_to_dict(model: CVA, observer: str | None = None, target: str | None = None) -> dict:
    """The model file's document of a fitted model (:meth:`CVA.to_dict`)."""
    return model.to_dict(observer=observer, target=target)


def save_model(
    model: CVA, path: str | Path, observer: str | None = None, target: str | None = None
) -> Path:
    return model.save(path, observer=observer, target=target)


def model_from_dict(data: dict, path: str | Path = "<model>") -> CVA:
    """Rebuild a fitted :class:`~vslearn.sysid.cva.CVA` from a model dict, checked by
    :func:`check_model_document` first, in its file form (numpy arrays and scalars as the
    JSON that :meth:`CVA.to_dict` would be written as)."""
    check_model_document(json.loads(to_json_text(data)) if isinstance(data, dict) else data, path)
    return CVA.from_dict(data, path)


def load_model(path: str | Path) -> CVA:
    """Read a ``vslearn.cva/1`` file (BadInput on anything else, :func:`check_model_document`):
    a fitted CVA with ``path_`` (the file) and ``raw_`` (its document as read)."""
    path = Path(path)
    model = model_from_dict(read_versioned_json(path, FAMILY, VERSIONS), path)
    model.path_ = str(path)
    return model


_KINDS = {"number": "a number", "bool": "true or false", "str": "a string", "record": "a record"}


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _shape_of(value: Any, path, key: str, nulls: bool) -> tuple[int, ...]:
    """The shape of a JSON array of numbers (nested lists, rectangular); ``nulls``: null
    stands for NaN. Anything else (a string, a bool, a ragged list) is BadInput."""
    if not isinstance(value, list):
        if _is_number(value) or (nulls and value is None):
            if isinstance(value, float) and not math.isfinite(value):
                raise BadInput(path, f"{key!r} holds non-finite values")
            return ()
        raise BadInput(path, f"{key!r} holds {type(value).__name__} {value!r}, not a number")
    shapes = {_shape_of(v, path, key, nulls) for v in value}
    if len(shapes) > 1:
        raise BadInput(path, f"{key!r} is a ragged array")
    return (len(value), *(shapes.pop() if shapes else ()))


def _check_array(data: dict, key: str, shape: tuple[int, ...], path, nulls=False) -> None:
    if key not in data:
        raise BadInput(path, f"model file has no {key!r}")
    found = _shape_of(data[key], path, key, nulls)
    empty = math.prod(shape) == 0 and found == (0,)
    if found != shape and not empty:
        raise BadInput(path, f"{key!r} has shape {found}, expected {shape}")


def _check_int(data: dict, key: str, path, low: int, high: int | None = None, need=True) -> int:
    if key not in data and not need:
        return low
    value = data.get(key)
    if not _is_int(value):
        raise BadInput(path, f"{key!r} must be an integer, not {value!r}")
    if value < low or (high is not None and value > high):
        bound = f">= {low}" if high is None else f"in {low}..{high}"
        raise BadInput(path, f"{key!r} = {value} is out of range (must be {bound})")
    return value


def _check_names(data: dict, key: str, path) -> list[str]:
    value = data.get(key)
    if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
        raise BadInput(path, f"{key!r} must be a list of column names, not {value!r}")
    if len(set(value)) != len(value):
        raise BadInput(path, f"{key!r} names a column twice")
    return value


def _check_optional(data: dict, key: str, path, kind: str, choices=()) -> None:
    """An optional field (absent or null allowed): a ``number``, a ``bool``, a ``str`` (one
    of ``choices`` when given) or a ``record`` (a JSON object)."""
    if data.get(key) is None:
        return
    value = data[key]
    ok = {
        "number": _is_number(value),
        "bool": isinstance(value, bool),
        "str": isinstance(value, str) and (not choices or value in choices),
        "record": isinstance(value, dict),
    }[kind]
    if not ok:
        want = f"one of {', '.join(choices)}" if choices else _KINDS[kind]
        raise BadInput(path, f"{key!r} must be {want}, not {value!r}")


def check_model_document(data: dict, path: str | Path = "<model>") -> None:
    """Every field of a ``vslearn.cva/1`` document: l, k, n integers in range (1 <= n <=
    l(m+q), the dimension of the past), column names, every matrix's shape agreeing with
    them and finite, positive scales, and the typed extras (docs/formats.md, *Model file*).
    BadInput naming ``path`` on the first problem, so no reader meets a half-valid model."""
    if not isinstance(data, dict):
        raise BadInput(path, "a model file holds a JSON object")
    inputs = _check_names(data, "inputs", path)
    outputs = _check_names(data, "outputs", path)
    if not outputs:
        raise BadInput(path, "'outputs' is empty: a model predicts at least one column")
    m, q = len(inputs), len(outputs)
    lag = _check_int(data, "l", path, 1)
    _check_int(data, "k", path, 1)
    past = lag * (m + q)
    _check_int(data, "n", path, 1, past)
    n = data["n"]
    for key, shape in (
        ("input_mean", (m,)),
        ("input_scale", (m,)),
        ("output_mean", (q,)),
        ("output_scale", (q,)),
        ("past_mean", (past,)),
        ("state_projection", (n, past)),
        ("A", (n, n)),
        ("B", (n, m)),
        ("C", (q, n)),
        ("D", (q, m)),
    ):
        _check_array(data, key, shape, path)
    for key in ("input_scale", "output_scale"):
        if any(v <= 0 for v in data[key]):
            raise BadInput(path, f"{key!r} must be positive")
    if data.get("R") is not None:
        _check_array(data, "R", (q, q), path, nulls=True)
    if data.get("canonical_correlations") is not None:
        _shape_of(data["canonical_correlations"], path, "canonical_correlations", True)
        if not isinstance(data["canonical_correlations"], list):
            raise BadInput(path, "'canonical_correlations' must be a list")
    for key in ("n_samples", "n_windows", "n_windows_dropped"):
        _check_int(data, key, path, 0, need=False)
    for key in ("log_det_R", "aic", "bic", "spectral_radius_fitted", "spectral_radius"):
        _check_optional(data, key, path, "number")
    _check_optional(data, "state_residual_increase", path, "number")
    _check_optional(data, "stabilised", path, "bool")
    _check_optional(data, "stabilise", path, "str", STABILISE)
    _check_optional(data, "criterion", path, "str", CRITERIA)
    _check_optional(data, "future_inputs", path, "str", FUTURE_INPUTS)
    _check_optional(data, "observer", path, "str")
    _check_optional(data, "target", path, "str")
    _check_optional(data, "basis", path, "record")
    _check_optional(data, "stop_reason", path, "str")
    dropped = data.get("dropped_columns")
    if dropped is not None and not (
        isinstance(dropped, list) and all(isinstance(c, str) for c in dropped)
    ):
        raise BadInput(path, f"'dropped_columns' must be a list of column names, not {dropped!r}")
    _check_search(data.get("search", []), path)


def _check_search(search: Any, path) -> None:
    """``search``: one record per (l, n) tried."""
    if not isinstance(search, list) or not all(isinstance(r, dict) for r in search):
        raise BadInput(path, f"'search' must be a list of records, not {search!r}")
    for i, record in enumerate(search):
        where = f"search[{i}]"
        for key in ("l", "n"):
            if not _is_int(record.get(key)):
                raise BadInput(path, f"{where}.{key} must be an integer, not {record.get(key)!r}")
        for key in ("log_det_R", "aic", "bic"):
            if record.get(key) is not None and not _is_number(record[key]):
                raise BadInput(path, f"{where}.{key} must be a number, not {record[key]!r}")


def is_model_file(path: str | Path) -> bool:
    """Whether a JSON file is a document of the model family (any version). A file that is
    not readable JSON is BadInput: a damaged model is refused, never passed over as a file
    of another kind."""
    data = read_json(path)
    return isinstance(data, dict) and str(data.get("format", "")).startswith(FAMILY + "/")


def model_paths(folder: str | Path) -> list[Path]:
    """The model files of a folder, sorted by name (other JSON documents are passed over)."""
    return [p for p in sorted(Path(folder).glob("*.json")) if is_model_file(p)]


def load_models(folder: str | Path) -> list[CVA]:
    """Every model file of a folder (:func:`model_paths`), read by :func:`load_model`."""
    return [load_model(p) for p in model_paths(folder)]
