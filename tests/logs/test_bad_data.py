"""Bad data at the library level: image sizes read from headers and bounded before decoding,
bad frames marked or refused by the readers, feature-table values checked on read."""

from __future__ import annotations

import cv2
import numpy as np
import pyarrow as pa
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.helpers.bad_data import (
    CAMERA,
    LOG_CASES,
    TABLE_CASES,
    bad_log,
    bad_table,
    collected_log,
    extracted_table,
    jpeg_claiming,
    png_claiming,
)
from vslearn.errors import BadInput, VslearnError
from vslearn.logs.image_header import HeaderError, image_dimensions
from vslearn.logs.images import (
    MAX_PIXELS_ENV,
    compressed_to_rgb,
    max_image_pixels,
    raw_to_rgb,
    read_image_file,
)
from vslearn.logs.readers import BadFrame, open_log
from vslearn.logs.tables import read_feature_table, validate_feature_table


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    """The valid log and table, and every bad case made from them."""
    root = tmp_path_factory.mktemp("corpus")
    log = collected_log(root / "valid")
    table = extracted_table(log, root / "valid.parquet")
    logs = {case: bad_log(log, root / f"{case}.mcap", case) for case in LOG_CASES}
    tables = {case: bad_table(table, root / f"{case}.parquet", case) for case in TABLE_CASES}
    return {"log": log, "table": table, "logs": logs, "tables": tables}


# --------------------------------------------------------------------------- image headers
@pytest.mark.parametrize("ext", [".png", ".jpg", ".bmp", ".tiff", ".webp", ".ppm", ".pgm"])
@settings(
    max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(width=st.integers(1, 300), height=st.integers(1, 300), seed=st.integers(0, 9))
def test_header_size_is_the_decoded_size(ext, width, height, seed):
    rng = np.random.default_rng(seed)
    img = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
    if ext == ".pgm":
        img = img[:, :, 0]
    ok, buf = cv2.imencode(ext, img)
    assert ok
    assert image_dimensions(buf.tobytes()) == (width, height)
    assert image_dimensions(buf) == (width, height)  # a numpy buffer as a message's data


@pytest.mark.parametrize(
    "data", [b"", b"GIF89a\x01\x00", b"\x89PNG\r\n\x1a\n\x00\x00", b"\xff\xd8\xff\xe0\x00"]
)
def test_unknown_or_cut_headers_are_header_errors(data):
    with pytest.raises(HeaderError):
        image_dimensions(data)


def test_a_huge_claim_is_refused_before_decoding(monkeypatch):
    rgb = np.zeros((8, 8, 3), np.uint8)
    decoded = []
    monkeypatch.setattr(cv2, "imdecode", lambda *a: decoded.append(a))  # must not be reached
    for data in (png_claiming(rgb, 17_000, 17_000), jpeg_claiming(rgb, 16_000, 16_000)):
        with pytest.raises(BadInput, match="above the bound of 50000000"):
            compressed_to_rgb(data, "png", "cam.mcap")
    with pytest.raises(BadInput, match="above the bound"):
        raw_to_rgb(b"\0" * 12, 100_000, 100_000, "rgb8", source="cam.mcap")
    assert decoded == []


def test_the_bound_is_configurable(monkeypatch):
    rgb = np.full((10, 20, 3), 7, np.uint8)
    monkeypatch.setenv(MAX_PIXELS_ENV, "199")
    assert max_image_pixels() == 199
    with pytest.raises(BadInput, match="20x10 pixels is above the bound of 199"):
        raw_to_rgb(rgb.tobytes(), 10, 20, "rgb8", source="x")
    monkeypatch.setenv(MAX_PIXELS_ENV, "200")
    assert raw_to_rgb(rgb.tobytes(), 10, 20, "rgb8", source="x").shape == (10, 20, 3)
    for bad in ("0", "-3", "lots"):
        monkeypatch.setenv(MAX_PIXELS_ENV, bad)
        with pytest.raises(VslearnError, match=MAX_PIXELS_ENV):
            max_image_pixels()


def test_empty_and_damaged_images_are_one_line_bad_input(tmp_path):
    rgb = np.zeros((4, 4, 3), np.uint8)
    with pytest.raises(BadInput, match=r"empty image \(0x0\)"):
        raw_to_rgb(b"", 0, 0, "rgb8", source="x")
    with pytest.raises(BadInput, match=r"empty image \(0x0\)"):
        compressed_to_rgb(png_claiming(rgb, 0, 0), "png", "x")
    _, buf = cv2.imencode(".png", rgb)
    for data in (buf.tobytes()[:48], b"not an image"):
        with pytest.raises(BadInput) as info:
            compressed_to_rgb(data, "png", "x")
        assert "\n" not in str(info.value)
    with pytest.raises(BadInput, match="yuv422 image not converted: OpenCV") as info:
        raw_to_rgb(bytes(6), 1, 3, "yuv422", source="x")  # an odd width: cv2.error
    assert "\n" not in str(info.value)
    bad = tmp_path / "frame.png"
    bad.write_bytes(png_claiming(rgb, 100_000, 100_000))
    with pytest.raises(BadInput, match="above the bound") as info:
        read_image_file(bad)
    assert info.value.path == str(bad)


# --------------------------------------------------------------------------- readers
@pytest.mark.parametrize("case", [c for c in LOG_CASES if LOG_CASES[c].bad_frame])
def test_a_bad_frame_is_bad_input_naming_topic_and_time_or_marked(corpus, case):
    path = corpus["logs"][case]
    with pytest.raises(BadInput) as info:
        list(open_log(path).messages(topics=[CAMERA]))
    assert info.value.path == str(path)
    assert info.value.problem.startswith(f"{CAMERA} at t=")
    assert LOG_CASES[case].needle in info.value.problem
    frames = [m.data for m in open_log(path).messages(topics=[CAMERA], bad_frames="mark")]
    marked = [f for f in frames if isinstance(f, BadFrame)]
    good = [m.data for m in open_log(corpus["log"]).messages(topics=[CAMERA])]
    assert len(frames) == len(good) and len(marked) == 1 and frames[1] is marked[0]
    for k in (0, *range(2, len(good))):
        np.testing.assert_array_equal(frames[k], good[k])


def test_an_image_channel_that_is_not_cdr_is_refused(corpus):
    path = corpus["logs"]["non_cdr"]
    with pytest.raises(BadInput, match="in message encoding 'ros1'"):
        list(open_log(path).messages(topics=[CAMERA], bad_frames="mark"))


# --------------------------------------------------------------------------- tables
@pytest.mark.parametrize("case", list(TABLE_CASES))
def test_table_checks_name_the_file_and_the_column(corpus, case):
    column, needle = TABLE_CASES[case]
    path = corpus["tables"][case]
    with pytest.raises(BadInput) as info:
        read_feature_table(path)
    assert info.value.path == str(path)
    assert info.value.problem.startswith(f"column {column}: ") and needle in info.value.problem


def test_the_valid_table_reads_unchanged(corpus):
    import pyarrow.parquet as pq

    read, raw = read_feature_table(corpus["table"]), pq.read_table(corpus["table"])
    assert read.schema == raw.schema
    for name in raw.column_names:  # NaN features: equal as arrays, not by Table.equals
        np.testing.assert_array_equal(
            read.column(name).to_numpy(zero_copy_only=False),
            raw.column(name).to_numpy(zero_copy_only=False),
        )


_VALUES = {
    "episode": st.one_of(st.none(), st.integers(-(2**62), 2**62), st.integers(-5, 5)),
    "step": st.one_of(st.none(), st.integers(-(2**62), 2**62), st.integers(0, 50)),
    "u_v": st.one_of(st.none(), st.integers(-128, 127), st.integers(-1, 1)),
    "u_phi": st.one_of(st.none(), st.integers(-128, 127), st.integers(-1, 1)),
    "cmd_x": st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-2, 2)),
}


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data(), rows=st.integers(0, 6))
def test_a_table_is_refused_or_read_identically(corpus, data, rows):
    """Random nulls and out-of-range values: BadInput naming a broken column, or the same
    values (cast to the contract types) when every value is in the contract."""
    import json

    base = read_feature_table(corpus["table"]).slice(0, rows)
    values = {c: data.draw(st.lists(s, min_size=rows, max_size=rows)) for c, s in _VALUES.items()}
    kinds = {"episode": pa.int64(), "step": pa.int64(), "u_v": pa.int16(), "u_phi": pa.int16()}
    table = base
    for name, kind in kinds.items():
        table = table.set_column(table.column_names.index(name), name, pa.array(values[name], kind))
    table = table.append_column("cmd_x", pa.array(values["cmd_x"], pa.float64()))
    table = table.replace_schema_metadata({b"vslearn.inputs": json.dumps(["cmd_x"]).encode()})

    def fine(name, v):
        if name == "cmd_x":
            return not np.isinf(v)
        if v is None:
            return False
        return abs(v) < 2**53 if name in ("episode", "step") else -1 <= v <= 1

    broken = [n for n in _VALUES if not all(fine(n, v) for v in values[n])]
    if broken:
        with pytest.raises(BadInput) as info:
            validate_feature_table(table, "t.parquet")
        assert info.value.problem.split(":")[0] in {f"column {n}" for n in broken}
    else:
        out = validate_feature_table(table, "t.parquet")
        for name in _VALUES:
            assert out.column(name).to_pylist() == values[name]
        assert out.column("u_v").type == pa.int8() and out.column("episode").type == pa.int64()
