"""The width and height an encoded image claims, read from its header without decoding it.

A few KB of PNG or JPEG can claim a 100 000 x 100 000 image: decoding it first would allocate
gigabytes. vslearn reads the size here and refuses an image above the bound
(:func:`vslearn.logs.images.max_image_pixels`) before OpenCV sees it.
"""

from __future__ import annotations

import struct

#: the formats whose size is read here: everything vslearn decodes
FORMATS = "PNG, JPEG, BMP, TIFF, WebP, PPM/PGM"

_PNG = b"\x89PNG\r\n\x1a\n"
#: JPEG start-of-frame markers (SOF0..SOF15 but DHT C4, JPG C8, DAC CC)
_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


class HeaderError(ValueError):
    """The bytes are not an image of a known format, or its header is cut short."""


def image_dimensions(data: bytes) -> tuple[int, int]:
    """(width, height) claimed by the header of an encoded image; HeaderError otherwise."""
    head = bytes(data[:16])
    try:
        if head.startswith(_PNG):
            return _png(data)
        if head.startswith(b"\xff\xd8"):
            return _jpeg(data)
        if head.startswith(b"BM"):
            width, height = struct.unpack_from("<ii", data, 18)
            return abs(width), abs(height)
        if head[:4] in (b"II*\x00", b"MM\x00*"):
            return _tiff(data)
        if head[:4] == b"RIFF" and head[8:12] == b"WEBP":
            return _webp(data)
        if head[:1] == b"P" and head[1:2] in b"123456":
            return _pnm(data)
    except struct.error:
        raise HeaderError("image header cut short") from None
    raise HeaderError(f"not an image format vslearn reads ({FORMATS})")


def _png(data: bytes) -> tuple[int, int]:
    if bytes(data[12:16]) != b"IHDR":
        raise HeaderError("PNG without an IHDR header")
    width, height = struct.unpack_from(">II", data, 16)
    return width, height


def _jpeg(data: bytes) -> tuple[int, int]:
    i = 2
    n = len(data)
    while i + 4 <= n:
        if data[i] != 0xFF:
            raise HeaderError("JPEG marker expected")
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in (0x01, *range(0xD0, 0xD8)):  # stand-alone markers
            i += 2
            continue
        if marker == 0xD9:
            break
        (length,) = struct.unpack_from(">H", data, i + 2)
        if marker in _SOF:
            height, width = struct.unpack_from(">HH", data, i + 5)
            return width, height
        i += 2 + length
    raise HeaderError("JPEG without a frame header (SOF)")


def _tiff(data: bytes) -> tuple[int, int]:
    order = "<" if bytes(data[:2]) == b"II" else ">"
    (ifd,) = struct.unpack_from(order + "I", data, 4)
    (count,) = struct.unpack_from(order + "H", data, ifd)
    size: dict[int, int] = {}
    for k in range(count):
        tag, kind = struct.unpack_from(order + "HH", data, ifd + 2 + 12 * k)
        if tag in (256, 257):
            fmt = order + ("H" if kind == 3 else "I")
            (size[tag],) = struct.unpack_from(fmt, data, ifd + 2 + 12 * k + 8)
    if 256 not in size or 257 not in size:
        raise HeaderError("TIFF without ImageWidth/ImageLength")
    return size[256], size[257]


def _webp(data: bytes) -> tuple[int, int]:
    chunk = bytes(data[12:16])
    if chunk == b"VP8 ":
        width, height = struct.unpack_from("<HH", data, 26)
        return width & 0x3FFF, height & 0x3FFF
    if chunk == b"VP8L":
        (bits,) = struct.unpack_from("<I", data, 21)
        return (bits & 0x3FFF) + 1, ((bits >> 14) & 0x3FFF) + 1
    if chunk == b"VP8X":
        w = int.from_bytes(bytes(data[24:27]), "little") + 1
        h = int.from_bytes(bytes(data[27:30]), "little") + 1
        return w, h
    raise HeaderError("WebP without a VP8/VP8L/VP8X chunk")


def _pnm(data: bytes) -> tuple[int, int]:
    """Netpbm: magic, then width and height as decimal text (``#`` comments skipped)."""
    words: list[bytes] = []
    for line in bytes(data[2:256]).split(b"\n"):
        words += line.split(b"#", 1)[0].split()
        if len(words) >= 2:
            break
    try:
        return int(words[0]), int(words[1])
    except (IndexError, ValueError):
        raise HeaderError("PNM header without width and height") from None
