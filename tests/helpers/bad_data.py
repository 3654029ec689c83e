"""A corpus of bad inputs, each made from a valid collected log or extracted table.

Logs: a copy of a ``vslearn collect`` episode whose ``/shooter/camera/image`` frames are
re-encoded (PNG for the compressed cases) and one frame replaced by a bad one: a header that
claims a huge image, an empty (0x0) image, a truncated PNG; or the whole channel in a
message encoding other than CDR; or /episode records numbering the episode 10**30. Tables: a copy of an extracted table with one column broken
(nulls, out-of-range values, infinite commands). Every case names the column or the problem
the one-line error must mention.
"""

from __future__ import annotations

import json
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from vslearn.logs.tables import signed_schema

CAMERA = "/shooter/camera/image"
#: the claimed side of the huge cases: 289 megapixels, above the 50 megapixel default bound and
#: below OpenCV's own limit (2**30), so OpenCV alone would allocate the 867 MB
HUGE = 17_000


def collected_log(folder: Path, steps: int = 6) -> Path:
    """One short episode of ``vslearn collect`` (images on), the base of the log cases."""
    from vslearn.cli import run

    assert run(["collect", "--out", str(folder), "--episodes", "1", "--steps", str(steps)]) == 0
    (log,) = sorted(folder.glob("*.mcap"))
    return log


def extracted_table(log: Path, out: Path) -> Path:
    """The feature table of ``log`` (``--source features``: fast, same columns)."""
    from vslearn.cli import run

    assert run(["extract", str(log), "--out", str(out), "--source", "features"]) == 0
    return out


# --------------------------------------------------------------------------- encoded frames
def png(rgb: np.ndarray) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".png", np.ascontiguousarray(rgb[:, :, ::-1]))
    assert ok
    return buf.tobytes()


def png_claiming(rgb: np.ndarray, width: int, height: int) -> bytes:
    """A valid small PNG whose IHDR (CRC fixed) claims ``width`` x ``height``."""
    data = bytearray(png(rgb))
    data[16:24] = struct.pack(">II", width, height)
    data[29:33] = struct.pack(">I", zlib.crc32(bytes(data[12:29])))
    return bytes(data)


def jpeg_claiming(rgb: np.ndarray, width: int, height: int) -> bytes:
    """A valid small JPEG whose frame header (SOF0) claims ``width`` x ``height``."""
    import cv2

    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(rgb[:, :, ::-1]))
    assert ok
    data = bytearray(buf.tobytes())
    sof = data.index(b"\xff\xc0")
    data[sof + 5 : sof + 9] = struct.pack(">HH", height, width)
    return bytes(data)


# --------------------------------------------------------------------------- log cases
@dataclass(frozen=True)
class LogCase:
    """How the camera channel of the copy is written, and what the error must say."""

    name: str
    needle: str  # a part of the one-line problem
    compressed: bool = False  # the channel as CompressedImage (PNG frames)
    encoding: str = "cdr"  # the channel's message encoding
    bad_frame: bool = True  # one frame is bad (--skip-bad skips it); else the whole log


def _bad_fields(case: str, rgb: np.ndarray) -> dict:
    """The message fields of the bad frame of ``case``."""
    if case == "huge_png":
        return {"format": "png", "data": png_claiming(rgb, HUGE, HUGE)}
    if case == "huge_jpeg":
        return {"format": "jpeg", "data": jpeg_claiming(rgb, 16_000, 16_000)}
    if case == "empty_png":
        return {"format": "png", "data": png_claiming(rgb, 0, 0)}
    if case == "truncated_png":
        return {"format": "png", "data": png(rgb)[:48]}
    if case == "huge_raw":
        return {"width": HUGE, "height": HUGE, "step": 3 * HUGE, "data": rgb.tobytes()}
    if case == "empty_raw":
        return {"width": 0, "height": 0, "step": 0, "data": b""}
    raise KeyError(case)


LOG_CASES = {
    c.name: c
    for c in (
        LogCase("huge_png", f"image of {HUGE}x{HUGE} pixels is above the bound", True),
        LogCase("huge_jpeg", "image of 16000x16000 pixels is above the bound", True),
        LogCase("empty_png", "empty image (0x0)", True),
        LogCase("truncated_png", "compressed image could not be decoded", True),
        LogCase("huge_raw", f"image of {HUGE}x{HUGE} pixels is above the bound"),
        LogCase("empty_raw", "empty image (0x0)"),
        LogCase("non_cdr", "in message encoding 'ros1'", encoding="ros1", bad_frame=False),
        LogCase("episode_huge", "/episode record out of range", bad_frame=False),
    )
}


def bad_log(src: Path, dst: Path, case: str, index: int = 1) -> Path:
    """A copy of ``src`` with the camera channel of ``case`` (frame ``index`` the bad one)."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer
    from mcap_ros2._dynamic import serialize_dynamic

    from vslearn.logs.readers import open_log
    from vslearn.logs.ros_msgs import (
        COMPRESSED_IMAGE_MSGDEF,
        COMPRESSED_IMAGE_TYPE,
        IMAGE_MSGDEF,
        IMAGE_TYPE,
    )

    spec = LOG_CASES[case]
    frames = [m.data for m in open_log(src).messages(topics=[CAMERA])]
    kind, msgdef = (
        (COMPRESSED_IMAGE_TYPE, COMPRESSED_IMAGE_MSGDEF)
        if spec.compressed
        else (IMAGE_TYPE, IMAGE_MSGDEF)
    )
    encode = serialize_dynamic(kind, msgdef)[kind]
    with open(src, "rb") as fh_in, open(dst, "wb") as fh:
        reader = make_reader(fh_in)
        writer = Writer(fh, compression=CompressionType.ZSTD)
        writer.start(profile="ros2", library="vslearn tests")
        for record in reader.iter_metadata():
            writer.add_metadata(record.name, dict(record.metadata))
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        camera_schema = writer.register_schema(kind, "ros2msg", msgdef.encode())
        k = 0
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            if channel.id not in channels:
                if channel.topic == CAMERA:
                    sid, encoding = camera_schema, spec.encoding
                else:
                    if schema is not None and schema.id not in schemas:
                        schemas[schema.id] = writer.register_schema(
                            schema.name, schema.encoding, schema.data
                        )
                    sid, encoding = (
                        schemas.get(schema.id, 0) if schema else 0,
                        channel.message_encoding,
                    )
                channels[channel.id] = writer.register_channel(channel.topic, encoding, sid)
            payload = message.data
            if case == "episode_huge" and channel.topic == "/episode":  # 10**30: valid JSON
                payload = json.dumps({**json.loads(payload), "episode": 10**30}).encode()
            if channel.topic == CAMERA:
                rgb = frames[k]
                fields = _frame_fields(rgb, spec.compressed)
                if spec.bad_frame and k == index:
                    fields.update(_bad_fields(case, rgb))
                payload = encode(fields)
                k += 1
            writer.add_message(
                channels[channel.id], message.log_time, payload, message.publish_time
            )
        writer.finish()
    return dst


def _frame_fields(rgb: np.ndarray, compressed: bool) -> dict:
    header = {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "shooter_camera"}
    if compressed:
        return {"header": header, "format": "png", "data": png(rgb)}
    h, w = rgb.shape[:2]
    return {
        "header": header,
        "height": h,
        "width": w,
        "encoding": "rgb8",
        "is_bigendian": 0,
        "step": 3 * w,
        "data": rgb.tobytes(),
    }


# --------------------------------------------------------------------------- table cases
#: case -> (column named in the error, a part of the problem)
TABLE_CASES = {
    "episode_huge": ("episode", "out of range"),
    "episode_null": ("episode", "null value(s)"),
    "step_null": ("step", "null value(s)"),
    "step_huge": ("step", "out of range"),
    "u_v_300": ("u_v", "out of range"),
    "u_v_null": ("u_v", "null value(s)"),
    "u_phi_range": ("u_phi", "out of range"),
    "cmd_inf": ("cmd_x", "infinite value(s)"),
}


def bad_table(src: Path, dst: Path, case: str) -> Path:
    """A copy of the table ``src`` with the column of ``case`` broken (from row 3 on)."""
    table = pq.read_table(src)
    n = table.num_rows

    def put(name: str, values: list, kind: pa.DataType) -> pa.Table:
        i = table.column_names.index(name)
        return table.set_column(i, name, pa.array(values, kind))

    def broken(name: str, value) -> list:
        col = table.column(name).to_pylist()
        return col[:3] + [value] * (n - 3)

    if case == "episode_huge":
        out = put("episode", broken("episode", 10**19), pa.uint64())
    elif case == "episode_null":
        out = put("episode", broken("episode", None), pa.int64())
    elif case == "step_null":
        out = put("step", broken("step", None), pa.int64())
    elif case == "step_huge":
        out = put("step", broken("step", 2**60), pa.int64())
    elif case == "u_v_300":
        out = put("u_v", broken("u_v", 300), pa.int16())
    elif case == "u_v_null":
        out = put("u_v", broken("u_v", None), pa.int8())
    elif case == "u_phi_range":
        out = put("u_phi", broken("u_phi", -5), pa.int8())
    elif case == "cmd_inf":
        values = [0.5] * 3 + [float("inf")] * (n - 3)
        out = table.append_column("cmd_x", pa.array(values, pa.float64()))
        meta = dict(table.schema.metadata or {})
        meta[b"vslearn.inputs"] = json.dumps(["cmd_x"]).encode()
        out = out.replace_schema_metadata(meta)
    else:
        raise KeyError(case)
    # signed as a writer that made it would sign it: the value checks must refuse it
    pq.write_table(out.replace_schema_metadata(signed_schema(out.schema).metadata), dst)
    return dst


# --------------------------------------------------------------------------- bags
def bag_with_broken_yaml(folder: Path) -> Path:
    """A ROS2 bag (tests/helpers/foreign_bags.py) whose metadata.yaml is cut mid-way: the YAML
    parser's message spans several lines."""
    from tests.helpers.foreign_bags import write_foreign_bag

    write_foreign_bag(folder, "ros2", seconds=0.5)
    meta = folder / "metadata.yaml"
    text = meta.read_text()
    meta.write_text(text[: text.index("[") + 1] + "\n  x: 1\n" if "[" in text else "a: [\n")
    return folder


def image_folder_with_bad_frame(src: Path, folder: Path, index: int = 1) -> Path:
    """The camera frames of the log ``src`` as PNG files, file ``index`` claiming a huge image."""
    from vslearn.logs.readers import open_log

    folder.mkdir(parents=True)
    for k, msg in enumerate(open_log(src).messages(topics=[CAMERA])):
        data = png_claiming(msg.data, HUGE, HUGE) if k == index else png(msg.data)
        (folder / f"frame_{k:04d}.png").write_bytes(data)
    return folder / f"frame_{index:04d}.png"
