"""Colour profiles: shipped TOML files, user files, validation, and the HSV masks they make."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vslearn.errors import BadInput, VslearnError
from vslearn.vision.colors import CONTRACT_RGB, HsvRange, list_profiles
from vslearn.vision.colors import load_color_profile as load_profile
from vslearn.vision.segment import target_mask, to_hsv

TARGETS = ("ball", "goal", "shooter", "passer")


def _hsv_of(rgb):
    return to_hsv(np.array([[rgb]], dtype=np.uint8))


def test_shipped_profiles_include_sim_real_and_msl():
    names = list_profiles()
    assert {"sim", "real", "msl"} <= set(names)
    for name in names:
        assert load_profile(name).name == name
    assert load_profile(None).name == "sim"


@pytest.mark.parametrize("name", ["sim", "real"])
def test_each_contract_colour_is_in_its_own_range_only(name):
    profile = load_profile(name)
    for target in TARGETS:
        hsv = _hsv_of(CONTRACT_RGB[target])
        for other in TARGETS:
            inside = bool(target_mask(hsv, profile.ranges[other])[0, 0])
            assert inside == (other == target), (target, other)
    for background in ("field", "wall"):
        hsv = _hsv_of(CONTRACT_RGB[background])
        assert not any(target_mask(hsv, profile.ranges[t])[0, 0] for t in TARGETS), background


def test_the_other_robot_is_named_by_the_observer():
    profile = load_profile("sim")
    assert profile.robot_range("shooter") == profile.ranges["passer"]
    assert profile.robot_range("passer") == profile.ranges["shooter"]
    assert profile.robot_range("camera") is None  # sim has no generic [robot] table


def test_user_toml_profile(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(
        'description = "red ball"\n[ball]\nhsv_min = [170, 80, 60]\nhsv_max = [8, 255, 255]\nmin_area = 4\n'
        "[robot]\nhsv_min = [0, 0, 0]\nhsv_max = [179, 255, 40]\n[cleaning]\nmedian = 3\nopen = 3\n"
    )
    profile = load_profile(str(path))
    assert profile.name == "mine" and profile.median == 3 and profile.open == 3
    ball = profile.ranges["ball"]
    assert ball.wraps and ball.min_area == 4
    assert (
        ball.contains(175, 200, 200)
        and ball.contains(3, 200, 200)
        and not ball.contains(20, 200, 200)
    )
    assert profile.robot_range("shooter") == profile.ranges["robot"]  # no [passer]: generic robot


@pytest.mark.parametrize(
    "text, problem",
    [
        ("[ball]\nhsv_min = [0, 0, 0]\nhsv_max = [10, 255, 255]\ncolour = 3\n", "unknown key"),
        ("[Ball]\nhsv_min = [0, 0, 0]\nhsv_max = [10, 255, 255]\n", "is not a target name"),
        ("[ball]\nhsv_min = [0, 0, 0]\n", "needs hsv_max"),
        ("[ball]\nhsv_min = [0, 0, 0]\nhsv_max = [200, 255, 255]\n", "out of range"),
        ("[ball]\nhsv_min = [0, 0]\nhsv_max = [10, 255, 255]\n", "three integers"),
        ("[ball]\nhsv_min = [0, 200, 0]\nhsv_max = [10, 100, 255]\n", "must not exceed"),
        (
            "[cleaning]\nmedian = 4\n[ball]\nhsv_min = [0, 0, 0]\nhsv_max = [10, 255, 255]\n",
            "odd kernel",
        ),
        ('name = "x"\n', "no target tables"),
        ("[ball\n", "not valid TOML"),
    ],
)
def test_bad_profiles_name_the_file_and_the_problem(tmp_path, text, problem):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(BadInput) as info:
        load_profile(path)
    assert str(path) in str(info.value) and problem in str(info.value)


def test_unknown_profile_name_and_missing_file(tmp_path):
    with pytest.raises(VslearnError, match="unknown colour profile 'nope'.*sim"):
        load_profile("nope")
    with pytest.raises(BadInput, match="no such colour profile file"):
        load_profile(tmp_path / "missing.toml")


@settings(max_examples=60, deadline=None)
@given(
    lo=st.tuples(st.integers(0, 179), st.integers(0, 255), st.integers(0, 255)),
    hi=st.tuples(st.integers(0, 179), st.integers(0, 255), st.integers(0, 255)),
    seed=st.integers(0, 2**31),
)
def test_mask_agrees_with_scalar_membership(lo, hi, seed):
    """The vectorised OpenCV mask (two boxes for wrapping hues) equals the scalar definition."""
    lo_s, hi_s = (
        (lo[0], min(lo[1], hi[1]), min(lo[2], hi[2])),
        (hi[0], max(lo[1], hi[1]), max(lo[2], hi[2])),
    )
    rng = HsvRange(lo_s, hi_s)
    gen = np.random.default_rng(seed)
    hsv = np.stack(
        [gen.integers(0, 180, (6, 7)), gen.integers(0, 256, (6, 7)), gen.integers(0, 256, (6, 7))],
        axis=2,
    ).astype(np.uint8)
    mask = target_mask(hsv, rng)
    expected = np.array([[rng.contains(*map(int, hsv[i, j])) for j in range(7)] for i in range(6)])
    np.testing.assert_array_equal(mask > 0, expected)


def test_cleaning_median_removes_salt_noise():
    profile = load_profile("real")
    img = np.full((30, 40, 3), CONTRACT_RGB["field"], dtype=np.uint8)
    img[10, 10] = CONTRACT_RGB["ball"]  # a lone orange pixel is noise, not a ball
    hsv = to_hsv(img, profile.median)
    assert cv2.countNonZero(target_mask(hsv, profile.ranges["ball"])) == 0
