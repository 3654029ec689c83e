"""The camera: features from the geometry, visibility, clipping, occlusion, and the images."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vslearn.world import SoccerWorld
from vslearn.world.render import COLOURS

W, H = 160, 120


def _world(images=False):
    w = SoccerWorld("sim", seed=0, images=images)
    w.reset("pass")
    return w


def _look(w, shooter, passer, ball):
    w.field.robots["shooter"].place(*shooter)
    w.field.robots["passer"].place(*passer)
    w.field.place_ball(*ball)
    obs, _ = w._observe()
    return obs


def test_ball_straight_ahead_is_centred_and_shrinks_with_distance():
    w = _world()
    radii = []
    for d in (0.6, 1.0, 1.6):
        f = _look(w, (0.0, 0.0, 0.0), (-1.5, 1.2, 0.0), (d, 0.0, 0.0, 0.0))["shooter"].features[
            "ball"
        ]
        assert f["visible"]
        assert f["cx"] == pytest.approx((W - 1) / 2, abs=0.05)
        radii.append(f["r"])
        assert f["area"] == pytest.approx(math.pi * f["r"] ** 2, rel=0.02)
    assert radii[0] > radii[1] > radii[2]


def test_objects_behind_the_camera_are_missing_not_zero():
    w = _world()
    # the shooter looks away (-x) from the goal, the ball and the passer, all behind it
    f = _look(w, (0.5, 0.0, math.pi), (1.2, 0.3, 0.0), (1.0, -0.2, 0.0, 0.0))["shooter"].features
    for target in ("ball", "goal", "robot"):
        assert f[target] == {"visible": False}
    # turned around, it sees all three
    f = _look(w, (0.5, 0.0, 0.0), (1.4, 0.5, 0.0), (1.0, -0.2, 0.0, 0.0))["shooter"].features
    assert all(f[t]["visible"] for t in ("ball", "goal", "robot"))


def test_ball_at_the_image_border_is_clipped():
    w = _world()
    full = _look(w, (0.0, 0.0, 0.0), (-1.5, 1.2, 0.0), (0.8, 0.0, 0.0, 0.0))["shooter"].features[
        "ball"
    ]
    # turn right step by step: the ball slides out over the left border, its area shrinks
    areas = []
    for theta in np.linspace(-0.6, -0.9, 31):
        ball = _look(w, (0.0, 0.0, theta), (-1.5, 1.2, 0.0), (0.8, 0.0, 0.0, 0.0))[
            "shooter"
        ].features["ball"]
        if ball["visible"]:
            assert ball["cx"] >= -0.5 and ball["r"] == pytest.approx(full["r"], rel=0.01)
        areas.append(ball.get("area", 0.0))
    assert areas[0] == pytest.approx(full["area"], rel=0.01) and areas[-1] == 0.0
    assert all(a >= b - 1e-3 * full["area"] for a, b in zip(areas, areas[1:], strict=False))
    assert any(0.3 * full["area"] < a < 0.7 * full["area"] for a in areas)


def test_ball_hidden_behind_the_other_robot():
    w = _world()
    f = _look(w, (-0.5, 0.0, 0.0), (0.3, 0.0, 0.0), (0.8, 0.0, 0.0, 0.0))["shooter"].features
    assert f["robot"]["visible"] and not f["ball"]["visible"]


def test_goal_corners_are_clockwise_from_top_left():
    w = _world()
    g = _look(w, (0.0, 0.0, 0.0), (-1.5, 1.2, 0.0), (-1.0, -1.0, 0.0, 0.0))["shooter"].features[
        "goal"
    ]
    assert g["visible"]
    assert g["x1"] < g["x2"] and g["x4"] < g["x3"]
    assert g["y1"] < g["y4"] and g["y2"] < g["y3"]
    assert g["x1"] < g["cx"] < g["x2"]


@settings(max_examples=60, deadline=None)
@given(
    x=st.floats(-1.7, 1.7),
    y=st.floats(-1.2, 1.2),
    theta=st.floats(-math.pi, math.pi),
    bx=st.floats(-1.9, 1.9),
    by=st.floats(-1.4, 1.4),
)
def test_visible_features_lie_in_the_image(x, y, theta, bx, by):
    w = _world()
    obs = _look(w, (x, y, theta), (-x, -y, theta + 1.0), (bx, by, 0.0, 0.0))
    for o in obs.values():
        for entry in o.features.values():
            if not entry["visible"]:
                assert entry == {"visible": False}
                continue
            assert entry["area"] >= 1.0
            assert -0.5 <= entry["cx"] <= W - 0.5 and -0.5 <= entry["cy"] <= H - 0.5
            values = [v for k, v in entry.items() if k != "visible"]
            assert all(np.isfinite(values))


def _mask(image, colour):
    return np.abs(image.astype(int) - np.array(colour)).sum(axis=-1) < 60


def test_rendered_images_agree_with_the_features_to_a_pixel():
    w = SoccerWorld("sim", seed=4, images=True)
    rng = np.random.default_rng(0)
    errors, agree = [], []
    for _ in range(3):
        obs = w.reset("pass_shoot")
        for _ in range(25):
            for role, o in obs.items():
                other = "passer" if role == "shooter" else "shooter"
                for target, colour in (
                    ("ball", COLOURS["ball"]),
                    ("goal", COLOURS["goal"]),
                    ("robot", COLOURS[other]),
                ):
                    m = _mask(o.image, colour)
                    f = o.features[target]
                    agree.append(bool(m.sum() > 0) == f["visible"])
                    if f["visible"] and m.sum() > 0:
                        ys, xs = np.nonzero(m)
                        errors.append(math.hypot(xs.mean() - f["cx"], ys.mean() - f["cy"]))
            step = w.step({r: int(rng.integers(7)) for r in obs})
            obs = step.observations
            if step.done:
                break
    assert np.mean(agree) > 0.98
    assert len(errors) > 20 and np.median(errors) < 0.5


def test_real_profile_images_are_noisy_and_frames_drop():
    w = SoccerWorld("real", seed=5, images=True)
    obs = w.reset("pass")
    img = obs["shooter"].image
    assert img.shape == (H, W, 3) and img.dtype == np.uint8
    field = _mask(img, COLOURS["field"])
    assert img.reshape(-1, 3).std(axis=0).sum() > 0
    assert field.mean() < 0.99
    dropped = 0
    for _ in range(80):
        step = w.step({})
        for o in step.observations.values():
            if o.dropped:
                dropped += 1
                assert not o.image.any()
                assert all(not e["visible"] for e in o.features.values())
        if step.done:
            w.reset("pass")
    assert dropped > 0


def test_images_do_not_change_the_episode():
    """Rendering has its own random stream: the same seed gives the same features with or
    without images (so --no-images logs match the features of image logs)."""
    runs = []
    for images in (False, True):
        w = SoccerWorld("real", seed=11, images=images)
        rng = np.random.default_rng(1)
        obs = w.reset("pass_shoot")
        trace = [obs["shooter"].features]
        for _ in range(20):
            step = w.step({"shooter": int(rng.integers(7)), "passer": int(rng.integers(7))})
            trace.append(step.observations["passer"].features)
            trace.append(step.truth)
        runs.append(trace)
    assert runs[0] == runs[1]


@settings(max_examples=80, deadline=None)
@given(points=st.lists(st.tuples(st.floats(0, 60), st.floats(0, 60)), min_size=3, max_size=12))
def test_inset_polygon_lies_inside_and_is_smaller(points):
    import cv2

    from vslearn.world.render import inset

    hull = cv2.convexHull(np.array(points, dtype=np.float32))
    area = cv2.contourArea(hull)
    shrunk = inset(hull)
    if shrunk is None:
        return
    assert cv2.contourArea(shrunk.astype(np.float32)) <= area + 1e-3
    for x, y in shrunk:
        assert cv2.pointPolygonTest(hull, (float(x), float(y)), True) >= -1e-3
