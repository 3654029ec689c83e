"""Feature-table contract, artifacts and the features JSON/row forms (with property tests)."""

from __future__ import annotations

import math

import numpy as np
import pyarrow as pa
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vslearn.errors import BadInput
from vslearn.feature_rows import TARGET_KEYS, features_to_row, row_to_features
from vslearn.logs.artifacts import load_npz, read_versioned_json, save_npz_atomic, write_json_atomic
from vslearn.logs.tables import (
    FEATURE_COLUMNS,
    FeatureTableWriter,
    columns_to_table,
    read_feature_table,
    target_columns,
    target_name,
)


def _columns(n=4):
    cols = {c: np.full(n, np.nan) for c in FEATURE_COLUMNS}
    cols.update(
        log=["a.mcap"] * n,
        episode=np.zeros(n, np.int64),
        step=np.arange(n),
        t=np.arange(n) * 0.1,
        observer=["shooter"] * n,
        u_v=np.ones(n, np.int8),
        u_phi=np.zeros(n, np.int8),
        ball_visible=np.zeros(n, bool),
        goal_visible=np.zeros(n, bool),
        robot_visible=np.zeros(n, bool),
        reward=np.zeros(n),
        event=[""] * n,
        done=np.zeros(n, bool),
    )
    return cols


def test_streaming_writer_round_trip_and_atomic(tmp_path):
    path = tmp_path / "f.parquet"
    with FeatureTableWriter(path) as writer:
        writer.write(_columns(3))
        assert not path.exists()
        writer.write(columns_to_table(_columns(2)))
    table = read_feature_table(path)
    assert table.num_rows == 5 and table.column_names[: len(FEATURE_COLUMNS)] == FEATURE_COLUMNS
    assert table.schema.field("u_v").type == pa.int8()


def test_streaming_writer_discards_partial_file(tmp_path):
    path = tmp_path / "f.parquet"
    with pytest.raises(RuntimeError):
        with FeatureTableWriter(path) as writer:
            writer.write(_columns(3))
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_mistyped_column_is_named(tmp_path):
    import pyarrow.parquet as pq

    table = columns_to_table(_columns(2))
    table = table.set_column(table.column_names.index("ball_cx"), "ball_cx", pa.array(["x", "y"]))
    pq.write_table(table, tmp_path / "bad.parquet")
    with pytest.raises(BadInput, match="ball_cx is string"):
        read_feature_table(tmp_path / "bad.parquet")


def test_target_names():
    assert target_name("shooter", "robot") == "passer"
    assert target_name("passer", "robot") == "shooter"
    assert target_name("passer", "ball") == "ball"
    assert target_columns("passer") == "robot" and target_columns("goal") == "goal"


def test_versioned_json(tmp_path):
    path = write_json_atomic(
        tmp_path / "m.json", {"format": "vslearn.cva/1", "A": np.eye(2), "x": float("nan")}
    )
    data = read_versioned_json(path, "vslearn.cva")
    assert data["A"] == [[1.0, 0.0], [0.0, 1.0]] and data["x"] is None
    with pytest.raises(BadInput, match="expected vslearn.policy"):
        read_versioned_json(path, "vslearn.policy")
    write_json_atomic(tmp_path / "f.json", {"format": "vslearn.cva/9"})
    with pytest.raises(BadInput, match="not supported"):
        read_versioned_json(tmp_path / "f.json", "vslearn.cva")
    (tmp_path / "g.json").write_text("{not json")
    with pytest.raises(BadInput, match="g.json: not valid JSON"):
        read_versioned_json(tmp_path / "g.json", "vslearn.cva")


def test_npz_without_pickle(tmp_path):
    save_npz_atomic(tmp_path / "q.npz", q=np.arange(6.0).reshape(2, 3))
    np.testing.assert_array_equal(load_npz(tmp_path / "q.npz")["q"], np.arange(6.0).reshape(2, 3))
    with pytest.raises(ValueError):
        save_npz_atomic(tmp_path / "o.npz", o=np.array([{"a": 1}], dtype=object))
    assert not (tmp_path / "o.npz").exists()


finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)


@st.composite
def feature_dicts(draw):
    out = {}
    for target, keys in TARGET_KEYS.items():
        if draw(st.booleans()):
            out[target] = {"visible": True, **{k: draw(finite) for k in keys}}
        else:
            out[target] = {"visible": False}
    return out


@given(feature_dicts())
@settings(max_examples=200, deadline=None)
def test_features_json_row_round_trip(features):
    row = features_to_row(features)
    assert row_to_features(row) == features
    for target, keys in TARGET_KEYS.items():
        if not features[target]["visible"]:
            assert all(math.isnan(row[f"{target}_{k}"]) for k in keys)


@given(st.dictionaries(st.sampled_from(["ball", "goal", "robot", "other"]), st.just({})))
def test_features_missing_targets_are_invisible(features):
    row = features_to_row(features)
    assert not any(row[f"{t}_visible"] for t in TARGET_KEYS)


def test_atomic_outputs_get_umask_permissions(tmp_path):
    import os
    import stat

    mask = os.umask(0)
    os.umask(mask)
    path = write_json_atomic(tmp_path / "p.json", {"format": "vslearn.cva/1"})
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~mask
