"""Custom targets in colour profiles (``[marker]``): parsing, features, extract's columns."""

from __future__ import annotations

import json
import math
import re

import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.helpers.drawing import fill
from vslearn.errors import BadInput
from vslearn.logs.tables import FEATURE_SCHEMA, TARGETS_KEY, custom_target_columns
from vslearn.vision.colors import (
    CONTRACT_RGB,
    RESERVED_NAMES,
    TARGET_TABLES,
    load_color_profile,
    parse_profile,
)
from vslearn.vision.features import FeatureExtractor

W, H = 160, 120
MARKER_RGB = (255, 255, 0)  # yellow: h 30, between the ball's 0..26 and the field's green
PROFILE = """\
name = "marked"

[ball]
hsv_min = [0, 120, 60]
hsv_max = [26, 255, 255]

[goal]
hsv_min = [101, 105, 60]
hsv_max = [130, 255, 255]

[marker]
hsv_min = [27, 120, 60]
hsv_max = [40, 255, 255]
min_area = 4
"""
RANGE = {"hsv_min": [27, 120, 60], "hsv_max": [40, 255, 255]}


def circle(cx, cy, r, n=64):
    a = np.arange(n) * 2 * np.pi / n
    return np.stack([cx + r * np.cos(a), cy + r * np.sin(a)], axis=1)


def frame(ball=None, marker=None):
    img = np.full((H, W, 3), CONTRACT_RGB["field"], np.uint8)
    if marker is not None:
        fill(img, circle(*marker), MARKER_RGB)
    if ball is not None:
        fill(img, circle(*ball), CONTRACT_RGB["ball"])
    return img


def test_a_custom_table_is_a_target_with_the_balls_options(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text(
        PROFILE
        + '\n[cone_2]\nhsv_min = [170, 100, 60]\nhsv_max = [5, 255, 255]\nborder = "visible"\n'
        "min_roundness = 0.5\n"
    )
    profile = load_color_profile(path)
    assert profile.targets == ("marker", "cone_2")
    assert profile.ranges["marker"].min_area == 4
    cone = profile.ranges["cone_2"]
    assert cone.wraps and cone.border == "visible" and cone.min_roundness == 0.5
    assert load_color_profile("sim").targets == ()  # the shipped profiles have none


@pytest.mark.parametrize(
    "text, problem",
    [
        ("[Marker]\n", "[Marker] is not a target name"),
        ('["cone-1"]\n', "[cone-1] is not a target name"),
        ("[cmd_speed]\n", "[cmd_speed] clashes with the feature table's cmd_ columns"),
        ("[u]\n", "[u] clashes with the feature table's column 'u'"),
        ("[episode]\n", "clashes with the feature table's column 'episode'"),
        ("[ball_big]\n", "clashes with the feature table's ball_ columns"),
        ("[marker]\ncolour = 3\n", "[marker] has unknown key(s) colour"),
        ("[marker]\nmargin = 3\n", "[marker] has unknown key(s) margin"),  # a [field] key
        ("[marker]\n[marker_2]\n", "[marker_2] clashes with the marker_ columns of [marker]"),
        ("marker = 3\n", "unknown key(s) marker"),
    ],
)
def test_bad_custom_tables_are_one_line_naming_the_file(tmp_path, cli, text, problem):
    body = "".join(
        line
        + ("\nhsv_min = [27, 120, 60]\nhsv_max = [40, 255, 255]" if line.startswith("[") else "")
        + "\n"
        for line in text.splitlines()
    )
    path = tmp_path / "bad.toml"
    path.write_text(body + "[ball]\nhsv_min = [0, 120, 60]\nhsv_max = [26, 255, 255]\n")
    with pytest.raises(BadInput) as info:
        load_color_profile(path)
    assert str(path) in str(info.value) and problem in str(info.value)
    folder = tmp_path / "frames"
    folder.mkdir()
    cv2.imwrite(str(folder / "a.png"), frame()[:, :, ::-1])
    code, out, err = cli("extract", folder, "--colors", path, "--out", tmp_path / "t.parquet")
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1
    assert str(path) in err and problem in err
    assert not (tmp_path / "t.parquet").exists()


def _valid_target_name(name: str) -> bool:
    """The documented rule, written independently of the parser."""
    if not re.fullmatch(r"[a-z][a-z0-9_]*", name) or name.endswith("_"):
        return False
    return name not in RESERVED_NAMES and not any(name.startswith(r + "_") for r in RESERVED_NAMES)


NAMES = st.one_of(
    st.text(alphabet="abcmu_t0-9Z", min_size=1, max_size=8),
    st.sampled_from(["marker", "cone", "cmd", "cmd_x", "u_v", "ball", "field", "robot_2", "x"]),
    st.text(min_size=1, max_size=6),
)


@settings(max_examples=150, deadline=None, derandomize=True)
@given(names=st.lists(NAMES, min_size=1, max_size=3, unique=True))
def test_profile_parser_accepts_valid_names_and_else_says_one_clear_thing(names):
    data = {"ball": {"hsv_min": [0, 120, 60], "hsv_max": [26, 255, 255]}}
    data.update({n: dict(RANGE) for n in names})
    custom = [n for n in names if n not in TARGET_TABLES]
    expected_ok = all(_valid_target_name(n) for n in custom) and not any(
        a != b and b.startswith(a + "_") for a in custom for b in custom
    )
    try:
        profile = parse_profile(data, "p", "p.toml")
    except BadInput as exc:
        message = str(exc)
        assert not expected_ok, message
        assert message.startswith("p.toml") and "\n" not in message
        assert any(f"[{n}]" in message for n in custom)  # it names the offending table
    else:
        assert expected_ok
        assert profile.targets == tuple(custom)
        assert all(n in profile.ranges for n in names)


def test_features_of_a_custom_target_are_the_balls():
    fx = FeatureExtractor(load_color_profile_text(PROFILE), "camera")
    feats = fx(frame(ball=(40, 60, 6), marker=(110.3, 50.6, 8)))
    assert feats["ball"]["visible"] and feats["marker"]["visible"]
    m = feats["marker"]
    assert m["cx"] == pytest.approx(110.3, abs=0.5) and m["cy"] == pytest.approx(50.6, abs=0.5)
    assert m["r"] == pytest.approx(8, abs=0.5) and m["area"] == pytest.approx(math.pi * 64, rel=0.1)
    assert feats["ball"]["cx"] == pytest.approx(40, abs=0.5)
    cut = fx(frame(marker=(2, 60, 8)))["marker"]  # cut by the border: the circle fit
    assert cut["r"] == pytest.approx(8, abs=1.0)
    assert fx(frame(ball=(40, 60, 6)))["marker"] == {"visible": False}
    assert fx.vector(frame()).shape == (20 + 4,)


def load_color_profile_text(text):
    import tomllib

    return parse_profile(tomllib.loads(text), "marked", "marked.toml")


#: (ball, marker) per frame: the marker leaves the view in frame 3
SCENES = [
    ((30, 60, 6), (100.0, 40.0, 7)),
    ((36, 62, 6), (104.4, 43.5, 7)),
    ((42, 64, 6), (109.8, 47.2, 7.5)),
    ((48, 66, 6), None),
    ((54, 68, 6), (121.6, 55.1, 8)),
]


def test_extract_an_image_folder_with_a_custom_target_end_to_end(tmp_path, cli):
    folder = tmp_path / "frames"
    folder.mkdir()
    for k, (ball, marker) in enumerate(SCENES):
        cv2.imwrite(str(folder / f"f_{k:03d}.png"), frame(ball, marker)[:, :, ::-1])
    profile = tmp_path / "profile.toml"
    profile.write_text(PROFILE)
    out = tmp_path / "t.parquet"
    code, stdout, err = cli("extract", folder, "--colors", profile, "--out", out)
    assert code == 0, err
    assert "marker 80.0%" in stdout
    table = pq.read_table(out)
    names = table.column_names
    assert names[: len(FEATURE_SCHEMA)] == FEATURE_SCHEMA.names  # the standard ones first
    assert names[len(FEATURE_SCHEMA) :] == custom_target_columns("marker")
    assert json.loads(table.schema.metadata[TARGETS_KEY]) == ["marker"]
    c = table.to_pydict()
    for k, (ball, marker) in enumerate(SCENES):
        assert c["ball_cx"][k] == pytest.approx(ball[0], abs=1.0)
        if marker is None:
            assert not c["marker_visible"][k] and math.isnan(c["marker_cx"][k])
            continue
        assert c["marker_visible"][k]
        assert c["marker_cx"][k] == pytest.approx(marker[0], abs=1.0)
        assert c["marker_cy"][k] == pytest.approx(marker[1], abs=1.0)
        assert c["marker_r"][k] == pytest.approx(marker[2], abs=1.0)


def test_identify_fits_a_model_of_the_custom_target(tmp_path, cli):
    folder = tmp_path / "frames"
    folder.mkdir()
    for k in range(60):
        ball = (40 + 20 * math.sin(k / 7), 60, 6)
        marker = (100 + 25 * math.sin(k / 5), 50 + 15 * math.cos(k / 9), 7)
        cv2.imwrite(str(folder / f"f_{k:03d}.png"), frame(ball, marker)[:, :, ::-1])
    profile = tmp_path / "profile.toml"
    profile.write_text(PROFILE)
    table = tmp_path / "t.parquet"
    assert cli("extract", folder, "--colors", profile, "--out", table)[0] == 0
    models = tmp_path / "models"
    code, _, err = cli(
        "identify", table, "--out", models, "--lmax", "2", "--nmax", "2", "--workers", "1"
    )
    assert code == 0, err
    model = json.loads((models / "camera_marker.json").read_text())
    assert "marker_cx" in json.dumps(model)
