"""The robot camera: a tilted pinhole, and the Fig. 6 features computed from the geometry.

Camera frame (OpenCV): x right, y down, z forward. Pixel centres sit at integer
coordinates, so the image spans [-0.5, W-0.5] x [-0.5, H-0.5]; that is also the convention
of OpenCV drawing and of pixel moments, which keeps the analytic features and the rendered
images within a fraction of a pixel of each other.

What the features are (and what ``vslearn extract`` recovers from the pixels):

- ball: the projected sphere is a circle of apparent radius r = f * R / sqrt(d^2 - R^2)
  about the projected centre (a 32-gon). ``area`` and ``cx, cy`` are the area and
  centroid of the *visible* part (clipped by the image border, minus the part hidden by
  the other robot when it is nearer); ``r`` is the apparent radius of the whole ball.
- goal: the goal mouth (post to post, ground to crossbar) is a blue rectangle in the goal
  line's vertical plane; it is clipped by the near plane, projected, clipped by the image.
  ``area``/``cx, cy`` of that polygon; corners = its extreme points: top-left min(x+y),
  top-right max(x-y), bottom-right max(x+y), bottom-left min(x-y) (clockwise from top-left).
- robot: the other robot's box silhouette (convex hull of its projected corners, after the
  near plane), clipped by the image: ``area``, centroid ``cx, cy``, bounding-box ``h``, ``w``.

Occlusion: the goal is behind everything; of the ball and the robot the nearer hides the
farther. Hidden parts are subtracted from areas and centroids (by their moments); a target
left with less than ``MIN_AREA`` px^2 is not visible.

Anything behind the camera (beyond the near plane) or outside the image is not visible:
its entry is ``{"visible": false}``, never zeros.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from vslearn.world.profiles import CameraParams

NEAR = 0.02  # m: the near plane
MIN_AREA = 1.0  # px^2: smaller visible parts count as not visible
DRAW_SHRINK = 0.375 * 4 / math.pi  # the renderer's edge inset averaged over edge directions
N_CIRCLE = 32
_UNIT_CIRCLE = np.stack(
    [
        np.cos(np.arange(N_CIRCLE) * 2 * np.pi / N_CIRCLE),
        np.sin(np.arange(N_CIRCLE) * 2 * np.pi / N_CIRCLE),
    ],
    axis=1,
)
# the 12 edges of a box whose 8 corners are indexed by bits (x, y, z)
_BOX_EDGES = np.array([(i, i | (1 << b)) for i in range(8) for b in range(3) if not i & (1 << b)])
_BOX_EDGE_PAIRS = tuple((int(i), int(j)) for i, j in _BOX_EDGES)


class Camera:
    """Intrinsics and mounting of one robot's camera; projects camera-frame points to pixels."""

    def __init__(self, params: CameraParams):
        self.params = params
        self.width, self.height = params.image_width, params.image_height
        hidden = params.hidden_params()
        self.fx, self.fy, self.cx, self.cy = hidden["fx"], hidden["fy"], hidden["cx"], hidden["cy"]
        self.focal = np.array([self.fx, self.fy])
        self.centre = np.array([self.cx, self.cy])
        tilt = math.radians(params.tilt_deg)
        self._ct, self._st = math.cos(tilt), math.sin(tilt)
        self.rect = np.array(
            [
                [-0.5, -0.5],
                [self.width - 0.5, -0.5],
                [self.width - 0.5, self.height - 0.5],
                [-0.5, self.height - 0.5],
            ],
            dtype=np.float32,
        )

    def pose(self, x: float, y: float, theta: float) -> tuple[np.ndarray, np.ndarray]:
        """Camera origin (3,) and rotation (3, 3) (rows: camera x, y, z axes in the world)."""
        origin, rot = self.pose_lists(x, y, theta)
        return np.array(origin), np.array(rot)

    def pose_lists(self, x: float, y: float, theta: float) -> tuple[list, list]:
        """:meth:`pose` as lists of floats (to stack the cameras of a world in one array)."""
        c, s = math.cos(theta), math.sin(theta)
        ct, st = self._ct, self._st
        mx = self.params.mount_x
        origin = [x + c * mx, y + s * mx, self.params.mount_height]
        rot = [[s, -c, 0.0], [-c * st, -s * st, -ct], [c * ct, s * ct, -st]]
        return origin, rot

    def project(self, pc: np.ndarray) -> np.ndarray:
        """(n, 3) camera-frame points with z > 0 -> (n, 2) float pixel coordinates."""
        return pc[:, :2] / pc[:, 2:3] * self.focal + self.centre

    # -- the three targets (pc: camera-frame points, uv: their projections, maybe invalid) --
    def ball(
        self, pc: np.ndarray, uv: np.ndarray, radius: float, drawn: bool = True
    ) -> tuple[np.ndarray, float, float, np.ndarray | None] | None:
        """The ball's image circle as a polygon (float32), its apparent radius and distance,
        and the polygon the renderer draws (None with ``drawn=False``: no image is made).

        The polygon is None when the circle lies more than a pixel outside the image, where
        clipping would leave nothing: about 40% of the frames with the ball in front of the
        camera, which then skip building it and OpenCV's intersection."""
        if pc[2] < NEAR + radius:
            return None
        d2 = float(pc @ pc)
        r = self.fx * radius / math.sqrt(max(d2 - radius * radius, 1e-12))
        u, v = uv.tolist()
        outside = (
            u + r < -1.5 or v + r < -1.5 or u - r > self.width + 0.5 or v - r > self.height + 0.5
        )
        poly = None if outside else (_UNIT_CIRCLE * r + uv).astype(np.float32)
        # what is drawn: the circle shrunk by the renderer's mean inset (see render.INSET)
        inset = _UNIT_CIRCLE * max(r - DRAW_SHRINK, 0.05) + uv if drawn else None
        return poly, r, math.sqrt(d2), inset

    def polygon(self, pc: np.ndarray, uv: np.ndarray) -> np.ndarray | None:
        """A planar convex polygon (n, 3), near-clipped and projected -> (k, 2) float32."""
        z = pc[:, 2].tolist()  # min/max of a few Python floats: faster than numpy's
        if min(z) >= NEAR:
            return uv.astype(np.float32)
        if max(z) < NEAR:
            return None
        pc = _clip_near(pc)
        return None if pc is None else self.project(pc).astype(np.float32)

    def box(self, pc: np.ndarray, uv: np.ndarray) -> np.ndarray | None:
        """The silhouette (convex hull) of a box given by its 8 corners -> (k, 1, 2) float32."""
        z = pc[:, 2].tolist()
        if min(z) >= NEAR:
            return cv2.convexHull(uv.astype(np.float32))
        if max(z) < NEAR:
            return None
        # the corners in front, then where the edges cross the near plane: the same
        # IEEE operations per coordinate as numpy's, on Python floats (faster for 8 points)
        pts = pc.tolist()
        kept = [p for p in pts if p[2] >= NEAR]
        for i, j in _BOX_EDGE_PAIRS:
            a, b = pts[i], pts[j]
            za, zb = a[2] - NEAR, b[2] - NEAR
            if za * zb < 0:
                t = za / (za - zb)
                kept.append(
                    [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), a[2] + t * (b[2] - a[2])]
                )
        return cv2.convexHull(self.project(np.array(kept)).astype(np.float32))

    def clip(self, poly: np.ndarray) -> tuple[float, np.ndarray | None]:
        """Convex polygon ∩ image: (area, polygon or None)."""
        area, inter = cv2.intersectConvexConvex(poly, self.rect)
        if inter is None or area < MIN_AREA:
            return 0.0, None
        return float(area), inter


def _clip_near(pc: np.ndarray) -> np.ndarray | None:
    """Sutherland-Hodgman clip of a convex polygon (n, 3) to z >= NEAR."""
    # on Python floats: the same IEEE operations per coordinate as numpy's, without the
    # cost of a numpy call per vertex
    pts = pc.tolist()
    out = []
    n = len(pts)
    for i in range(n):
        a, b = pts[i], pts[(i + 1) % n]
        ina, inb = a[2] >= NEAR, b[2] >= NEAR
        if ina:
            out.append(a)
        if ina != inb:
            t = (NEAR - a[2]) / (b[2] - a[2])
            out.append(
                [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), a[2] + t * (b[2] - a[2])]
            )
    return np.array(out) if len(out) >= 3 else None


_FLT_EPSILON = float(np.finfo(np.float32).eps)
_MIN, _MAX = np.minimum.reduce, np.maximum.reduce
_MOMENTS_IN_PYTHON = 12  # vertices


def _moments(poly: np.ndarray) -> tuple[float, float, float]:
    """(|m00|, m10, m01) of a float32 polygon: OpenCV's contour moments (cv2.moments,
    imgproc/src/moments.cpp) in the same double operations, in the same order, for only the
    three moments used: cv2.moments costs ~10 us a call, mostly in building its 24-entry dict,
    which a Python loop beats up to about a dozen vertices (the goal and the robot; the ball's
    32-gon stays with OpenCV). tests/world/test_camera_fast_paths.py checks the bits against
    cv2.moments."""
    if len(poly) > _MOMENTS_IN_PYTHON:
        m = cv2.moments(poly)
        return abs(m["m00"]), m["m10"], m["m01"]
    pts = poly.reshape(-1, 2).tolist()
    a00 = a10 = a01 = 0.0
    x0, y0 = pts[-1]
    for x1, y1 in pts:
        dxy = x0 * y1 - x1 * y0
        a00 += dxy
        a10 += dxy * (x0 + x1)
        a01 += dxy * (y0 + y1)
        x0, y0 = x1, y1
    if not abs(a00) > _FLT_EPSILON:
        return 0.0, 0.0, 0.0
    half, sixth = (0.5, 1 / 6) if a00 > 0 else (-0.5, -1 / 6)
    return abs(a00 * half), a10 * sixth, a01 * sixth


def _overlap(p: np.ndarray | None, q: np.ndarray | None) -> np.ndarray | None:
    if p is None or q is None:
        return None
    area, inter = cv2.intersectConvexConvex(p, q)
    return inter if inter is not None and area > 0 else None


def _minus(
    m: tuple[float, float, float], poly: np.ndarray | None, sign: float = -1.0
) -> tuple[float, float, float]:
    if poly is None:
        return m
    a, m10, m01 = _moments(poly)
    return m[0] + sign * a, m[1] + sign * m10, m[2] + sign * m01


def view_features(cam: Camera, ball, goal_poly, hull, robot_in_front: bool) -> dict[str, dict]:
    """The three targets' features from their image polygons, with border clipping and
    occlusion: the ball and the robot hide the goal behind them, and whichever of the two
    is nearer hides the other (moments of the hidden parts are subtracted)."""
    ball_vis = cam.clip(ball[0])[1] if ball is not None and ball[0] is not None else None
    goal_vis = cam.clip(goal_poly)[1] if goal_poly is not None else None
    robot_vis = cam.clip(hull)[1] if hull is not None else None
    ball_robot = _overlap(ball_vis, robot_vis)
    out: dict[str, dict] = {}
    if ball_vis is not None:
        m = _moments(ball_vis)
        if robot_in_front:
            m = _minus(m, ball_robot)
        out["ball"] = _entry(m, {"r": ball[1]})
    else:
        out["ball"] = {"visible": False}
    if goal_vis is not None:
        m = _moments(goal_vis)
        goal_ball = _overlap(goal_vis, ball_vis)
        goal_robot = _overlap(goal_vis, robot_vis)
        m = _minus(_minus(m, goal_ball), goal_robot)
        if goal_ball is not None and goal_robot is not None:
            m = _minus(m, _overlap(goal_ball, robot_vis), +1.0)
        # the extreme corners, on Python floats (float32 -> float64 as numpy's astype; the
        # first extreme point wins ties, as argmin/argmax)
        pts = goal_vis.reshape(-1, 2).tolist()
        s = [x + y for x, y in pts]
        d = [x - y for x, y in pts]
        tl, tr, br, bl = (
            pts[s.index(min(s))],
            pts[d.index(max(d))],
            pts[s.index(max(s))],
            pts[d.index(min(d))],
        )
        out["goal"] = _entry(
            m,
            {
                "x1": tl[0],
                "y1": tl[1],
                "x2": tr[0],
                "y2": tr[1],
                "x3": br[0],
                "y3": br[1],
                "x4": bl[0],
                "y4": bl[1],
            },
        )
    else:
        out["goal"] = {"visible": False}
    if robot_vis is not None:
        m = _moments(robot_vis)
        if not robot_in_front:
            m = _minus(m, ball_robot)
        pts = robot_vis.reshape(-1, 2)
        lo, hi = _MIN(pts, axis=0), _MAX(pts, axis=0)  # .min/.max without their Python layer
        out["robot"] = _entry(m, {"h": float(hi[1] - lo[1]), "w": float(hi[0] - lo[0])})
    else:
        out["robot"] = {"visible": False}
    return out


def _entry(m: tuple[float, float, float], extra: dict) -> dict:
    a, m10, m01 = m
    if a < MIN_AREA:
        return {"visible": False}
    return {"visible": True, "area": a, "cx": m10 / a, "cy": m01 / a, **extra}
