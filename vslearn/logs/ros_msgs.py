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
