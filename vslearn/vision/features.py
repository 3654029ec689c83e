"""The paper's Fig. 6 image features from one frame: ball circle, goal quadrilateral, robot box.

Conventions (the same as the logged ``/ROBOT/camera/features`` geometry): image pixels,
x right, y down, the centre of pixel (i, j) at (i, j). ``area`` is the visible pixel count.

* ball: ``cx, cy`` the centroid of the visible part, ``r`` the radius of the whole ball:
  sqrt(area/pi) when the ball is fully in view; when the image border or a nearer robot cuts
  it, a least-squares circle through the free boundary pixels only (``border = "visible"``
  in a profile keeps sqrt(area/pi)).
* goal: ``cx, cy`` the pixel centroid; ``x1, y1 .. x4, y4`` the corners of the visible
  quadrilateral, clockwise from top-left: the extreme points of the goal pixels' convex hull
  grown by half a pixel (pixel centres lie inside the true outline), see :func:`goal_corners`.
* robot: ``cx, cy`` the pixel centroid; ``h, w`` the height and width of the bounding box.
* a profile's custom target (``[marker]``...): the ball's features (``area, cx, cy, r``), from
  the roundest big blob, not restricted to the ``[field]``.

A target with no component of at least ``min_area`` pixels is not visible: NaN features.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from vslearn.logs.tables import (
    BALL_FEATURES,
    CUSTOM_TARGET_KEYS,
    GOAL_FEATURES,
    ROBOT_FEATURES,
    TARGET_FEATURES,
)
from vslearn.vision.colors import ColorProfile, load_color_profile
from vslearn.vision.segment import Blob, Segmenter, field_region, find_blob

#: The 20 feature columns in table order; :meth:`FeatureExtractor.vector` fills them.
VECTOR_COLUMNS = BALL_FEATURES + GOAL_FEATURES + ROBOT_FEATURES
_SLICES = {
    "ball": slice(0, len(BALL_FEATURES)),
    "goal": slice(len(BALL_FEATURES), len(BALL_FEATURES) + len(GOAL_FEATURES)),
    "robot": slice(len(BALL_FEATURES) + len(GOAL_FEATURES), len(VECTOR_COLUMNS)),
}
#: Boundary pixel centres lie this far inside a circle's outline (measured on rendered balls
#: of radius 3..20 px: 0.32..0.48; see docs/extract.md).
BOUNDARY_OFFSET = 0.45
MERGE_FRACTION = 0.1  # goal/robot parts >= 10% of the main part belong to it (occlusion splits)


# --------------------------------------------------------------------------- ball
def fit_circle(points: np.ndarray, iterations: int = 8) -> tuple[float, float, float] | None:
    """Least-squares circle through (N, 2) points; None if degenerate.

    The algebraic (Kasa) fit starts Gauss-Newton steps on the geometric distances: Kasa
    alone shrinks the radius on the short, pixel-stepped arcs of a ball cut by the border.
    """
    if len(points) < 5:
        return None
    x = points[:, 0].astype(np.float64)
    y = points[:, 1].astype(np.float64)
    design = np.column_stack([x, y, np.ones_like(x)])
    sol, _, rank, _ = np.linalg.lstsq(design, -(x * x + y * y), rcond=None)
    if rank < 3:
        return None
    cx, cy = -sol[0] / 2.0, -sol[1] / 2.0
    r2 = cx * cx + cy * cy - sol[2]
    if not np.isfinite(r2) or r2 <= 0:
        return None
    r = math.sqrt(r2)
    for _ in range(iterations):
        dx, dy = x - cx, y - cy
        dist = np.hypot(dx, dy)
        if (dist < 1e-9).any():
            break
        jac = np.column_stack([-dx / dist, -dy / dist, -np.ones_like(dist)])
        step, _, rank, _ = np.linalg.lstsq(jac, -(dist - r), rcond=None)
        if rank < 3 or not np.isfinite(step).all():
            break
        cx, cy, r = cx + step[0], cy + step[1], r + step[2]
        if abs(step).max() < 1e-6:
            break
    if not (np.isfinite(r) and r > 0):
        return None
    return float(cx), float(cy), float(r)


def _contour_points(blob: Blob, approx: int = cv2.CHAIN_APPROX_NONE) -> np.ndarray:
    """Boundary pixel centres of the blob (N, 2) in image coordinates."""
    contours, _ = cv2.findContours(blob.mask(), cv2.RETR_EXTERNAL, approx)
    pts = np.concatenate([c.reshape(-1, 2) for c in contours], axis=0)
    return pts + np.array([blob.x0, blob.y0])


def ball_features(
    blob: Blob,
    width: int,
    height: int,
    occluder: np.ndarray | None = None,
    fit_radius: bool = True,
) -> tuple[float, float, float, float]:
    """(area, cx, cy, r) of the ball: the visible part's area and centroid, the whole ball's radius.

    When part of the ball is cut off (by the image border, or by ``occluder``, the mask of a
    nearer robot) the radius comes from a circle through the free boundary pixels only.
    """
    area = float(blob.area)
    r_area = math.sqrt(area / math.pi)
    if not fit_radius:
        return area, blob.cx, blob.cy, r_area
    cut_by_border = blob.touches_border(width, height)
    occluded = False
    if occluder is not None:
        y0, y1 = max(blob.y0 - 1, 0), min(blob.y1 + 2, height)
        x0, x1 = max(blob.x0 - 1, 0), min(blob.x1 + 2, width)
        near = occluder[y0:y1, x0:x1]
        occluded = bool(cv2.countNonZero(near))
    if not cut_by_border and not occluded:
        return area, blob.cx, blob.cy, r_area
    pts = _contour_points(blob)
    free = (pts[:, 0] > 0) & (pts[:, 0] < width - 1) & (pts[:, 1] > 0) & (pts[:, 1] < height - 1)
    if occluded:
        grown = cv2.dilate(occluder[y0:y1, x0:x1], np.ones((3, 3), np.uint8))
        inside = np.clip(pts - (x0, y0), 0, (grown.shape[1] - 1, grown.shape[0] - 1))
        free &= grown[inside[:, 1], inside[:, 0]] == 0
    fit = fit_circle(pts[free])
    if fit is not None:
        r = fit[2] + BOUNDARY_OFFSET
        # A believable fit covers the visible area and does not explode on a short straight arc.
        if r_area * 0.9 <= r <= 2.0 * max(width, height):
            return area, blob.cx, blob.cy, r
    return area, blob.cx, blob.cy, r_area


# --------------------------------------------------------------------------- goal
def grow_polygon(poly: np.ndarray, margin: float) -> np.ndarray:
    """Move every edge of a convex polygon outwards by ``margin`` and intersect neighbours.

    Works for either orientation; a vertex between (nearly) parallel edges is moved along
    their common normal instead.
    """
    pts = poly.tolist()
    n = len(pts)
    area2 = sum(pts[i][0] * pts[(i + 1) % n][1] - pts[(i + 1) % n][0] * pts[i][1] for i in range(n))
    sign = 1.0 if area2 > 0 else -1.0  # outward normal side depends on the orientation
    lines = []
    for i in range(n):
        (px, py), (qx, qy) = pts[i], pts[(i + 1) % n]
        dx, dy = qx - px, qy - py
        length = math.hypot(dx, dy) or 1.0
        nx, ny = sign * dy / length, -sign * dx / length
        lines.append((px + margin * nx, py + margin * ny, dx, dy, nx, ny))
    out = []
    for i in range(n):
        p1x, p1y, d1x, d1y, n1x, n1y = lines[i - 1]
        p2x, p2y, d2x, d2y, n2x, n2y = lines[i]
        det = -d1x * d2y + d1y * d2x
        if abs(det) < 1e-6 * (math.hypot(d1x, d1y) * math.hypot(d2x, d2y) + 1e-12):
            out.append((pts[i][0] + margin * n2x, pts[i][1] + margin * n2y))
            continue
        t = (-(p2x - p1x) * d2y + (p2y - p1y) * d2x) / det
        x, y = p1x + t * d1x, p1y + t * d1y
        if math.hypot(x - pts[i][0], y - pts[i][1]) > 4.0 * margin + 2.0:  # a needle tip
            x, y = pts[i][0] + margin * n2x, pts[i][1] + margin * n2y
        out.append((x, y))
    return np.array(out, dtype=np.float64)


def goal_corners(blob: Blob) -> np.ndarray:
    """(4, 2) corners of the goal quadrilateral, clockwise from top-left.

    The convex hull of the goal's pixel centres, grown by half a pixel (its edges lie half a
    pixel inside the drawn outline), and its extreme points as in the world's geometry:
    top-left min(x + y), top-right max(x - y), bottom-right max(x + y), bottom-left min(x - y).
    """
    points = _contour_points(blob, cv2.CHAIN_APPROX_SIMPLE).astype(np.int32)
    hull = cv2.convexHull(points, clockwise=False).reshape(-1, 2).astype(np.float64)
    if len(hull) >= 3:
        hull = grow_polygon(hull, 0.5)
    else:  # a dot or a line: grow its box
        lo, hi = hull.min(axis=0) - 0.5, hull.max(axis=0) + 0.5
        hull = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    s, d = hull[:, 0] + hull[:, 1], hull[:, 0] - hull[:, 1]
    return hull[[int(s.argmin()), int(d.argmax()), int(s.argmax()), int(d.argmin())]]


def goal_features(blob: Blob) -> list[float]:
    corners = goal_corners(blob)
    return [float(blob.area), blob.cx, blob.cy, *[float(v) for v in corners.reshape(-1)]]


# --------------------------------------------------------------------------- robot
def robot_features(blob: Blob) -> tuple[float, float, float, float, float]:
    """(area, cx, cy, h, w) of the other robot's box."""
    return float(blob.area), blob.cx, blob.cy, float(blob.height), float(blob.width)


# --------------------------------------------------------------------------- per frame
class FeatureExtractor:
    """Fig. 6 features of frames seen by one observer with one colour profile.

    >>> fx = FeatureExtractor(load_color_profile("sim"), observer="shooter")   # doctest: +SKIP
    >>> fx(rgb)["ball"]                                                    # doctest: +SKIP
    {'visible': True, 'area': 50.0, 'cx': 80.0, 'cy': 60.0, 'r': 3.99}
    """

    def __init__(self, profile: ColorProfile | str | None = None, observer: str = "camera"):
        self.profile = profile if isinstance(profile, ColorProfile) else load_color_profile(profile)
        self.observer = observer
        self.segmenter = Segmenter(self.profile)
        self.ranges = {
            "ball": self.profile.ranges.get("ball"),
            "goal": self.profile.ranges.get("goal"),
            "robot": self.profile.robot_range(observer),
        }
        self.field = self.profile.ranges.get("field")
        self.targets = tuple(getattr(self.profile, "targets", ()))

    def vector(self, rgb: np.ndarray) -> np.ndarray:
        """The 20 feature columns (:data:`VECTOR_COLUMNS`), NaN for targets not visible; then,
        for each custom target of the profile, its ``area, cx, cy, r`` (4 more columns each)."""
        out = np.full(len(VECTOR_COLUMNS) + len(CUSTOM_TARGET_KEYS) * len(self.targets), np.nan)
        height, width = rgb.shape[:2]
        hsv = self.segmenter.hsv(rgb)
        robot_rng = self.ranges["robot"]
        robot_mask = self.segmenter.mask(hsv, robot_rng) if robot_rng is not None else None
        for k, target in enumerate(self.targets):
            rng = self.profile.ranges[target]
            blob = find_blob(
                self.segmenter.mask(hsv, rng),
                rng.min_area,
                prefer_round=True,
                min_roundness=rng.min_roundness,
            )
            if blob is not None:
                first = len(VECTOR_COLUMNS) + k * len(CUSTOM_TARGET_KEYS)
                out[first : first + len(CUSTOM_TARGET_KEYS)] = ball_features(
                    blob, width, height, robot_mask, fit_radius=rng.border == "fit"
                )
        rng = self.ranges["ball"]
        blob = self._ball_blob(hsv, rng) if rng is not None else None
        if blob is not None:
            out[_SLICES["ball"]] = ball_features(
                blob, width, height, robot_mask, fit_radius=rng.border == "fit"
            )
        rng = self.ranges["goal"]
        if rng is not None:
            blob = find_blob(self.segmenter.mask(hsv, rng), rng.min_area, MERGE_FRACTION)
            if blob is not None:
                out[_SLICES["goal"]] = goal_features(blob)
        if robot_mask is not None:
            blob = find_blob(robot_mask, robot_rng.min_area, MERGE_FRACTION)
            if blob is not None:
                out[_SLICES["robot"]] = robot_features(blob)
        return out

    def _ball_blob(self, hsv: np.ndarray, rng) -> Blob | None:
        """The ball: the roundest big blob; with a ``[field]`` in the profile, one lying on the field."""
        region, margin = None, 0.0
        if self.field is not None:
            region = field_region(self.segmenter.mask(hsv, self.field))
            if region is None:  # no field in view, so no ball on it
                return None
            margin = float(self.field.margin)
        return find_blob(
            self.segmenter.mask(hsv, rng),
            rng.min_area,
            prefer_round=True,
            region=region,
            region_margin=margin,
            min_roundness=rng.min_roundness,
        )

    def __call__(self, rgb: np.ndarray) -> dict[str, dict]:
        """The features in the JSON form of vslearn.feature_rows (``/ROBOT/camera/features``)."""
        return vector_to_features(self.vector(rgb), self.targets)


def vector_to_features(vec: np.ndarray, targets: tuple[str, ...] = ()) -> dict[str, dict]:
    """A feature vector (with the custom ``targets``' columns after the 20) -> the JSON form."""
    groups = [
        (target, [c[len(target) + 1 :] for c in cols], vec[_SLICES[target]])
        for target, cols in TARGET_FEATURES.items()
    ]
    n = len(CUSTOM_TARGET_KEYS)
    for k, target in enumerate(targets):
        first = len(VECTOR_COLUMNS) + k * n
        groups.append((target, list(CUSTOM_TARGET_KEYS), vec[first : first + n]))
    out: dict[str, dict] = {}
    for target, keys, values in groups:
        if np.isnan(values[0]):
            out[target] = {"visible": False}
        else:
            out[target] = {
                "visible": True,
                **{k: float(v) for k, v in zip(keys, values, strict=True)},
            }
    return out


def extract_features(
    rgb: np.ndarray, profile: ColorProfile | str | None = None, observer: str = "camera"
) -> dict[str, dict]:
    """One-off convenience: the JSON-form features of one frame (use FeatureExtractor in loops)."""
    return FeatureExtractor(profile, observer)(rgb)
