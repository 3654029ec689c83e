"""Write vslearn episodes as MCAP: ROS 2 Image channels (CDR) and JSON channels.

One writer per file; zstd chunks; the ``vslearn`` metadata record; atomic on close.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from mcap.writer import CompressionType, Writer
from mcap_ros2._dynamic import serialize_dynamic

from vslearn.logs.artifacts import _jsonable, atomic_path
from vslearn.logs.ros_msgs import IMAGE_MSGDEF, IMAGE_TYPE

#: JSON schemas of our JSON topics (DESIGN.md "Log files"): loose but self-describing.
_TARGET_SCHEMA = {"type": "object", "properties": {"visible": {"type": "boolean"}}}
JSON_SCHEMAS: dict[str, dict] = {
    "features": {
        "title": "vslearn.Features",
        "type": "object",
        "properties": {"ball": _TARGET_SCHEMA, "goal": _TARGET_SCHEMA, "robot": _TARGET_SCHEMA},
    },
    "cmd": {
        "title": "vslearn.Command",
        "type": "object",
        "properties": {
            "v": {"type": "integer", "enum": [-1, 0, 1]},
            "phi": {"type": "integer", "enum": [-1, 0, 1]},
        },
        "required": ["v", "phi"],
    },
    "truth": {"title": "vslearn.WorldTruth", "type": "object"},
    "episode": {
        "title": "vslearn.Episode",
        "type": "object",
        "properties": {
            "episode": {"type": "integer"},
            "step": {"type": "integer"},
            "event": {"type": "string"},
            "reward_shooter": {"type": "number"},
            "reward_passer": {"type": "number"},
            "done": {"type": "boolean"},
        },
    },
    "generic": {"title": "vslearn.Json", "type": "object"},
}


def schema_kind(topic: str) -> str:
    """Which JSON schema a topic uses, from its last path element."""
    last = topic.rstrip("/").rsplit("/", 1)[-1]
    return {"features": "features", "cmd": "cmd", "truth": "truth", "episode": "episode"}.get(
        last, "generic"
    )


class McapLogWriter:
    """Write one MCAP log. Messages appear in the final file only after :meth:`close`.

    >>> with McapLogWriter("ep.mcap", metadata={"seed": 1}) as w:   # doctest: +SKIP
    ...     w.write_json("/shooter/cmd", t_ns, {"v": 1, "phi": 0})
    ...     w.write_image("/shooter/camera/image", t_ns, rgb, frame_id="shooter_camera")
    """

    def __init__(
        self, path: str | Path, metadata: dict[str, Any] | None = None, chunk_size: int = 1 << 20
    ):
        self.path = Path(path)
        self._ctx = atomic_path(self.path)
        self._tmp = self._ctx.__enter__()
        self._fh = open(self._tmp, "wb")
        # chunk and summary CRCs are on by default; the data section CRC (header, metadata,
        # chunk headers, message indexes) is asked for so that every byte but the magic is covered
        self._writer = Writer(
            self._fh,
            chunk_size=chunk_size,
            compression=CompressionType.ZSTD,
            enable_data_crcs=True,
        )
        self._writer.start(profile="ros2", library="vslearn")
        self._json_schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        self._image_schema = self._writer.register_schema(
            name=IMAGE_TYPE, encoding="ros2msg", data=IMAGE_MSGDEF.encode()
        )
        self._encode_image = serialize_dynamic(IMAGE_TYPE, IMAGE_MSGDEF)[IMAGE_TYPE]
        if metadata is not None:
            self.add_metadata("vslearn", metadata)
        self._closed = False

    def add_metadata(self, name: str, values: dict[str, Any]) -> None:
        """MCAP metadata maps str to str: non-strings are stored as JSON text."""
        self._writer.add_metadata(
            name,
            {k: v if isinstance(v, str) else json.dumps(_jsonable(v)) for k, v in values.items()},
        )

    def _channel(self, topic: str, encoding: str, schema_id: int) -> int:
        if topic not in self._channels:
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding=encoding, schema_id=schema_id
            )
            self._sequence[topic] = 0
        return self._channels[topic]

    def _add(self, topic: str, channel_id: int, t_ns: int, payload: bytes) -> None:
        seq = self._sequence[topic]
        self._sequence[topic] = seq + 1
        self._writer.add_message(
            channel_id=channel_id,
            log_time=int(t_ns),
            publish_time=int(t_ns),
            sequence=seq,
            data=payload,
        )

    def write_json(self, topic: str, t_ns: int, obj: Any) -> None:
        kind = schema_kind(topic)
        if kind not in self._json_schemas:
            schema = JSON_SCHEMAS[kind]
            self._json_schemas[kind] = self._writer.register_schema(
                name=schema["title"], encoding="jsonschema", data=json.dumps(schema).encode()
            )
        channel = self._channel(topic, "json", self._json_schemas[kind])
        self._add(topic, channel, t_ns, json.dumps(_jsonable(obj), separators=(",", ":")).encode())

    def write_image(self, topic: str, t_ns: int, rgb: np.ndarray, frame_id: str = "camera") -> None:
        """An rgb8 (H, W, 3) uint8 frame as sensor_msgs/msg/Image."""
        rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
        if rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ValueError(f"expected an (H, W, 3) rgb image, got shape {rgb.shape}")
        height, width = rgb.shape[:2]
        msg = {
            "header": {
                "stamp": {"sec": int(t_ns // 1_000_000_000), "nanosec": int(t_ns % 1_000_000_000)},
                "frame_id": frame_id,
            },
            "height": height,
            "width": width,
            "encoding": "rgb8",
            "is_bigendian": 0,
            "step": width * 3,
            "data": rgb.tobytes(),
        }
        channel = self._channel(topic, "cdr", self._image_schema)
        self._add(topic, channel, t_ns, self._encode_image(msg))

    def close(self) -> Path:
        if not self._closed:
            self._writer.finish()
            self._fh.close()
            self._ctx.__exit__(None, None, None)
            self._closed = True
        return self.path

    def abort(self) -> None:
        if not self._closed:
            self._fh.close()
            self._ctx.__exit__(RuntimeError, RuntimeError("aborted"), None)
            self._closed = True

    def __enter__(self) -> McapLogWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False
