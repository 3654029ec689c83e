"""Colour masks, cleaning and connected components (OpenCV), the pixel-level half of the vision.

Everything here works on one decoded frame at a time and stays in OpenCV's C loops:
one HSV conversion per frame, one ``inRange`` and one ``connectedComponentsWithStats``
per target, so a 160x120 frame costs a few tens of microseconds per target.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from vslearn.vision.colors import ColorProfile, HsvRange


def to_hsv(rgb: np.ndarray, median: int = 0) -> np.ndarray:
    """(H, W, 3) uint8 RGB -> OpenCV HSV (h 0..179), after an optional median blur against pixel noise."""
    if median:
        rgb = cv2.medianBlur(rgb, median)
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)


def target_mask(
    hsv: np.ndarray, rng: HsvRange, open_kernel: np.ndarray | None = None
) -> np.ndarray:
    """uint8 mask (255 = target colour) of one HSV range; wrapping hues are two boxes OR-ed."""
    lo = np.array(rng.hsv_min, dtype=np.uint8)
    hi = np.array(rng.hsv_max, dtype=np.uint8)
    if rng.wraps:
        mask = cv2.inRange(hsv, lo, np.array([179, hi[1], hi[2]], dtype=np.uint8))
        mask |= cv2.inRange(hsv, np.array([0, lo[1], lo[2]], dtype=np.uint8), hi)
    else:
        mask = cv2.inRange(hsv, lo, hi)
    if open_kernel is not None:
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, open_kernel)
    return mask


@dataclass
class Blob:
    """The pixels of one target in one frame: the union of the components selected for it."""

    area: int  # pixel count
    cx: float  # pixel centroid (pixel centres at integer coordinates)
    cy: float
    x0: int  # inclusive bounding box
    y0: int
    x1: int
    y1: int
    labels: np.ndarray  # label image (int32) of the region of interest at (ox, oy)
    ids: list[int]  # labels that form the blob
    ox: int = 0
    oy: int = 0

    @property
    def width(self) -> int:
        return self.x1 - self.x0 + 1

    @property
    def height(self) -> int:
        return self.y1 - self.y0 + 1

    def mask(self) -> np.ndarray:
        """uint8 mask of the blob inside its bounding box (for contours)."""
        x0, y0 = self.x0 - self.ox, self.y0 - self.oy
        roi = self.labels[y0 : y0 + self.height, x0 : x0 + self.width]
        if len(self.ids) == 1:
            return (roi == self.ids[0]).astype(np.uint8)
        return np.isin(roi, self.ids).astype(np.uint8)

    def touches_border(self, width: int, height: int) -> bool:
        return self.x0 == 0 or self.y0 == 0 or self.x1 == width - 1 or self.y1 == height - 1


def _roundness(stats: np.ndarray) -> np.ndarray:
    """Area over the area of the circle spanning the longer box side: 1 for a disk, small for lines."""
    side = np.maximum(stats[:, cv2.CC_STAT_WIDTH], stats[:, cv2.CC_STAT_HEIGHT]).astype(np.float64)
    return np.minimum(1.0, stats[:, cv2.CC_STAT_AREA] / (np.pi * side * side / 4.0))


def find_blob(
    mask: np.ndarray,
    min_area: int,
    merge_fraction: float = 0.0,
    prefer_round: bool = False,
    region: np.ndarray | None = None,
    min_roundness: float = 0.0,
    region_margin: float = 0.0,
) -> Blob | None:
    """The main component of a mask (largest, or largest x roundness), None when nothing is big enough.

    ``merge_fraction`` > 0 also takes every other component at least that fraction of the main one:
    a goal or robot split in two by an object in front of it stays one target. ``region`` (a
    convex polygon, see :func:`field_region`) keeps only components whose centroid lies in it
    or within ``region_margin`` pixels of it;
    ``min_roundness`` drops elongated components (see :func:`_roundness`) that do not touch the border.
    """
    if not cv2.countNonZero(mask):
        return None
    # Label only the box around the target pixels: most frames show small targets.
    ox, oy, bw, bh = cv2.boundingRect(mask)
    n, labels, stats, centroids = cv2.connectedComponentsWithStats(
        mask[oy : oy + bh, ox : ox + bw], connectivity=8
    )
    stats[:, cv2.CC_STAT_LEFT] += ox
    stats[:, cv2.CC_STAT_TOP] += oy
    centroids += (ox, oy)
    areas = stats[1:, cv2.CC_STAT_AREA]
    ok = areas >= min_area
    if min_roundness > 0.0:
        h, w = mask.shape
        st = stats[1:]
        inside = (
            (st[:, cv2.CC_STAT_LEFT] > 0)
            & (st[:, cv2.CC_STAT_TOP] > 0)
            & (st[:, cv2.CC_STAT_LEFT] + st[:, cv2.CC_STAT_WIDTH] < w)
            & (st[:, cv2.CC_STAT_TOP] + st[:, cv2.CC_STAT_HEIGHT] < h)
        )
        ok &= ~inside | (_roundness(st) >= min_roundness)
    if region is not None:
        for i in np.flatnonzero(ok):
            c = (float(centroids[i + 1, 0]), float(centroids[i + 1, 1]))
            ok[i] = cv2.pointPolygonTest(region, c, True) >= -region_margin
    if not ok.any():
        return None
    score = areas * _roundness(stats[1:]) if prefer_round else areas.astype(np.float64)
    score = np.where(ok, score, -1.0)
    main = int(np.argmax(score))
    chosen = [main]
    if merge_fraction > 0.0:
        chosen = [i for i in range(n - 1) if ok[i] and areas[i] >= merge_fraction * areas[main]]
    sel = np.asarray(chosen) + 1
    a = stats[sel, cv2.CC_STAT_AREA].astype(np.float64)
    total = float(a.sum())
    cx = float((centroids[sel, 0] * a).sum() / total)
    cy = float((centroids[sel, 1] * a).sum() / total)
    x0 = int(stats[sel, cv2.CC_STAT_LEFT].min())
    y0 = int(stats[sel, cv2.CC_STAT_TOP].min())
    x1 = int((stats[sel, cv2.CC_STAT_LEFT] + stats[sel, cv2.CC_STAT_WIDTH]).max()) - 1
    y1 = int((stats[sel, cv2.CC_STAT_TOP] + stats[sel, cv2.CC_STAT_HEIGHT]).max()) - 1
    return Blob(int(total), cx, cy, x0, y0, x1, y1, labels, [int(s) for s in sel], ox, oy)


def field_region(mask: np.ndarray, min_fraction: float = 0.01) -> np.ndarray | None:
    """Convex hull of the field-coloured components (each >= ``min_fraction`` of the image).

    Objects lying on the field (the ball) have their centroid inside it; banners, lights and
    walls above the field do not. None when no field is in view.
    """
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    big = [c for c in contours if cv2.contourArea(c) >= min_fraction * mask.size]
    if not big:
        return None
    return cv2.convexHull(np.concatenate(big))


class Segmenter:
    """Per-frame masks for a colour profile; kernels and ranges prepared once."""

    def __init__(self, profile: ColorProfile):
        self.profile = profile
        self.open_kernel = (
            cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (profile.open, profile.open))
            if profile.open
            else None
        )

    def hsv(self, rgb: np.ndarray) -> np.ndarray:
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ValueError(f"expected an (H, W, 3) uint8 RGB frame, got {rgb.shape} {rgb.dtype}")
        return to_hsv(np.ascontiguousarray(rgb), self.profile.median)

    def mask(self, hsv: np.ndarray, rng: HsvRange) -> np.ndarray:
        return target_mask(hsv, rng, self.open_kernel)
