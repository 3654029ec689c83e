"""Exact ROS 2 message definitions (concatenated form) for the channels vslearn writes.

Foxglove and ros2 tooling decode our image channels from these schemas as they are.
"""

from __future__ import annotations

IMAGE_MSGDEF = """\
# This message contains an uncompressed image
std_msgs/Header header
uint32 height
uint32 width
string encoding
uint8 is_bigendian
uint32 step
uint8[] data
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""

COMPRESSED_IMAGE_MSGDEF = """\
std_msgs/Header header
string format
uint8[] data
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""

IMAGE_TYPE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE_TYPE = "sensor_msgs/msg/CompressedImage"
IMAGE_TYPES = {
    IMAGE_TYPE,
    COMPRESSED_IMAGE_TYPE,
    "sensor_msgs/Image",
    "sensor_msgs/CompressedImage",
}


def normalise_msgtype(msgtype: str) -> str:
    """'sensor_msgs/Image' (ROS1 style) -> 'sensor_msgs/msg/Image'."""
    parts = msgtype.split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return msgtype


# --------------------------------------------------------------------------- commands, rewards
#: ackermann_msgs is not in rosbags' ROS 2 Humble type store: registered from these definitions
#: (ROS1 bags carry their own definitions).
ACKERMANN_MSGDEFS = {
    "ackermann_msgs/msg/AckermannDrive": """\
float32 steering_angle
float32 steering_angle_velocity
float32 speed
float32 acceleration
float32 jerk
""",
    "ackermann_msgs/msg/AckermannDriveStamped": """\
std_msgs/Header header
ackermann_msgs/AckermannDrive drive
""",
}

JSON_TYPE = "json"

#: command message type -> default field paths (None: every numeric field, found in the
#: first message: Joy's axes, a JSON command's numeric top-level keys)
COMMAND_FIELDS: dict[str, tuple[str, ...] | None] = {
    "geometry_msgs/msg/Twist": ("linear.x", "angular.z"),
    "geometry_msgs/msg/TwistStamped": ("twist.linear.x", "twist.angular.z"),
    "ackermann_msgs/msg/AckermannDriveStamped": ("drive.speed", "drive.steering_angle"),
    "ackermann_msgs/msg/AckermannDrive": ("speed", "steering_angle"),
    "sensor_msgs/msg/Joy": ("axes",),
    JSON_TYPE: None,
}

#: reward message types: std_msgs numbers and Bool (field ``data``), JSON with a ``reward`` key
REWARD_TYPES = {
    f"std_msgs/msg/{name}"
    for name in (
        "Float32",
        "Float64",
        "Bool",
        *(f"{s}Int{b}" for s in ("", "U") for b in (8, 16, 32, 64)),
    )
} | {JSON_TYPE}


def register_extra_types(typestore) -> None:
    """Add the message types vslearn reads that ``typestore`` lacks (ackermann_msgs)."""
    from rosbags.typesys import get_types_from_msg

    for name, text in ACKERMANN_MSGDEFS.items():
        if name not in typestore.types:
            typestore.register(get_types_from_msg(text, name))


class FieldError(ValueError):
    """A field path that does not exist, or whose value is not a number."""


def _is_number(value) -> bool:
    import numbers

    import numpy as np

    return isinstance(value, numbers.Real | np.number | np.bool_)


def _children(value) -> list[str]:
    if isinstance(value, dict):
        return [str(k) for k in value]
    fields = getattr(value, "__dataclass_fields__", None) or getattr(value, "__slots__", None)
    if fields:
        return [f for f in fields if not f.startswith("_")]
    return [k for k in getattr(value, "__dict__", {}) if not k.startswith("_")]


def _kind(value) -> str:
    return type(value).__name__.split("__")[-1]


def resolve_field(msg, path: str):
    """The value at ``path`` ("twist.linear.x", "axes.2") in a decoded message or JSON dict."""
    value = msg
    done: list[str] = []
    for part in path.split("."):
        if isinstance(value, dict):
            if part not in value:
                raise FieldError(_no_field(done, part, value))
            value = value[part]
        elif _is_sequence(value):
            try:
                value = value[int(part)]
            except (ValueError, IndexError):
                raise FieldError(
                    f"no field {'.'.join([*done, part])} ({'.'.join(done)} has {len(value)} values)"
                ) from None
        elif part in _children(value):
            value = getattr(value, part)
        else:
            raise FieldError(_no_field(done, part, value))
        done.append(part)
    return value


def _no_field(done: list[str], part: str, value) -> str:
    where = ".".join(done) or "the message"
    names = ", ".join(_children(value)) or "none"
    return f"no field {'.'.join([*done, part])} ({where} has: {names})"


def _is_sequence(value) -> bool:
    import numpy as np

    return isinstance(value, list | tuple | np.ndarray)


def numeric_columns(msg, path: str) -> list[tuple[str, str]]:
    """[(column suffix, element path)] of a field: one for a number, one per element for an
    array of numbers ("axes" -> axes_0, axes_1, ...). FieldError if not numeric."""
    value = resolve_field(msg, path)
    base = path.replace(".", "_")
    if _is_number(value):
        return [(base, path)]
    if _is_sequence(value) and len(value) and all(_is_number(v) for v in value):
        return [(f"{base}_{i}", f"{path}.{i}") for i in range(len(value))]
    kind = "an empty array" if _is_sequence(value) and not len(value) else f"a {_kind(value)}"
    raise FieldError(f"field {path} is not a number (it is {kind})")


def json_numeric_keys(record) -> list[str]:
    """The top-level keys of a JSON command whose values are numbers (not booleans)."""
    if not isinstance(record, dict):
        raise FieldError(f"a JSON command must be an object, got {str(record)[:40]}")
    return [
        str(k) for k, v in record.items() if isinstance(v, int | float) and not isinstance(v, bool)
    ]


def number(msg, path: str) -> float:
    """The float at ``path``; NaN for a JSON key that is absent or null in this message."""
    try:
        value = resolve_field(msg, path)
    except FieldError:
        if isinstance(msg, dict):
            return float("nan")
        raise
    if value is None and isinstance(msg, dict):
        return float("nan")
    if not _is_number(value):
        raise FieldError(f"field {path} is not a number (it is a {_kind(value)})")
    return float(value)
