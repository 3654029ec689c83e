"""The camera's fast paths give the very bits of the numpy and OpenCV code they replace.

The world's features are logged and learned from: a speed-up must not move a float. Each
test here compares a fast path with the straightforward code it stands for (numpy on
arrays, cv2.moments, OpenCV's clipping), on random inputs, bit for bit (repr of the floats).
"""

import cv2
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from vslearn.world import SoccerWorld
from vslearn.world.camera import _BOX_EDGES, NEAR, Camera, _clip_near, _moments

coords = st.floats(-400, 400, allow_nan=False, width=32)
depths = st.floats(-1.0, 1.0, allow_nan=False)


def _bits(values) -> list[str]:
    return [repr(float(v)) for v in np.asarray(values, dtype=np.float64).ravel()]


@settings(max_examples=120, deadline=None)
@given(points=st.lists(st.tuples(coords, coords), min_size=1, max_size=40), hull=st.booleans())
def test_contour_moments_are_opencvs(points, hull):
    poly = np.array(points, dtype=np.float32)
    if hull:
        poly = cv2.convexHull(poly)
    m = cv2.moments(poly)
    assert _bits(_moments(poly)) == _bits((abs(m["m00"]), m["m10"], m["m01"]))


def test_contour_moments_of_clipped_polygons_are_opencvs():
    """The polygons the world gives them: convex hulls clipped by the image rectangle."""
    cam = SoccerWorld("sim", seed=0).cameras["shooter"]
    rng = np.random.default_rng(0)
    for _ in range(1000):
        pts = rng.normal(80, rng.choice([2.0, 40.0, 200.0]), size=(int(rng.integers(3, 9)), 2))
        _, poly = cam.clip(cv2.convexHull(pts.astype(np.float32)))
        if poly is not None:
            m = cv2.moments(poly)
            assert _bits(_moments(poly)) == _bits((abs(m["m00"]), m["m10"], m["m01"]))


def _clip_near_numpy(pc):
    """Sutherland-Hodgman to z >= NEAR on numpy rows (the code _clip_near replaced)."""
    out = []
    for i in range(len(pc)):
        a, b = pc[i], pc[(i + 1) % len(pc)]
        if a[2] >= NEAR:
            out.append(a)
        if (a[2] >= NEAR) != (b[2] >= NEAR):
            out.append(a + (NEAR - a[2]) / (b[2] - a[2]) * (b - a))
    return np.array(out) if len(out) >= 3 else None


@settings(max_examples=120, deadline=None)
@given(
    xy=st.lists(st.tuples(coords, coords), min_size=4, max_size=4),
    z=st.lists(depths, min_size=4, max_size=4),
)
def test_near_plane_clip_is_numpys(xy, z):
    pc = np.array([[x, y, d] for (x, y), d in zip(xy, z, strict=True)])
    got, want = _clip_near(pc), _clip_near_numpy(pc)
    assert (got is None) == (want is None)
    if got is not None:
        assert _bits(got) == _bits(want)


def _box_numpy(cam, pc, uv):
    """Camera.box on arrays (the code it replaced)."""
    z = pc[:, 2]
    if z.min() >= NEAR:
        return cv2.convexHull(uv.astype(np.float32))
    if z.max() < NEAR:
        return None
    a, b = pc[_BOX_EDGES[:, 0]], pc[_BOX_EDGES[:, 1]]
    za, zb = a[:, 2] - NEAR, b[:, 2] - NEAR
    cross = za * zb < 0
    t = (za[cross] / (za[cross] - zb[cross]))[:, None]
    pc = np.concatenate([pc[z >= NEAR], a[cross] + t * (b[cross] - a[cross])])
    return cv2.convexHull(cam.project(pc).astype(np.float32))


def test_box_silhouette_through_the_near_plane_is_numpys():
    cam = SoccerWorld("sim", seed=0).cameras["shooter"]
    rng = np.random.default_rng(1)
    crossing = 0
    for _ in range(800):
        centre = rng.normal(0, 0.3, size=3) + [0, 0, rng.uniform(-0.2, 0.4)]
        pc = centre + rng.normal(0, 0.15, size=(8, 3))
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = cam.project(pc)
        got, want = cam.box(pc, uv), _box_numpy(cam, pc, uv)
        assert (got is None) == (want is None)
        if got is not None:
            assert _bits(got) == _bits(want)
            crossing += pc[:, 2].min() < NEAR
    assert crossing > 40  # the clipping path was taken


def test_ball_circle_skipped_outside_the_image_would_have_clipped_to_nothing():
    """Camera.ball gives no polygon for a circle wholly outside the image: the intersection
    it skips is empty, and inside the margin the polygon is still made."""
    cam: Camera = SoccerWorld("sim", seed=0).cameras["shooter"]
    unit = np.stack(
        [np.cos(np.arange(32) * 2 * np.pi / 32), np.sin(np.arange(32) * 2 * np.pi / 32)], 1
    )
    rng = np.random.default_rng(2)
    skipped = kept = 0
    for _ in range(1000):
        pc = np.array([rng.normal(0, 1.5), rng.normal(0, 1.0), rng.uniform(0.2, 3.0)])
        ball = cam.ball(pc, cam.project(pc[None])[0], 0.11, drawn=False)
        if ball is None:
            continue
        full = (unit * ball[1] + cam.project(pc[None])[0]).astype(np.float32)
        if ball[0] is None:
            skipped += 1
            assert cam.clip(full) == (0.0, None)
        else:
            kept += 1
            assert _bits(ball[0]) == _bits(full)
    assert skipped > 30 and kept > 30
