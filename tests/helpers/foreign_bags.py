"""Synthetic "foreign" robot logs: a ROS1 bag or a ROS2 bag (mcap storage) written with rosbags
and standard messages only, without any vslearn metadata or topic.

A camera (``sensor_msgs/msg/Image`` rgb8, or ``CompressedImage`` png) at ``frame_hz`` films an
orange ball (the ``sim`` colour profile's ball, on the field green) whose image position follows
the commands by a known linear law::

    cx[k+1] = cx[k] + GAIN_X * linear.x   (the Twist held at frame k: the last at or before it)
    cy[k+1] = cy[k] + GAIN_Y * angular.z

for consecutive frames k, k+1 of one episode (the ball rests until the first command). The
commands are ``geometry_msgs/msg/Twist`` at ``cmd_hz`` starting ``cmd_start`` s after the
first frame (the frames before have no command), chosen at random with a pull towards the image
centre so that the ball stays inside the image. Rewards are ``std_msgs/msg/Float32`` at
``reward_hz`` (multiples of 0.25: exact in float32, so sums are exact). With ``pause`` the
recording stops for that many seconds half-way (no frames, commands or rewards) and the
second half starts again from the centre: a second episode for ``--episode-gap``; a
``std_msgs/msg/Empty`` on ``/my/episode`` marks the start of each half.

``write_foreign_bag`` returns the truth as a dict (see its docstring) so that tests of extract,
identify and train can check what they read.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from tests.helpers.drawing import fill
from vslearn.contract_colors import CONTRACT_RGB

GAIN_X = 8.0  # pixels per frame per unit of linear.x
GAIN_Y = 5.0  # pixels per frame per unit of angular.z
RADIUS = 6.0
T0_NS = 1_700_000_000 * 10**9  # a ROS-like wall-clock start
CAMERA_TOPIC = "/my/cam"
CMD_TOPIC = "/my/cmd_vel"
REWARD_TOPIC = "/my/reward"
EPISODE_TOPIC = "/my/episode"


def ball_frame(cx: float, cy: float, width: int = 160, height: int = 120) -> np.ndarray:
    """An RGB frame: the ball (radius RADIUS) centred at (cx, cy) on the field colour."""
    img = np.full((height, width, 3), CONTRACT_RGB["field"], np.uint8)
    a = np.arange(64) * 2 * np.pi / 64
    ring = np.stack([cx + RADIUS * np.cos(a), cy + RADIUS * np.sin(a)], axis=1)
    fill(img, ring, CONTRACT_RGB["ball"])
    return img


def held_truth(cmd_t: list[int], values: list, frame_t: list[int], max_age_s=None) -> np.ndarray:
    """Brute-force zero-order hold: per frame the last command at or before it (the last
    written among equal times), NaN before the first or when older than ``max_age_s``."""
    size = len(values[0]) if values else 1
    out = np.full((len(frame_t), size), np.nan)
    for k, t in enumerate(frame_t):
        earlier = [j for j, tc in enumerate(cmd_t) if tc <= t]
        if not earlier:
            continue
        j = max(earlier, key=lambda i: (cmd_t[i], i))
        if max_age_s is not None and t - cmd_t[j] > round(max_age_s * 1e9):
            continue
        out[k] = values[j]
    return out


def reward_truth(reward_t: list[int], rewards: list[float], frame_t: list[int]) -> np.ndarray:
    """Per frame the sum of the rewards after the previous frame and at or before it."""
    out = np.zeros(len(frame_t))
    for k, t in enumerate(frame_t):
        lo = frame_t[k - 1] if k else -math.inf
        out[k] = sum(r for tr, r in zip(reward_t, rewards, strict=True) if lo < tr <= t)
    return out


def _plan(seconds, seed, frame_hz, cmd_hz, reward_hz, cmd_start, pause, width, height):
    """Times and values of everything the bag holds (pure numpy, no rosbags)."""
    rng = np.random.default_rng(seed)
    halves = (
        [(0.0, seconds)]
        if not pause
        else [(0.0, seconds / 2), (seconds / 2 + pause, seconds + pause)]
    )
    frame_t, episode, cmd_t, reward_t, reward, marks = [], [], [], [], [], []
    for e, (a, b) in enumerate(halves):
        marks.append(T0_NS + int(round(a * 1e9)))
        n = int(round((b - a) * frame_hz))
        jitter = rng.integers(-3_000_000, 3_000_001, n)  # +-3 ms
        jitter[0] = 0
        frame_t += [T0_NS + int(round((a + k / frame_hz) * 1e9)) + int(jitter[k]) for k in range(n)]
        episode += [e] * n
        m = int((b - a - cmd_start) * cmd_hz)
        cmd_t += [T0_NS + int(round((a + cmd_start + j / cmd_hz) * 1e9)) for j in range(m)]
        r = int((b - a) * reward_hz)
        reward_t += [T0_NS + int(round((a + 0.013 + j / reward_hz) * 1e9)) for j in range(r)]
        reward += list(rng.choice([-0.5, 0.0, 0.25, 1.0], r))
    # simulate in time order: a command's value pulls the ball towards the centre
    cx = np.empty(len(frame_t))
    cy = np.empty(len(frame_t))
    values: list[tuple[float, float]] = []
    j = 0
    last = None
    for k, t in enumerate(frame_t):
        if k == 0 or episode[k] != episode[k - 1]:
            cx[k], cy[k] = width / 2 + 0.3, height / 2 + 0.6
            last = None
        else:
            if last is not None:
                cx[k] = cx[k - 1] + GAIN_X * last[0]
                cy[k] = cy[k - 1] + GAIN_Y * last[1]
            else:
                cx[k], cy[k] = cx[k - 1], cy[k - 1]
        while j < len(cmd_t) and cmd_t[j] <= t:
            pull_x = (width / 2 - cx[k]) / (width / 2 - 2 * RADIUS)
            pull_y = (height / 2 - cy[k]) / (height / 2 - 2 * RADIUS)
            vx = float(np.clip(0.9 * rng.uniform(-1, 1) + 0.6 * pull_x, -1, 1))
            vz = float(np.clip(0.9 * rng.uniform(-1, 1) + 0.6 * pull_y, -1, 1))
            values.append((round(vx, 3), round(vz, 3)))
            j += 1
        last = values[j - 1] if j else None  # the command held at frame k
    while j < len(cmd_t):  # commands after the last frame
        values.append((0.0, 0.0))
        j += 1
    return {
        "frame_t": frame_t,
        "episode": episode,
        "cx": cx,
        "cy": cy,
        "cmd_t": cmd_t,
        "cmd": values,
        "reward_t": reward_t,
        "reward": [float(r) for r in reward],
        "episode_marks": marks,
    }


def write_foreign_bag(
    path,
    kind: str = "ros1",
    seconds: float = 3.0,
    seed: int = 0,
    *,
    frame_hz: float = 10.0,
    cmd_hz: float = 7.0,
    reward_hz: float = 13.0,
    cmd_start: float = 0.25,
    pause: float | None = None,
    image: str = "raw",
    width: int = 160,
    height: int = 120,
) -> dict:
    """Write a ROS1 bag (``kind="ros1"``, ``path`` a .bag file) or a ROS2 bag (``"ros2"``, mcap
    storage, ``path`` a folder); return the truth:

    ``path``, ``kind``, the topics (``camera_topic``, ``cmd_topic``, ``reward_topic``,
    ``episode_topic``), ``frame_t`` (ns, per frame), ``t`` (s), ``cx``, ``cy`` (the ball centre
    per frame, pixels), ``episode`` (per frame: 0, or 1 after the pause), ``cmd_t`` (ns) and
    ``cmd`` ((linear.x, angular.z) per Twist), ``held`` (frames x 2: the zero-order hold of the
    Twists, NaN before the first), ``reward_t``, ``reward`` (per Float32), ``frame_reward`` (per
    frame: the sum since the previous frame), ``gains`` (GAIN_X, GAIN_Y) and ``law``.
    """
    if kind not in ("ros1", "ros2"):
        raise ValueError(f"kind must be ros1 or ros2, got {kind!r}")
    plan = _plan(seconds, seed, frame_hz, cmd_hz, reward_hz, cmd_start, pause, width, height)
    path = Path(path)
    events = (
        [(t, 0, "mark", None) for t in plan["episode_marks"]]
        + [(t, 1, "cmd", v) for t, v in zip(plan["cmd_t"], plan["cmd"], strict=True)]
        + [(t, 2, "reward", r) for t, r in zip(plan["reward_t"], plan["reward"], strict=True)]
        + [(t, 3, "frame", k) for k, t in enumerate(plan["frame_t"])]
    )
    events.sort(key=lambda e: (e[0], e[1]))
    if kind == "ros1":
        _write_ros1(path, events, plan, image, width, height)
    else:
        _write_ros2(path, events, plan, image, width, height)
    frame_t = plan["frame_t"]
    return {
        "path": path,
        "kind": kind,
        "camera_topic": CAMERA_TOPIC,
        "cmd_topic": CMD_TOPIC,
        "reward_topic": REWARD_TOPIC,
        "episode_topic": EPISODE_TOPIC,
        "frame_t": frame_t,
        "t": [t / 1e9 for t in frame_t],
        "cx": plan["cx"],
        "cy": plan["cy"],
        "episode": plan["episode"],
        "cmd_t": plan["cmd_t"],
        "cmd": plan["cmd"],
        "held": held_truth(plan["cmd_t"], plan["cmd"], frame_t),
        "reward_t": plan["reward_t"],
        "reward": plan["reward"],
        "frame_reward": reward_truth(plan["reward_t"], plan["reward"], frame_t),
        "gains": (GAIN_X, GAIN_Y),
        "law": "cx[k+1] = cx[k] + 8 linear.x, cy[k+1] = cy[k] + 5 angular.z (Twist held at k)",
    }


def _messages(store, ros1: bool, events, plan, image, width, height):
    """(topic, msgtype, t_ns, message) of every event."""
    import cv2

    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    Twist = store.types["geometry_msgs/msg/Twist"]
    Vector3 = store.types["geometry_msgs/msg/Vector3"]
    Float32 = store.types["std_msgs/msg/Float32"]
    Empty = store.types["std_msgs/msg/Empty"]
    for seq, (t, _, what, value) in enumerate(events):
        if what == "mark":
            yield EPISODE_TOPIC, "std_msgs/msg/Empty", t, Empty()
        elif what == "cmd":
            msg = Twist(
                linear=Vector3(x=value[0], y=0.0, z=0.0), angular=Vector3(x=0.0, y=0.0, z=value[1])
            )
            yield CMD_TOPIC, "geometry_msgs/msg/Twist", t, msg
        elif what == "reward":
            yield REWARD_TOPIC, "std_msgs/msg/Float32", t, Float32(data=value)
        else:
            stamp = Time(sec=t // 10**9, nanosec=t % 10**9)
            header = (
                Header(seq=seq, stamp=stamp, frame_id="cam")
                if ros1
                else Header(stamp=stamp, frame_id="cam")
            )
            rgb = ball_frame(plan["cx"][value], plan["cy"][value], width, height)
            if image == "raw":
                msg = store.types["sensor_msgs/msg/Image"](
                    header=header,
                    height=height,
                    width=width,
                    encoding="rgb8",
                    is_bigendian=0,
                    step=width * 3,
                    data=rgb.reshape(-1).copy(),
                )
                yield CAMERA_TOPIC, "sensor_msgs/msg/Image", t, msg
            else:
                data = cv2.imencode(".png", np.ascontiguousarray(rgb[:, :, ::-1]))[1].reshape(-1)
                msg = store.types["sensor_msgs/msg/CompressedImage"](
                    header=header, format="png", data=data
                )
                yield CAMERA_TOPIC, "sensor_msgs/msg/CompressedImage", t, msg


def _write_ros1(path, events, plan, image, width, height):
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    with Writer(path) as writer:
        conns = {}
        for topic, msgtype, t, msg in _messages(store, True, events, plan, image, width, height):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=store)
            writer.write(conns[topic], t, store.serialize_ros1(msg, msgtype))


def _write_ros2(path, events, plan, image, width, height):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {}
        for topic, msgtype, t, msg in _messages(store, False, events, plan, image, width, height):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=store)
            writer.write(conns[topic], t, store.serialize_cdr(msg, msgtype))
