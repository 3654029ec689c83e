"""The image features of the paper's Fig. 6, in their two forms.

*JSON form* (the ``/ROBOT/camera/features`` topic)::

    {"ball":  {"visible": true, "area": .., "cx": .., "cy": .., "r": ..},
     "goal":  {"visible": true, "area": .., "cx": .., "cy": .., "x1": .., "y1": .., ..., "x4": .., "y4": ..},
     "robot": {"visible": false}}

(goal corners clockwise from top-left, image pixels; a target not visible has only
``visible: false``). *Row form*: the feature-table columns ``ball_area`` ... ``robot_w``
and ``*_visible``, NaN when not visible. This module converts between them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from vslearn.logs.tables import CUSTOM_TARGET_KEYS, TARGET_FEATURES

#: per target, the JSON keys in column order (column = f"{target}_{key}").
TARGET_KEYS: dict[str, list[str]] = {
    t: [c[len(t) + 1 :] for c in cols] for t, cols in TARGET_FEATURES.items()
}
FEATURE_DIMS = {t: len(k) for t, k in TARGET_KEYS.items()}  # ball 4, goal 11, robot 5


def _keys(targets) -> dict[str, list[str]]:
    return {**TARGET_KEYS, **{t: list(CUSTOM_TARGET_KEYS) for t in targets}}


def features_to_row(features: Mapping, targets=()) -> dict[str, float | bool]:
    """JSON form -> row form (NaN for targets that are not visible or missing); ``targets``:
    the custom targets to include besides the ball, goal and robot."""
    row: dict[str, float | bool] = {}
    for target, keys in _keys(targets).items():
        entry = features.get(target) or {}
        visible = bool(entry.get("visible", False))
        row[f"{target}_visible"] = visible
        for key in keys:
            value = entry.get(key) if visible else None
            row[f"{target}_{key}"] = float(value) if value is not None else math.nan
    return row


def row_to_features(row: Mapping, targets=()) -> dict[str, dict]:
    """Row form -> JSON form (with the custom ``targets`` too)."""
    out: dict[str, dict] = {}
    for target, keys in _keys(targets).items():
        visible = bool(row.get(f"{target}_visible", False))
        entry: dict = {"visible": visible}
        if visible:
            entry.update({key: float(row[f"{target}_{key}"]) for key in keys})
        out[target] = entry
    return out


def target_vector(features: Mapping, target: str) -> np.ndarray | None:
    """The feature vector of one target ('ball', 'goal', 'robot') from the JSON form, None if not visible."""
    entry = features.get(target) or {}
    if not entry.get("visible", False):
        return None
    keys = TARGET_KEYS.get(target, CUSTOM_TARGET_KEYS)  # a custom target: the ball's keys
    return np.array([float(entry[k]) for k in keys], dtype=np.float64)
