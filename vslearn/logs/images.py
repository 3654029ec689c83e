"""Decode camera messages (sensor_msgs Image / CompressedImage, image files) to rgb8 arrays."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vslearn.errors import BadInput

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".pgm", ".webp"}

_BAYER = {
    "bayer_rggb8": "COLOR_BayerRG2RGB",
    "bayer_bggr8": "COLOR_BayerBG2RGB",
    "bayer_gbrg8": "COLOR_BayerGB2RGB",
    "bayer_grbg8": "COLOR_BayerGR2RGB",
}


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
    row = step or width * channels
    if height * row > buf.size or row < width * channels:
        raise BadInput(source, f"image data too short for {width}x{height} {encoding}")
    rows = buf[: height * row].reshape(height, row)[:, : width * channels]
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
    import cv2

    buf = (
        np.frombuffer(bytes(data), dtype=np.uint8)
        if not isinstance(data, np.ndarray)
        else data.astype(np.uint8, copy=False)
    )
    bgr = cv2.imdecode(buf, cv2.IMREAD_COLOR) if buf.size else None
    if bgr is None:
        raise BadInput(source, f"compressed image could not be decoded (format {fmt!r})")
    return bgr[:, :, ::-1].copy()


def read_image_file(path: str | Path) -> np.ndarray:
    import cv2

    path = Path(path)
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise BadInput(path, "not a readable image file")
    return bgr[:, :, ::-1].copy()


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
