"""Decode camera messages (sensor_msgs Image / CompressedImage, image files) to rgb8 arrays."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vslearn.errors import BadInput, VslearnError, one_line

#: the environment variable that bounds the pixels of one camera frame (width x height)
MAX_PIXELS_ENV = "VSLEARN_MAX_IMAGE_PIXELS"
#: the default bound: 50 megapixels (an 8K frame is 33), 150 MB once decoded to RGB
DEFAULT_MAX_PIXELS = 50_000_000

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".pgm", ".webp"}

_BAYER = {
    "bayer_rggb8": "COLOR_BayerRG2RGB",
    "bayer_bggr8": "COLOR_BayerBG2RGB",
    "bayer_gbrg8": "COLOR_BayerGB2RGB",
    "bayer_grbg8": "COLOR_BayerGR2RGB",
}


def max_image_pixels() -> int:
    """The bound on width x height of one frame: ``VSLEARN_MAX_IMAGE_PIXELS`` or 50 million."""
    import os

    text = os.environ.get(MAX_PIXELS_ENV, "").strip()
    if not text:
        return DEFAULT_MAX_PIXELS
    try:
        value = int(text.replace("_", ""))
    except ValueError:
        value = 0
    if value < 1:
        raise VslearnError(f"{MAX_PIXELS_ENV}={text!r}: expected a positive whole number of pixels")
    return value


def check_dimensions(width: int, height: int, source: str) -> None:
    """An empty frame or one above :func:`max_image_pixels` is bad input, found before any
    memory is allocated for it."""
    if width <= 0 or height <= 0:
        raise BadInput(source, f"empty image ({width}x{height})")
    bound = max_image_pixels()
    if width * height > bound:
        raise BadInput(
            source,
            f"image of {width}x{height} pixels is above the bound of {bound} "
            f"({MAX_PIXELS_ENV} raises it)",
        )


def raw_to_rgb(
    data: bytes | np.ndarray,
    height: int,
    width: int,
    encoding: str,
    step: int = 0,
    is_bigendian: int = 0,
    source: str = "<message>",
) -> np.ndarray:
    """sensor_msgs/Image payload -> (H, W, 3) uint8 RGB. Unknown encodings are a clear error."""
    enc = encoding.lower()
    buf = (
        np.frombuffer(data, dtype=np.uint8)
        if not isinstance(data, np.ndarray)
        else data.view(np.uint8).ravel()
    )
    channels = {
        "rgb8": 3,
        "bgr8": 3,
        "rgba8": 4,
        "bgra8": 4,
        "mono8": 1,
        "8uc1": 1,
        "8uc3": 3,
        "mono16": 2,
        "16uc1": 2,
        **{k: 1 for k in _BAYER},
    }.get(enc)
    if channels is None and enc in ("yuv422", "uyvy", "yuyv", "yuv422_yuy2"):
        channels = 2
    if channels is None:
        raise BadInput(source, f"unsupported image encoding {encoding!r}")
    check_dimensions(width, height, source)
    row = step or width * channels
    if height * row > buf.size or row < width * channels:
        raise BadInput(source, f"image data too short for {width}x{height} {encoding}")
    rows = buf[: height * row].reshape(height, row)[:, : width * channels]
    import cv2

    try:
        return _convert(rows, height, width, enc, is_bigendian)
    except cv2.error as exc:
        raise BadInput(source, f"{encoding} image not converted: {one_line(str(exc))}") from None


def _convert(rows: np.ndarray, height: int, width: int, enc: str, is_bigendian: int) -> np.ndarray:
    import cv2

    if enc in ("rgb8", "8uc3"):
        return rows.reshape(height, width, 3).copy()
    if enc == "bgr8":
        return rows.reshape(height, width, 3)[:, :, ::-1].copy()
    if enc == "rgba8":
        return rows.reshape(height, width, 4)[:, :, :3].copy()
    if enc == "bgra8":
        return rows.reshape(height, width, 4)[:, :, 2::-1].copy()
    if enc in ("mono8", "8uc1"):
        return np.repeat(rows.reshape(height, width, 1), 3, axis=2)
    if enc in ("mono16", "16uc1"):
        dtype = ">u2" if is_bigendian else "<u2"
        mono = np.ascontiguousarray(rows).view(dtype).reshape(height, width)
        return np.repeat((mono >> 8).astype(np.uint8)[:, :, None], 3, axis=2)
    if enc in _BAYER:
        return cv2.cvtColor(
            np.ascontiguousarray(rows.reshape(height, width)), getattr(cv2, _BAYER[enc])
        )
    pairs = np.ascontiguousarray(rows.reshape(height, width, 2))
    code = cv2.COLOR_YUV2RGB_UYVY if enc in ("yuv422", "uyvy") else cv2.COLOR_YUV2RGB_YUY2
    return cv2.cvtColor(pairs, code)


def compressed_to_rgb(
    data: bytes | np.ndarray, fmt: str = "", source: str = "<message>"
) -> np.ndarray:
    """sensor_msgs/CompressedImage (JPEG, PNG, ...) -> (H, W, 3) uint8 RGB."""
    buf = (
        np.frombuffer(bytes(data), dtype=np.uint8)
        if not isinstance(data, np.ndarray)
        else data.astype(np.uint8, copy=False)
    )
    return _decode(buf, source, f"compressed image could not be decoded (format {fmt!r})")


def _decode(buf: np.ndarray, source: str, problem: str) -> np.ndarray:
    """cv2.imdecode behind the header check; any failure is one line of bad input."""
    import cv2

    from vslearn.logs.image_header import HeaderError, image_dimensions

    if not buf.size:
        raise BadInput(source, f"{problem}: no data")
    try:
        width, height = image_dimensions(buf)
    except HeaderError as exc:
        raise BadInput(source, f"{problem}: {exc}") from None
    check_dimensions(width, height, source)
    try:
        bgr = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    except cv2.error as exc:
        raise BadInput(source, f"{problem}: {one_line(str(exc))}") from None
    if bgr is None or bgr.size == 0:
        raise BadInput(source, problem)
    return bgr[:, :, ::-1].copy()


def read_image_file(path: str | Path) -> np.ndarray:
    """An image file -> RGB, its size checked from the header first (as a message's)."""
    path = Path(path)
    try:
        buf = np.fromfile(path, dtype=np.uint8)
    except OSError as exc:
        raise BadInput(path, f"cannot read ({exc.strerror or exc})") from None
    return _decode(buf, str(path), "not a readable image file")


def decode_image_message(msgtype: str, msg, source: str) -> np.ndarray:
    """Any decoded Image or CompressedImage message object (rosbags or mcap_ros2) -> RGB."""
    if msgtype.endswith("CompressedImage"):
        return compressed_to_rgb(msg.data, getattr(msg, "format", ""), source)
    return raw_to_rgb(
        msg.data,
        int(msg.height),
        int(msg.width),
        str(msg.encoding),
        int(msg.step),
        int(getattr(msg, "is_bigendian", 0)),
        source,
    )
