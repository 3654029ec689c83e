"""Write vslearn episodes as MCAP: ROS 2 Image channels (CDR) and JSON channels.

One writer per file; zstd chunks; the ``vslearn`` metadata record; atomic on close. The
records go through :class:`~vslearn.logs.mcap_file.McapFileWriter` (the bytes of
``mcap.writer.Writer``, at a fraction of its cost per message).
"""

from __future__ import annotations

import functools
import json
from pathlib import Path
from typing import Any

import numpy as np
from mcap_ros2._dynamic import serialize_dynamic

from vslearn.logs.artifacts import _jsonable, atomic_path
from vslearn.logs.mcap_file import McapFileWriter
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


_REFERENCE_JSON = json.JSONEncoder(separators=(",", ":"))
_PLAIN_JSON = json.JSONEncoder(separators=(",", ":"), allow_nan=False, check_circular=False)


def _plain_encoder():
    """The C encoder that _PLAIN_JSON.encode builds on every call, built once (the Python
    layer around it is much of the cost of a small message); _PLAIN_JSON.encode itself where
    the C encoder is absent or its internal signature differs from Python 3.11's."""
    from json import encoder

    probe = {"a": [1.5, True, None, "\u00e9", -2]}
    try:
        c_encode = encoder.c_make_encoder(
            None,
            _PLAIN_JSON.default,
            encoder.encode_basestring_ascii,
            None,
            ":",
            ",",
            False,
            False,
            False,
        )  # markers, default, string encoder, indent, separators, sort_keys, skipkeys, allow_nan
        if "".join(c_encode(probe, 0)) != _PLAIN_JSON.encode(probe):
            return _PLAIN_JSON.encode
    except TypeError:  # no C encoder (None), or other arguments
        return _PLAIN_JSON.encode
    return lambda obj: "".join(c_encode(obj, 0))


_encode_plain = _plain_encoder()


def json_payload(obj: Any) -> bytes:
    """A JSON message's bytes, as :meth:`McapLogWriter.write_json` writes them (numpy values
    as plain numbers, non-finite floats as null), for an object whose dict keys are strings.

    Messages made of plain Python values (all of collect's) go straight to the C encoder;
    only one holding numpy values or a non-finite float pays for the conversion."""
    try:
        return _encode_plain(obj).encode()
    except (TypeError, ValueError):
        return _REFERENCE_JSON.encode(_jsonable(obj)).encode()


@functools.cache
def _image_encoder():
    """The CDR encoder of sensor_msgs/msg/Image, parsed from its definition once a process
    (not once a file: that was a part of a short episode's time)."""
    return serialize_dynamic(IMAGE_TYPE, IMAGE_MSGDEF)[IMAGE_TYPE]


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
        # chunk and summary CRCs, and the data section CRC (header, metadata, chunk headers,
        # message indexes), so that every byte but the magic is covered
        self._file = McapFileWriter(
            self._fh, chunk_size=chunk_size, profile="ros2", library="vslearn"
        )
        self._json_schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence: dict[str, int] = {}  # per topic
        self._image_schema = self._file.register_schema(
            name=IMAGE_TYPE, encoding="ros2msg", data=IMAGE_MSGDEF.encode()
        )
        if metadata is not None:
            self.add_metadata("vslearn", metadata)
        self._closed = False

    def add_metadata(self, name: str, values: dict[str, Any]) -> None:
        """MCAP metadata maps str to str: non-strings are stored as JSON text."""
        self._file.add_metadata(
            name,
            {k: v if isinstance(v, str) else json.dumps(_jsonable(v)) for k, v in values.items()},
        )

    def _channel(self, topic: str, encoding: str, schema_id: int) -> int:
        if topic not in self._channels:
            self._channels[topic] = self._file.register_channel(topic, encoding, schema_id)
            self._sequence[topic] = 0
        return self._channels[topic]

    def _json_channel(self, topic: str) -> int:
        kind = schema_kind(topic)
        if kind not in self._json_schemas:
            schema = JSON_SCHEMAS[kind]
            self._json_schemas[kind] = self._file.register_schema(
                name=schema["title"], encoding="jsonschema", data=json.dumps(schema).encode()
            )
        return self._channel(topic, "json", self._json_schemas[kind])

    def _add(self, topic: str, channel_id: int, t_ns: int, payload: bytes) -> None:
        seq = self._sequence[topic]
        self._sequence[topic] = seq + 1
        self._file.add_message(channel_id, seq, int(t_ns), payload)

    def write_json(self, topic: str, t_ns: int, obj: Any) -> None:
        """Any JSON-able object (numpy values, non-finite floats as null, keys as str)."""
        payload = _REFERENCE_JSON.encode(_jsonable(obj)).encode()
        self.write_json_payload(topic, t_ns, payload)

    def write_json_payload(self, topic: str, t_ns: int, payload: bytes) -> None:
        """A JSON message already encoded (:func:`json_payload`): the per-step path."""
        channel = self._channels.get(topic)
        if channel is None:
            channel = self._json_channel(topic)
        seq = self._sequence[topic]  # as _add, inlined: this runs six times a step
        self._sequence[topic] = seq + 1
        self._file.add_message(channel, seq, int(t_ns), payload)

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
        self._add(topic, channel, t_ns, _image_encoder()(msg))

    def close(self) -> Path:
        if not self._closed:
            self._file.finish()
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
