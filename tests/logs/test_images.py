"""Image decoding: every supported encoding maps to the same RGB; bad payloads are clear errors."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vslearn.errors import BadInput
from vslearn.logs.images import compressed_to_rgb, raw_to_rgb


@st.composite
def images(draw):
    h = draw(st.integers(1, 9))
    w = draw(st.integers(1, 9))
    seed = draw(st.integers(0, 2**31))
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)


@given(images(), st.integers(0, 5))
@settings(max_examples=100, deadline=None)
def test_colour_encodings_agree(rgb, pad):
    h, w = rgb.shape[:2]

    def padded(arr, channels):
        rows = arr.reshape(h, w * channels)
        return np.hstack([rows, np.zeros((h, pad), np.uint8)]).tobytes(), w * channels + pad

    for enc, arr, ch in [
        ("rgb8", rgb, 3),
        ("bgr8", rgb[:, :, ::-1], 3),
        ("rgba8", np.dstack([rgb, np.full((h, w), 255, np.uint8)]), 4),
        ("bgra8", np.dstack([rgb[:, :, ::-1], np.zeros((h, w), np.uint8)]), 4),
    ]:
        data, step = padded(np.ascontiguousarray(arr), ch)
        np.testing.assert_array_equal(raw_to_rgb(data, h, w, enc, step), rgb)


def test_mono_and_mono16():
    mono = np.arange(12, dtype=np.uint8).reshape(3, 4)
    np.testing.assert_array_equal(raw_to_rgb(mono.tobytes(), 3, 4, "mono8"), np.dstack([mono] * 3))
    m16 = mono.astype("<u2") << 8
    np.testing.assert_array_equal(raw_to_rgb(m16.tobytes(), 3, 4, "mono16"), np.dstack([mono] * 3))
    np.testing.assert_array_equal(
        raw_to_rgb(m16.astype(">u2").tobytes(), 3, 4, "mono16", is_bigendian=1),
        np.dstack([mono] * 3),
    )


def test_png_compressed_is_lossless():
    rgb = np.random.default_rng(0).integers(0, 256, (7, 5, 3), dtype=np.uint8)
    _, png = cv2.imencode(".png", rgb[:, :, ::-1])
    np.testing.assert_array_equal(compressed_to_rgb(png.tobytes(), "png"), rgb)


@pytest.mark.parametrize(
    "args",
    [
        (b"\x00" * 10, 4, 4, "rgb8"),
        (b"\x00" * 48, 4, 4, "32FC1"),
    ],
)
def test_bad_raw_images(args):
    with pytest.raises(BadInput):
        raw_to_rgb(*args, source="cam.bag /image")


def test_bad_compressed_image():
    with pytest.raises(BadInput, match="could not be decoded"):
        compressed_to_rgb(b"not a jpeg", "jpeg")
