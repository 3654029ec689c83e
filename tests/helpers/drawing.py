"""Test drawing in the contract colours, independent of the world's renderer (no tests here)."""

from __future__ import annotations

import cv2
import numpy as np


def inset(poly, amount=0.375):
    """Move each edge in by amount * (|nx| + |ny|): OpenCV's fillPoly also fills pixels whose
    centres lie just outside the outline; the world's renderer compensates the same way."""
    p = np.asarray(poly, np.float64)
    e = np.roll(p, -1, axis=0) - p
    n = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.hypot(e[:, 0], e[:, 1])[:, None]
    area2 = np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1])
    n = -n if area2 < 0 else n
    c = np.sum(n * p, axis=1) - amount * np.abs(n).sum(axis=1)
    n0, c0 = np.roll(n, 1, axis=0), np.roll(c, 1)
    det = n0[:, 0] * n[:, 1] - n0[:, 1] * n[:, 0]
    return np.stack(
        [(c0 * n[:, 1] - c * n0[:, 1]) / det, (n0[:, 0] * c - n[:, 0] * c0) / det], axis=1
    )


def fill(img, poly, colour):
    """Draw like the world's renderer: sub-pixel polygon, no anti-aliasing, inset outline."""
    pts = np.round(inset(poly) * 16).astype(np.int32)
    cv2.fillPoly(img, [pts], colour, cv2.LINE_8, 4)
