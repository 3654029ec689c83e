"""The ``vslearn.cva/1`` model file of DESIGN.md: everything needed to predict with numpy alone.

The one reader of model files: :func:`load_model` (one file) and :func:`load_models` (a
folder) give fitted :class:`~vslearn.sysid.cva.CVA` objects; the document's fields are
:meth:`CVA.to_dict <vslearn.sysid.cva.CVA.to_dict>` and :meth:`CVA.from_dict
<vslearn.sysid.cva.CVA.from_dict>`. This module imports :mod:`vslearn.sysid.cva`, never the
other way round.
"""

from __future__ import annotations

import json
from pathlib import Path

from vslearn.logs.artifacts import read_versioned_json
from vslearn.sysid.cva import CVA, FORMAT

FAMILY = FORMAT.partition("/")[0]
#: the format versions this vslearn reads (a later one gets its reader here)
VERSIONS = (1,)

__all__ = [
    "FAMILY",
    "FORMAT",
    "VERSIONS",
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
    """Rebuild a fitted :class:`~vslearn.sysid.cva.CVA` from a model dict (checks every shape)."""
    return CVA.from_dict(data, path)


def load_model(path: str | Path) -> CVA:
    """Read a ``vslearn.cva/1`` file (BadInput on anything else): a fitted CVA with
    ``path_`` (the file) and ``raw_`` (its document as read)."""
    path = Path(path)
    model = CVA.from_dict(read_versioned_json(path, FAMILY, VERSIONS), path)
    model.path_ = str(path)
    return model


def is_model_file(path: str | Path) -> bool:
    """Whether a file is a JSON document of the model family (any version)."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and str(data.get("format", "")).startswith(FAMILY + "/")


def model_paths(folder: str | Path) -> list[Path]:
    """The model files of a folder, sorted by name (other JSON files are passed over)."""
    return [p for p in sorted(Path(folder).glob("*.json")) if is_model_file(p)]


def load_models(folder: str | Path) -> list[CVA]:
    """Every model file of a folder (:func:`model_paths`), read by :func:`load_model`."""
    return [load_model(p) for p in model_paths(folder)]
