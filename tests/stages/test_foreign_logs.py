"""`vslearn extract` on logs vslearn did not write: commands from standard messages (zero-order
hold), rewards from a topic, episodes by gap or topic, and the bad inputs of these options."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.helpers.foreign_bags import held_truth, reward_truth, write_foreign_bag
from vslearn.errors import VslearnError
from vslearn.logs.mcap_writer import McapLogWriter
from vslearn.logs.tables import FEATURE_COLUMNS, read_feature_table, table_inputs
from vslearn.stages.configs import ExtractConfig, parse_fields, parse_topic_observers
from vslearn.stages.extract import extract, held

FOREIGN = ["--camera-topic", "/my/cam=robot", "--command-topic", "/my/cmd_vel"]
FOREIGN += ["--reward-topic", "/my/reward"]


def _bag(tmp_path, kind, **kw):
    path = tmp_path / ("f.bag" if kind == "ros1" else "f_ros2")
    return write_foreign_bag(path, kind, **kw)


def _columns(path):
    table = read_feature_table(path)
    return table, {
        c: np.asarray(table.column(c).to_pylist(), dtype=object) for c in table.column_names
    }


def _floats(values):
    return np.asarray([np.nan if v is None else v for v in values], np.float64)


@pytest.mark.parametrize("kind, image", [("ros1", "raw"), ("ros2", "png")])
def test_a_foreign_bag_end_to_end(tmp_path, cli, kind, image):
    truth = _bag(tmp_path, kind, seconds=3.0, seed=3, image=image)
    out = tmp_path / "t.parquet"
    code, stdout, err = cli("extract", truth["path"], *FOREIGN, "--out", out)
    assert code == 0, err
    table, c = _columns(out)
    n = len(truth["frame_t"])
    assert table.num_rows == n and set(c["observer"]) == {"robot"}
    assert table.column_names == FEATURE_COLUMNS + ["cmd_linear_x", "cmd_angular_z"]
    assert table_inputs(table) == ["cmd_linear_x", "cmd_angular_z"]
    sources = json.loads(table.schema.metadata[b"vslearn.input_sources"])
    assert sources == {
        "cmd_linear_x": "/my/cmd_vel linear.x",
        "cmd_angular_z": "/my/cmd_vel angular.z",
    }
    np.testing.assert_array_equal(_floats(c["t"]), np.asarray(truth["frame_t"]) / 1e9)
    # the zero-order hold of the Twists, exactly; NaN before the first command
    got = np.stack([_floats(c["cmd_linear_x"]), _floats(c["cmd_angular_z"])], axis=1)
    np.testing.assert_array_equal(got, truth["held"])
    first = int(np.argmax(~np.isnan(truth["held"][:, 0])))
    assert first > 0 and np.isnan(got[:first]).all() and not np.isnan(got[first:]).any()
    # a few frames by hand: the last Twist at or before the frame
    for k in (first, first + 1, n // 2, n - 1):
        j = max(i for i, t in enumerate(truth["cmd_t"]) if t <= truth["frame_t"][k])
        assert tuple(got[k]) == truth["cmd"][j]
    np.testing.assert_array_equal(_floats(c["reward"]), truth["frame_reward"])
    assert _floats(c["reward"]).sum() == sum(
        r
        for t, r in zip(truth["reward_t"], truth["reward"], strict=True)
        if t <= truth["frame_t"][-1]
    )
    assert set(c["episode"]) == {0} and list(c["step"]) == list(range(n))
    assert set(c["u_v"]) == {0} and set(c["u_phi"]) == {0}
    # the vision sees the ball where it was drawn, and the law links it to the commands
    cx, cy = _floats(c["ball_cx"]), _floats(c["ball_cy"])
    assert np.abs(cx - truth["cx"]).max() < 0.3 and np.abs(cy - truth["cy"]).max() < 0.3
    ok = ~np.isnan(got[:-1, 0])
    np.testing.assert_allclose(np.diff(cx)[ok], 8 * got[:-1, 0][ok], atol=0.5)
    np.testing.assert_allclose(np.diff(cy)[ok], 5 * got[:-1, 1][ok], atol=0.5)
    assert "1 log(s)" in stdout


@pytest.mark.parametrize("option", [("--episode-gap", "0.5"), ("--episode-topic", "/my/episode")])
def test_episodes_by_time_gap_or_by_topic(tmp_path, cli, option):
    truth = _bag(tmp_path, "ros1", seconds=2.0, seed=1, pause=1.0)
    out = tmp_path / "t.parquet"
    code, _, err = cli(
        "extract", truth["path"], *FOREIGN, *option, "--out", out, "--source", "images"
    )
    assert code == 0, err
    _, c = _columns(out)
    episode = list(c["episode"])
    assert episode == truth["episode"] and set(episode) == {0, 1}
    start = episode.index(1)
    assert list(c["step"]) == list(range(start)) + list(range(len(episode) - start))
    assert not any(c["done"])
    # the hold does not stop at an episode boundary: the last Twist before the pause is held
    np.testing.assert_array_equal(_floats(c["cmd_linear_x"]), truth["held"][:, 0])


def test_command_max_age_marks_old_commands_missing(tmp_path):
    truth = _bag(tmp_path, "ros1", seconds=2.0, seed=2, pause=1.0)
    out = tmp_path / "t.parquet"
    config = ExtractConfig(
        camera_topics={"/my/cam": "robot"},
        command_topics={"/my/cmd_vel": ""},
        command_max_age=0.1,
    )
    extract(config, [truth["path"]], out, executor="local")
    _, c = _columns(out)
    want = held_truth(truth["cmd_t"], truth["cmd"], truth["frame_t"], max_age_s=0.1)
    np.testing.assert_array_equal(_floats(c["cmd_linear_x"]), want[:, 0])
    assert np.isnan(want[:, 0]).sum() > np.isnan(truth["held"][:, 0]).sum()  # some too old
    assert _floats(c["reward"]).tolist() == [0.0] * len(want)  # no reward topic: 0


def _ros2_bag_of(tmp_path, topics):
    """A ROS2 bag (mcap) with a camera and ``topics``: {topic: (msgtype, [(t_ns, msg)])}."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    from tests.helpers.foreign_bags import ball_frame
    from vslearn.logs.ros_msgs import register_extra_types

    store = get_typestore(Stores.ROS2_HUMBLE)
    register_extra_types(store)
    path = tmp_path / "bag"
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        cam = writer.add_connection("/cam", "sensor_msgs/msg/Image", typestore=store)
        for k in range(4):
            rgb = ball_frame(50 + k, 60)
            msg = store.types["sensor_msgs/msg/Image"](
                header=store.types["std_msgs/msg/Header"](
                    stamp=store.types["builtin_interfaces/msg/Time"](sec=k, nanosec=0), frame_id=""
                ),
                height=120,
                width=160,
                encoding="rgb8",
                is_bigendian=0,
                step=480,
                data=rgb.reshape(-1).copy(),
            )
            writer.write(cam, (k + 1) * 10**9, store.serialize_cdr(msg, "sensor_msgs/msg/Image"))
        for topic, (msgtype, items) in topics.items():
            conn = writer.add_connection(topic, msgtype, typestore=store)
            for t, build in items:
                writer.write(conn, t, store.serialize_cdr(build(store.types), msgtype))
    return path


def _header(T, sec=0):
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=0), frame_id=""
    )


def _vec(T, x=0.0, y=0.0, z=0.0):
    return T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)


def _twist_stamped(T, v, w):
    return T["geometry_msgs/msg/TwistStamped"](
        header=_header(T),
        twist=T["geometry_msgs/msg/Twist"](linear=_vec(T, x=v), angular=_vec(T, z=w)),
    )


def _ackermann(T, speed, angle):
    drive = T["ackermann_msgs/msg/AckermannDrive"](
        steering_angle=angle, steering_angle_velocity=0.0, speed=speed, acceleration=0.0, jerk=0.0
    )
    return T["ackermann_msgs/msg/AckermannDriveStamped"](header=_header(T), drive=drive)


def _joy(T, axes):
    return T["sensor_msgs/msg/Joy"](
        header=_header(T), axes=np.asarray(axes, np.float32), buttons=np.asarray([1, 0], np.int32)
    )


def test_twist_stamped_ackermann_and_joy_defaults_and_chosen_fields(tmp_path):
    s = 10**9
    bag = _ros2_bag_of(
        tmp_path,
        {
            "/ts": (
                "geometry_msgs/msg/TwistStamped",
                [(s, lambda T: _twist_stamped(T, 0.5, -0.25))],
            ),
            "/ack": (
                "ackermann_msgs/msg/AckermannDriveStamped",
                [
                    (2 * s + 1, lambda T: _ackermann(T, 1.5, 0.125)),
                    (3 * s + 1, lambda T: _ackermann(T, 2.0, 0.0)),
                ],
            ),
            "/joy": ("sensor_msgs/msg/Joy", [(s // 2, lambda T: _joy(T, [0.25, -1.0, 0.5]))]),
        },
    )
    out = tmp_path / "t.parquet"
    config = ExtractConfig(command_topics={"/ts": "", "/ack": "", "/joy": ""})
    summary = extract(config, [bag], out, executor="local")
    table, c = _columns(out)
    want = [
        "cmd_twist_linear_x",
        "cmd_twist_angular_z",
        "cmd_drive_speed",
        "cmd_drive_steering_angle",
        "cmd_axes_0",
        "cmd_axes_1",
        "cmd_axes_2",
    ]
    assert table_inputs(table) == want == summary["command_columns"]
    assert list(c["observer"]) == ["cam"] * 4  # the only camera's observer
    nan = math.nan
    np.testing.assert_array_equal(_floats(c["cmd_twist_linear_x"]), [0.5] * 4)
    np.testing.assert_array_equal(_floats(c["cmd_drive_speed"]), [nan, nan, 1.5, 2.0])
    np.testing.assert_array_equal(_floats(c["cmd_drive_steering_angle"]), [nan, nan, 0.125, 0.0])
    np.testing.assert_array_equal(_floats(c["cmd_axes_1"]), [-1.0] * 4)
    # chosen fields (for every command topic): an element of an array, a button
    out2 = tmp_path / "t2.parquet"
    config = ExtractConfig(command_topics={"/joy": "cam"}, command_fields=("axes.2", "buttons"))
    extract(config, [bag], out2, executor="local")
    table, c = _columns(out2)
    assert table_inputs(table) == ["cmd_axes_2", "cmd_buttons_0", "cmd_buttons_1"]
    np.testing.assert_array_equal(_floats(c["cmd_axes_2"]), [0.5] * 4)
    np.testing.assert_array_equal(_floats(c["cmd_buttons_0"]), [1.0] * 4)


def test_bad_command_and_reward_topics_are_one_line_naming_file_and_topic(tmp_path, cli):
    truth = _bag(tmp_path, "ros1", seconds=1.0, seed=0)
    bag = truth["path"]
    out = tmp_path / "t.parquet"
    cases = [
        (["--command-topic", "/my/reward"], "/my/reward", "not a command message type"),
        (["--command-topic", "/nope"], "/nope", "no such topic"),
        (
            ["--command-topic", "/my/cmd_vel", "--command-fields", "linear.q"],
            "linear.q",
            "has: x, y, z",
        ),
        (
            ["--command-topic", "/my/cmd_vel", "--command-fields", "twist.linear.x"],
            "/my/cmd_vel",
            "no field twist",
        ),
        (
            ["--command-topic", "/my/cmd_vel", "--command-fields", "linear"],
            "/my/cmd_vel",
            "not a number",
        ),
        (["--reward-topic", "/my/cmd_vel"], "/my/cmd_vel", "not a reward message type"),
        (["--episode-topic", "/nope"], "/nope", "no such topic"),
        (["--command-topic", "/my/cmd_vel=pilot"], "/my/cmd_vel", "no camera of observer pilot"),
    ]
    for args, topic, problem in cases:
        code, _, err = cli("extract", bag, "--out", out, *args)
        line = err.strip()
        assert code == 2 and len(line.splitlines()) == 1, (args, err)
        assert str(bag) in line and topic in line and problem in line, (args, line)
        assert not out.exists()
    code, _, err = cli("extract", bag, "--out", out, "--command-fields", "a")
    assert code == 2 and "--command-fields needs --command-topic" in err
    code, _, err = cli(
        "extract", bag, "--out", out, "--command-topic", "/my/cmd_vel", "--episode-gap", "0"
    )
    assert code == 2 and "--episode-gap" in err


def _own_log(path, steps=4):
    """Two observers' logged features and vslearn's own JSON commands."""
    with McapLogWriter(path, metadata={"episode": 7}) as w:
        for k in range(steps):
            for role in ("shooter", "passer"):
                w.write_json(f"/{role}/camera/features", k * 100, {"ball": {"visible": False}})
            w.write_json("/shooter/cmd", k * 100, {"v": 1, "phi": -1 if k % 2 else 1, "note": "x"})
    return path


def test_own_logs_are_unchanged_and_their_json_commands_can_be_read_too(tmp_path, cli):
    log = _own_log(tmp_path / "own.mcap")
    out = tmp_path / "own.parquet"
    extract(ExtractConfig(source="features"), [log], out, executor="local")
    table = read_feature_table(out)
    assert table.column_names == FEATURE_COLUMNS
    # no metadata beyond the digest every table vslearn writes carries (docs/formats.md)
    assert set(table.schema.metadata) == {b"vslearn.schema_digest"}
    assert table_inputs(table) == ["u_v", "u_phi"]
    # several cameras: a command topic without =OBSERVER names the choice
    code, _, err = cli(
        "extract", log, "--source", "features", "--out", out, "--command-topic", "/shooter/cmd"
    )
    assert code == 2 and "passer, shooter" in err and "/shooter/cmd=OBSERVER" in err
    out2 = tmp_path / "own2.parquet"
    config = ExtractConfig(source="features", command_topics={"/shooter/cmd": "shooter"})
    extract(config, [log], out2, executor="local")
    table, c = _columns(out2)
    assert table_inputs(table) == ["cmd_v", "cmd_phi"]  # the JSON command's numeric keys
    shooter = c["observer"] == "shooter"
    assert list(c["u_v"][shooter]) == [1] * 4 and table.schema.field("u_v").type == "int8"
    np.testing.assert_array_equal(_floats(c["cmd_phi"][shooter]), [1.0, -1.0, 1.0, -1.0])
    assert np.isnan(_floats(c["cmd_phi"][~shooter])).all()  # the passer has no such commands
    assert set(c["episode"]) == {7}


_times = st.lists(st.integers(0, 60), max_size=12)


@settings(max_examples=30, deadline=None)
@given(
    frames=st.lists(st.integers(0, 60), min_size=1, max_size=12),
    cmds=st.lists(st.tuples(st.integers(0, 60), st.floats(-5, 5, allow_nan=False)), max_size=12),
    rewards=st.lists(st.tuples(st.integers(0, 60), st.sampled_from([-1.0, 0.5, 2.0])), max_size=12),
    max_age=st.one_of(st.none(), st.integers(0, 20)),
)
def test_zero_order_hold_and_reward_sums_against_brute_force(
    tmp_path_factory, frames, cmds, rewards, max_age
):
    """Random frame, command and reward times (equal times included), through a whole extract."""
    path = tmp_path_factory.mktemp("zoh") / "z.mcap"
    frames = sorted(set(frames))
    unit = 10**6  # ns per tick: max_age in ticks -> seconds
    with McapLogWriter(path) as w:
        events = [(t, 1, "f", None) for t in frames]
        events += [(t, 0, "c", v) for t, v in cmds] + [(t, 2, "r", r) for t, r in rewards]
        for t, _, kind, v in sorted(events, key=lambda e: e[0]):  # stable: file order kept
            if kind == "f":
                w.write_json("/cam/camera/features", t * unit, {"ball": {"visible": False}})
            elif kind == "c":
                w.write_json("/cmd", t * unit, {"speed": v, "flag": True})
            else:
                w.write_json("/reward", t * unit, {"reward": v})
        if not cmds:
            w.write_json("/cmd", 61 * unit, {"speed": 0.0})
        if not rewards:  # after the last frame: dropped
            w.write_json("/reward", 61 * unit, {"reward": 5.0})
    order = sorted(range(len(cmds)), key=lambda i: cmds[i][0])  # the file order of the commands
    cmd_t = [cmds[i][0] * unit for i in order]
    values = [(cmds[i][1],) for i in order]
    if not cmds:
        cmd_t, values = [61 * unit], [(0.0,)]
    config = ExtractConfig(
        source="features",
        command_topics={"/cmd": ""},
        reward_topics={"/reward": ""},
        command_max_age=max_age * unit / 1e9 if max_age else None,
    )
    out = path.with_suffix(".parquet")
    extract(config, [path], out, executor="local")
    _, c = _columns(out)
    frame_t = [t * unit for t in frames]
    want = held_truth(cmd_t, values, frame_t, max_age * unit / 1e9 if max_age else None)
    np.testing.assert_array_equal(_floats(c["cmd_speed"]), want[:, 0])
    r_t = [t * unit for t, _ in rewards]
    np.testing.assert_array_equal(
        _floats(c["reward"]), reward_truth(r_t, [r for _, r in rewards], frame_t)
    )


@given(
    last=st.one_of(st.none(), st.tuples(st.integers(0, 100), st.tuples(st.floats(-9, 9)))),
    t=st.integers(0, 100),
    max_age=st.one_of(st.none(), st.integers(0, 50)),
)
def test_held_is_the_last_command_unless_later_or_too_old(last, t, max_age):
    got = held(last, t, max_age, 1)
    fresh = last is not None and last[0] <= t and (max_age is None or t - last[0] <= max_age)
    assert got == last[1] if fresh else math.isnan(got[0])


@pytest.mark.parametrize(
    "specs, want",
    [
        (["/a"], {"/a": ""}),
        (["/a=shooter", "/b"], {"/a": "shooter", "/b": ""}),
        ({"/a": None}, {"/a": ""}),
        ("/x=y", {"/x": "y"}),
    ],
)
def test_topic_observer_parsing(specs, want):
    assert parse_topic_observers(specs, "--command-topic") == want


def test_field_and_option_parsing():
    assert parse_fields("linear.x, angular.z") == ("linear.x", "angular.z")
    assert parse_fields(["axes.0"]) == ("axes.0",)
    for bad in ("", "a..b", ",", "a."):
        with pytest.raises(VslearnError):
            parse_fields(bad)
    with pytest.raises(VslearnError):
        parse_topic_observers(["/a="], "--reward-topic")
    with pytest.raises(VslearnError):
        ExtractConfig(command_topics={"/a": ""}, command_max_age=-1.0)
