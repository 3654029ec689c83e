"""Camera images and top views, drawn with OpenCV in the contract colours.

Camera frames reuse the exact polygons the analytic features come from (the ball 32-gon,
the goal quad, the robot silhouette), drawn with sub-pixel precision (``shift=4``) in
depth order over the floor and the walls, so extraction from the pixels recovers the
features to about a pixel. The ``real`` profile's camera effects are applied afterwards:
Gaussian blur, a per-channel colour gain and offset (one lookup table), and pixel noise
from a bank of pre-drawn noise frames (drawing fresh Gaussian noise per frame would cost
more than the rest of the rendering together).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from vslearn.contract_colors import CONTRACT_RGB
from vslearn.world.camera import N_CIRCLE, NEAR, Camera
from vslearn.world.profiles import NoiseParams, WorldProfile

COLOURS = CONTRACT_RGB  # the contract colours (DESIGN.md), RGB
BACKGROUND = (120, 120, 120)  # beyond the walls
_SHIFT = 4
_SCALE = float(1 << _SHIFT)
_NOISE_BANK = 16
#: line widths of the top view (px): the paths are thicker than the cameras' view lines
TRAIL_PX = 2
FOV_PX = 1


def static_scene(profile: WorldProfile) -> list[tuple[np.ndarray, tuple[int, int, int]]]:
    """World polygons drawn under everything: the floor, then the inner faces of the walls."""
    f = profile.field
    hl, hw, h = f.length / 2, f.width / 2, f.wall_height
    floor = np.array([[-hl, -hw, 0], [hl, -hw, 0], [hl, hw, 0], [-hl, hw, 0]], dtype=float)
    corners = [(-hl, -hw), (hl, -hw), (hl, hw), (-hl, hw)]
    polys = [(floor, COLOURS["field"])]
    for (x0, y0), (x1, y1) in zip(corners, corners[1:] + corners[:1], strict=True):
        polys.append(
            (
                np.array([[x0, y0, 0], [x1, y1, 0], [x1, y1, h], [x0, y0, h]], dtype=float),
                COLOURS["wall"],
            )
        )
    return polys


class CameraRenderer:
    """Renders one robot's camera frames."""

    def __init__(self, camera: Camera, profile: WorldProfile, rng: np.random.Generator):
        self.camera = camera
        w, h = camera.width, camera.height
        self._background = np.empty((h, w, 3), dtype=np.uint8)
        self._background[:] = BACKGROUND
        scene = static_scene(profile)
        self._scene_points = np.concatenate([p for p, _ in scene])
        self._scene_colours = [c for _, c in scene]
        self.noise: NoiseParams = profile.noise
        self._lut = None
        n = self.noise
        if tuple(n.colour_gain) != (1.0, 1.0, 1.0) or tuple(n.colour_offset) != (0.0, 0.0, 0.0):
            levels = np.arange(256, dtype=np.float64)
            lut = np.stack(
                [
                    np.clip(levels * g + o, 0, 255)
                    for g, o in zip(n.colour_gain, n.colour_offset, strict=True)
                ],
                axis=1,
            )
            self._lut = lut.astype(np.uint8).reshape(256, 1, 3)
        self._noise_pos = self._noise_neg = None
        if n.pixel_sigma > 0:
            noise = rng.normal(0.0, n.pixel_sigma, size=(_NOISE_BANK, h, w, 3))
            self._noise_pos = np.clip(noise, 0, 255).astype(np.uint8)
            self._noise_neg = np.clip(-noise, 0, 255).astype(np.uint8)

    def render(
        self,
        origin: np.ndarray,
        rot: np.ndarray,
        items: list,
        rng: np.random.Generator | None = None,
    ) -> np.ndarray:
        """A frame: the static scene, then ``items`` = [(distance, colour, pixel polygon)] far to near."""
        img = self._background.copy()
        pc = (self._scene_points - origin) @ rot.T
        for poly, colour in zip(
            _clip_quads(pc.reshape(-1, 4, 3), self.camera), self._scene_colours, strict=True
        ):
            if poly is not None:
                cv2.fillPoly(img, [poly], colour, cv2.LINE_8, _SHIFT)
        for _, colour, poly in sorted(items, key=lambda item: -item[0]):
            if poly is not None:
                if (
                    len(poly) != N_CIRCLE
                ):  # the ball's circle comes already shrunk (see Camera.ball)
                    poly = inset(poly)
                if poly is not None:
                    _fill(img, poly, colour)
        return self.post_process(img, rng)

    def post_process(self, img: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        n = self.noise
        if n.blur_sigma > 0:
            k = 2 * math.ceil(1.5 * n.blur_sigma) + 1
            img = cv2.GaussianBlur(img, (k, k), n.blur_sigma)
        if self._lut is not None:
            img = cv2.LUT(img, self._lut)
        if self._noise_pos is not None and rng is not None:
            k = int(rng.integers(_NOISE_BANK))
            img = cv2.subtract(cv2.add(img, self._noise_pos[k]), self._noise_neg[k])
        return img

    def dropped(self) -> np.ndarray:
        """The frame of a lost transmission: black."""
        return np.zeros_like(self._background)


#: OpenCV fills every pixel whose centre is within ~half a pixel of a polygon (it rounds
#: the vertices and fills spans inclusively), which would grow every target by ~0.4 px per
#: side. Target polygons are therefore moved inward by INSET * (|nx| + |ny|) per edge
#: before drawing; 0.375 px makes the drawn pixel area unbiased (measured on circles and
#: random convex hulls: median area error < 1%).
INSET = 0.375


_NEXT4 = np.array([1, 2, 3, 0])


def _nxt(a: np.ndarray) -> np.ndarray:
    return np.concatenate((a[1:], a[:1]))


def _prv(a: np.ndarray) -> np.ndarray:
    return np.concatenate((a[-1:], a[:-1]))


def inset(poly: np.ndarray, amount: float = INSET) -> np.ndarray | None:
    """A convex polygon moved inward by ``amount * (|nx| + |ny|)`` along each edge's normal;
    None when it vanishes."""
    p = np.asarray(poly, dtype=np.float64).reshape(-1, 2)
    e = _nxt(p) - p
    length = np.hypot(e[:, 0], e[:, 1])
    keep = length > 1e-6
    p, e, length = p[keep], e[keep], length[keep]
    if len(p) < 3:
        return None
    area2 = float(np.sum(p[:, 0] * _nxt(p[:, 1]) - _nxt(p[:, 0]) * p[:, 1]))
    n = np.stack([e[:, 1], -e[:, 0]], axis=1) / length[:, None]
    if area2 < 0:
        n = -n
    c = np.sum(n * p, axis=1) - amount * (np.abs(n[:, 0]) + np.abs(n[:, 1]))
    n0, c0 = _prv(n), _prv(c)
    det = n0[:, 0] * n[:, 1] - n0[:, 1] * n[:, 0]
    ok = np.abs(det) > 1e-9
    det = np.where(ok, det, 1.0)
    out = np.stack(
        [(c0 * n[:, 1] - c * n0[:, 1]) / det, (n0[:, 0] * c - n[:, 0] * c0) / det], axis=1
    )[ok]
    # an edge shorter than the inset vanishes: keep the vertices inside every moved edge
    inside = (out @ n.T - c <= 1e-6).all(axis=1)  # n points outward
    if not inside.all():
        out = out[inside]
        if len(out) < 3:
            return None
        out = cv2.convexHull(out.astype(np.float32)).reshape(-1, 2).astype(np.float64)
    return out if len(out) >= 3 else None


def _clip_quads(pc: np.ndarray, camera: Camera) -> list[np.ndarray | None]:
    """Near-plane clip of P quads (P, 4, 3) at once (Sutherland-Hodgman, vectorised), then
    projection: a list of fixed-point (k, 2) int32 pixel polygons (None when behind)."""
    z = pc[..., 2] - NEAR
    nxt = pc[:, _NEXT4]
    zb = z[:, _NEXT4]
    ina = z >= 0
    cross = ina != (zb >= 0)
    t = z / np.where(cross, z - zb, 1.0)
    inter = pc + t[..., None] * (nxt - pc)
    seq = np.stack([pc, inter], axis=2).reshape(len(pc), -1, 3)
    keep = np.stack([ina, cross], axis=2).reshape(len(pc), -1)
    pts = seq[keep]
    uv = np.round(camera.project(pts) * _SCALE).astype(np.int32)
    counts = keep.sum(axis=1)
    out: list[np.ndarray | None] = []
    start = 0
    for n in counts.tolist():
        out.append(uv[start : start + n] if n >= 3 else None)
        start += n
    return out


def _fill(img: np.ndarray, poly: np.ndarray, colour) -> None:
    pts = np.round(np.asarray(poly, dtype=np.float64).reshape(-1, 2) * _SCALE).astype(np.int32)
    cv2.fillPoly(img, [pts], colour, cv2.LINE_8, _SHIFT)


def top_view(
    profile: WorldProfile,
    truth: dict,
    scale: float = 120.0,
    trails: dict | None = None,
    cameras: dict | None = None,
) -> np.ndarray:
    """An RGB top view of the field at ``scale`` px/m, with optional trails {name: (n, 2) xy}.

    What is drawn (the legend of :func:`vslearn.report.figures.top_view_figure`): the field
    (green) inside its walls (white), the half-way line (grey), the goal (blue, on the +x side,
    right), each robot as a filled rectangle in its colour (passer cyan, shooter magenta) with
    a black heading line from its centre to its front, its camera's horizontal field of view
    as two thin lines in its colour (``cameras``), the ball as an orange disc, and the paths
    (``trails``) as thicker lines in the colour of the body that made them."""
    f = profile.field
    margin = 0.1 + f.goal_depth
    width = int(round((f.length + 2 * margin) * scale))
    height = int(round((f.width + 0.2) * scale))
    img = np.empty((height, width, 3), dtype=np.uint8)
    img[:] = BACKGROUND

    def px(x, y):
        return np.array([(x + f.length / 2 + margin) * scale, (f.width / 2 + 0.1 - y) * scale])

    def poly(points, colour, filled=True, thickness=2):
        pts = np.round(np.array([px(x, y) for x, y in points]) * _SCALE).astype(np.int32)
        if filled:
            cv2.fillPoly(img, [pts], colour, cv2.LINE_AA, _SHIFT)
        else:
            cv2.polylines(img, [pts], True, colour, thickness, cv2.LINE_AA, _SHIFT)

    hl, hw, gw = f.length / 2, f.width / 2, f.goal_width / 2
    poly([(-hl, -hw), (hl, -hw), (hl, hw), (-hl, hw)], COLOURS["field"])
    poly([(hl, -gw), (hl + f.goal_depth, -gw), (hl + f.goal_depth, gw), (hl, gw)], COLOURS["goal"])
    poly([(-hl, -hw), (hl, -hw), (hl, hw), (-hl, hw)], COLOURS["wall"], filled=False, thickness=3)
    cv2.line(
        img, tuple(int(v) for v in px(0, -hw)), tuple(int(v) for v in px(0, hw)), (200, 200, 200), 1
    )
    for name, xy in (trails or {}).items():
        if len(xy) > 1:
            colour = COLOURS.get(name, (255, 255, 255))
            pts = np.round(np.array([px(x, y) for x, y in xy]) * _SCALE).astype(np.int32)
            cv2.polylines(img, [pts], False, colour, TRAIL_PX, cv2.LINE_AA, _SHIFT)
    for role in ("shooter", "passer"):
        r = truth[role]
        p = profile.robots[role]
        c, s = math.cos(r["theta"]), math.sin(r["theta"])
        corners = [
            (r["x"] + c * dx - s * dy, r["y"] + s * dx + c * dy)
            for dx, dy in (
                (p.length / 2, p.width / 2),
                (p.length / 2, -p.width / 2),
                (-p.length / 2, -p.width / 2),
                (-p.length / 2, p.width / 2),
            )
        ]
        poly(corners, COLOURS[role])
        poly(corners, (0, 0, 0), filled=False, thickness=1)
        nose = px(r["x"] + c * p.length / 2, r["y"] + s * p.length / 2)
        cv2.line(
            img,
            tuple(int(v) for v in px(r["x"], r["y"])),
            tuple(int(v) for v in nose),
            (0, 0, 0),
            2,
        )
        if cameras:
            half = math.radians(cameras[role].hfov_deg) / 2
            for side in (-half, half):
                end = px(
                    r["x"] + 0.8 * math.cos(r["theta"] + side),
                    r["y"] + 0.8 * math.sin(r["theta"] + side),
                )
                cv2.line(
                    img,
                    tuple(int(v) for v in px(r["x"], r["y"])),
                    tuple(int(v) for v in end),
                    COLOURS[role],
                    FOV_PX,
                    cv2.LINE_AA,
                )
    b = truth["ball"]
    centre = px(b["x"], b["y"])
    cv2.circle(
        img,
        (int(round(centre[0] * _SCALE)), int(round(centre[1] * _SCALE))),
        int(round(profile.ball.radius * scale * _SCALE)),
        COLOURS["ball"],
        -1,
        cv2.LINE_AA,
        _SHIFT,
    )
    return img
