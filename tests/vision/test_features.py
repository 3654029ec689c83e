"""Fig. 6 features from rendered frames: ball circle, goal quadrilateral, robot box, visibility."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.helpers.drawing import fill, inset  # noqa: F401
from vslearn.vision.colors import CONTRACT_RGB
from vslearn.vision.colors import load_color_profile as load_profile
from vslearn.vision.features import (
    VECTOR_COLUMNS,
    FeatureExtractor,
    extract_features,
    fit_circle,
    grow_polygon,
)

W, H = 160, 120
RECT = np.array([[-0.5, -0.5], [W - 0.5, -0.5], [W - 0.5, H - 0.5], [-0.5, H - 0.5]], np.float32)


def circle(cx, cy, r, n=64):
    a = np.arange(n) * 2 * np.pi / n
    return np.stack([cx + r * np.cos(a), cy + r * np.sin(a)], axis=1)


def visible_moments(poly):
    """Area and centroid of a convex polygon clipped to the image (the analytic truth)."""
    area, inter = cv2.intersectConvexConvex(np.asarray(poly, np.float32), RECT)
    m = cv2.moments(inter)
    return abs(m["m00"]), m["m10"] / m["m00"], m["m01"] / m["m00"]


def frame(ball=None, goal=None, robot=None, robot_colour="passer"):
    img = np.full((H, W, 3), CONTRACT_RGB["field"], np.uint8)
    if goal is not None:
        fill(img, goal, CONTRACT_RGB["goal"])
    if robot is not None:
        fill(img, robot, CONTRACT_RGB[robot_colour])
    if ball is not None:
        fill(img, circle(*ball), CONTRACT_RGB["ball"])
    return img


def test_empty_frame_has_nothing_visible_and_nan_features():
    fx = FeatureExtractor("sim", "shooter")
    feats = fx(frame())
    assert feats == {
        "ball": {"visible": False},
        "goal": {"visible": False},
        "robot": {"visible": False},
    }
    vec = fx.vector(np.zeros((H, W, 3), np.uint8))  # a dropped (black) frame
    assert vec.shape == (len(VECTOR_COLUMNS),) and np.isnan(vec).all()


@settings(max_examples=40, deadline=None, derandomize=True)
@given(
    cx=st.floats(20, 140),
    cy=st.floats(20, 100),
    r=st.floats(2.0, 12.0),
)
def test_ball_in_view_centre_radius_area(cx, cy, r):
    feats = extract_features(frame(ball=(cx, cy, r)), "sim", "shooter")["ball"]
    area, tx, ty = visible_moments(circle(cx, cy, r))
    assert feats["visible"]
    assert math.hypot(feats["cx"] - tx, feats["cy"] - ty) < 0.5  # (the renderer's quantisation)
    assert abs(feats["r"] - r) < (0.4 if r >= 3 else 0.7)  # pixel quantisation of tiny balls
    assert abs(feats["area"] - area) <= 0.5 * 2 * math.pi * r + 2  # quantisation along the outline


@pytest.mark.parametrize("cx, cy", [(-3.0, 60.0), (162.0, 50.0), (80.0, 123.0), (70.0, -2.0)])
def test_ball_cut_by_the_border_keeps_its_radius_and_visible_centroid(cx, cy):
    r = 8.0
    feats = extract_features(frame(ball=(cx, cy, r)), "sim", "shooter")["ball"]
    area, tx, ty = visible_moments(circle(cx, cy, r))
    assert feats["visible"]
    assert math.hypot(feats["cx"] - tx, feats["cy"] - ty) < 0.5
    assert abs(feats["area"] - area) / area < 0.08
    # the whole ball's radius from a short pixel-stepped arc: ~1 px, against 3-4 px for sqrt(area/pi)
    assert abs(feats["r"] - r) < 1.4
    assert math.sqrt(area / math.pi) < r - 2.5


def test_ball_partly_hidden_by_the_robot_keeps_its_radius():
    robot = np.array([[60.2, 40.3], [96.1, 40.3], [96.1, 80.4], [60.2, 80.4]])
    img = frame(robot=robot)
    fill(img, circle(95.0, 60.0, 9.0), CONTRACT_RGB["ball"])
    fill(img, robot, CONTRACT_RGB["passer"])  # the robot is nearer: drawn over the ball
    feats = extract_features(img, "sim", "shooter")
    assert feats["ball"]["visible"] and feats["robot"]["visible"]
    assert abs(feats["ball"]["r"] - 9.0) < 0.8
    assert feats["ball"]["area"] < math.pi * 81 * 0.8


@settings(max_examples=30, deadline=None, derandomize=True)
@given(
    x=st.floats(10, 90),
    y=st.floats(5, 60),
    w=st.floats(12, 60),
    h=st.floats(6, 40),
    skew=st.floats(-4, 4),
    lean=st.floats(-3, 3),
)
def test_goal_quadrilateral_corners_clockwise_from_top_left(x, y, w, h, skew, lean):
    """Any placement: area and centre are exactly those of the goal's pixels, and within the
    renderer's quantisation (an outline may gain or lose a pixel row) of the drawn polygon."""
    quad = np.array([[x, y], [x + w, y + skew], [x + w + lean, y + h + skew], [x + lean, y + h]])
    img = frame(goal=quad)
    feats = extract_features(img, "sim", "shooter")["goal"]
    assert feats["visible"]
    ys, xs = np.nonzero((img == CONTRACT_RGB["goal"]).all(axis=2))
    assert feats["area"] == len(xs)
    assert abs(feats["cx"] - xs.mean()) < 1e-9 and abs(feats["cy"] - ys.mean()) < 1e-9
    area, tx, ty = visible_moments(quad)
    corners = np.array([[feats[f"x{i}"], feats[f"y{i}"]] for i in range(1, 5)])
    assert np.hypot(*(corners - quad).T).max() < 1.6
    assert math.hypot(feats["cx"] - tx, feats["cy"] - ty) < 1.0
    perimeter = np.hypot(*(np.roll(quad, -1, axis=0) - quad).T).sum()
    assert abs(feats["area"] - area) <= 0.65 * perimeter + 2  # a side may gain ~1.25 pixel rows
    # clockwise on screen (y down): positive shoelace sum
    shoelace = sum(
        corners[i, 0] * corners[(i + 1) % 4, 1] - corners[(i + 1) % 4, 0] * corners[i, 1]
        for i in range(4)
    )
    assert shoelace > 0


def test_goal_accuracy_over_random_sub_pixel_placements():
    """Typical accuracy (what the accuracy benchmark measures on world logs), fixed seed."""
    gen = np.random.default_rng(7)
    centre, corner, area_rel = [], [], []
    for _ in range(60):
        x, y = gen.uniform(10, 80), gen.uniform(5, 50)
        w, h, skew, lean = (
            gen.uniform(15, 60),
            gen.uniform(8, 40),
            gen.uniform(-4, 4),
            gen.uniform(-3, 3),
        )
        quad = np.array(
            [[x, y], [x + w, y + skew], [x + w + lean, y + h + skew], [x + lean, y + h]]
        )
        f = extract_features(frame(goal=quad), "sim", "shooter")["goal"]
        a, tx, ty = visible_moments(quad)
        centre.append(math.hypot(f["cx"] - tx, f["cy"] - ty))
        area_rel.append(abs(f["area"] - a) / a)
        got = np.array([[f[f"x{i}"], f[f"y{i}"]] for i in range(1, 5)])
        corner.extend(np.hypot(*(got - quad).T))
    assert np.median(centre) < 0.2 and np.median(corner) < 0.6 and np.median(area_rel) < 0.04


def test_goal_cut_by_the_border_is_the_visible_part():
    quad = np.array([[100.3, 20.2], [200.0, 20.2], [200.0, 49.7], [100.3, 49.7]])
    feats = extract_features(frame(goal=quad), "sim", "shooter")["goal"]
    assert feats["visible"]
    assert abs(feats["x2"] - (W - 0.5)) < 0.6 and abs(feats["x1"] - 100.3) < 0.6
    area, tx, ty = visible_moments(quad)
    assert abs(feats["area"] - area) / area < 0.03 and abs(feats["cx"] - tx) < 0.3


@pytest.mark.parametrize(
    "observer, colour, seen",
    [
        ("shooter", "passer", True),
        ("shooter", "shooter", False),
        ("passer", "shooter", True),
        ("passer", "passer", False),
    ],
)
def test_robot_box_is_the_other_robots_colour(observer, colour, seen):
    box = np.array([[30.2, 50.7], [52.6, 50.7], [52.6, 70.1], [30.2, 70.1]])
    feats = extract_features(frame(robot=box, robot_colour=colour), "sim", observer)["robot"]
    assert feats["visible"] is seen
    if seen:
        area, tx, ty = visible_moments(box)
        assert abs(feats["w"] - 22.4) <= 1.0 and abs(feats["h"] - 19.4) <= 1.0
        assert math.hypot(feats["cx"] - tx, feats["cy"] - ty) < 0.3
        assert abs(feats["area"] - area) / area < 0.06


def test_all_three_targets_together_in_table_order():
    fx = FeatureExtractor(load_profile("sim"), "passer")
    img = frame(
        ball=(120, 90, 5),
        goal=np.array([[20, 10], [70, 10], [70, 40], [20, 40]], float),
        robot=np.array([[90, 30], [110, 30], [110, 50], [90, 50]], float),
        robot_colour="shooter",
    )
    vec = fx.vector(img)
    assert not np.isnan(vec).any()
    named = dict(zip(VECTOR_COLUMNS, vec, strict=True))
    assert abs(named["ball_cx"] - 120) < 0.3 and abs(named["goal_cx"] - 45) < 0.3
    assert abs(named["robot_cy"] - 40) < 0.3


def test_small_specks_below_min_area_are_not_targets(tmp_path):
    path = tmp_path / "strict.toml"
    path.write_text("[ball]\nhsv_min = [0, 120, 60]\nhsv_max = [26, 255, 255]\nmin_area = 30\n")
    img = frame(ball=(50, 50, 2.0))
    assert not extract_features(img, str(path))["ball"]["visible"]
    assert extract_features(img, "sim")["ball"]["visible"]


def test_frames_must_be_rgb_uint8():
    with pytest.raises(ValueError, match="RGB"):
        FeatureExtractor("sim").vector(np.zeros((H, W), np.uint8))


@settings(max_examples=50, deadline=None)
@given(
    cx=st.floats(-50, 50),
    cy=st.floats(-50, 50),
    r=st.floats(0.5, 100),
    start=st.floats(0, 6),
    span=st.floats(0.8, 6.28),
)
def test_fit_circle_recovers_exact_arcs(cx, cy, r, start, span):
    a = start + np.linspace(0, span, 25)
    pts = np.stack([cx + r * np.cos(a), cy + r * np.sin(a)], axis=1)
    fx, fy, fr = fit_circle(pts)
    assert abs(fx - cx) < 1e-6 * max(1, r) * 100 and abs(fr - r) < 1e-6 * max(1, r) * 100


@settings(max_examples=50, deadline=None)
@given(
    x=st.floats(-10, 10),
    y=st.floats(-10, 10),
    w=st.floats(1, 50),
    h=st.floats(1, 50),
    m=st.floats(0, 2),
    reverse=st.booleans(),
)
def test_grow_polygon_moves_every_edge_out_by_the_margin(x, y, w, h, m, reverse):
    rect = np.array([[x, y], [x + w, y], [x + w, y + h], [x, y + h]])
    if reverse:
        rect = rect[::-1]
    grown = grow_polygon(rect, m)
    np.testing.assert_allclose(grown.min(axis=0), [x - m, y - m], atol=1e-9)
    np.testing.assert_allclose(grown.max(axis=0), [x + w + m, y + h + m], atol=1e-9)
