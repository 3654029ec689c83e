"""Round trips through the one reader interface: MCAP (ours), ROS2 bags, ROS1 bags, image folders."""

from __future__ import annotations

import numpy as np
import pytest

from vslearn.errors import BadInput
from vslearn.logs.mcap_writer import McapLogWriter
from vslearn.logs.readers import find_inputs, open_log


def _frames(n=3, h=12, w=16, seed=0):
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, size=(h, w, 3), dtype=np.uint8) for _ in range(n)]


def test_mcap_round_trip_images_and_json_bit_exact(tmp_path):
    frames = _frames()
    path = tmp_path / "ep.mcap"
    with McapLogWriter(path, metadata={"seed": 7, "profile": "sim", "image_size": [16, 12]}) as w:
        for i, frame in enumerate(frames):
            t = i * 100_000_000
            w.write_image("/shooter/camera/image", t, frame, frame_id="shooter_camera")
            w.write_json("/shooter/cmd", t, {"v": 1, "phi": -1})
            w.write_json("/episode", t, {"episode": 0, "step": i, "event": "", "done": i == 2})
    log = open_log(path)
    topics = {t.name: t for t in log.topics()}
    assert topics["/shooter/camera/image"].msgtype == "sensor_msgs/msg/Image"
    assert topics["/shooter/camera/image"].count == 3
    assert topics["/shooter/cmd"].msgtype == "json"
    assert log.metadata()["vslearn"]["seed"] == "7"
    images = [m for m in log.messages(topics=["/shooter/camera/image"])]
    assert [m.t_ns for m in images] == [0, 100_000_000, 200_000_000]
    for got, want in zip(images, frames, strict=True):
        assert got.data.dtype == np.uint8
        np.testing.assert_array_equal(got.data, want)
    cmds = [m.data for m in log.messages(topics=["/shooter/cmd"])]
    assert cmds == [{"v": 1, "phi": -1}] * 3
    assert log.time_range_ns() == (0, 200_000_000)


def test_mcap_image_schema_is_the_ros2_definition(tmp_path):
    from mcap.reader import make_reader

    path = tmp_path / "ep.mcap"
    with McapLogWriter(path) as w:
        w.write_image("/passer/camera/image", 0, _frames(1)[0])
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    (schema,) = [s for s in summary.schemas.values() if s.encoding == "ros2msg"]
    assert schema.name == "sensor_msgs/msg/Image"
    assert b"MSG: std_msgs/Header" in schema.data and b"uint8[] data" in schema.data
    (chunk,) = summary.chunk_indexes
    assert chunk.compression == "zstd"


def test_writer_leaves_nothing_on_failure(tmp_path):
    path = tmp_path / "ep.mcap"
    with pytest.raises(ValueError):
        with McapLogWriter(path) as w:
            w.write_image("/x", 0, np.zeros((4, 4), np.uint8))  # not rgb
    assert list(tmp_path.iterdir()) == []


def _rosbags_image(typestore, frame, fmt="raw"):
    Header = typestore.types["std_msgs/msg/Header"]
    Time = typestore.types["builtin_interfaces/msg/Time"]
    header = Header(stamp=Time(sec=1, nanosec=5), frame_id="cam")
    if fmt == "raw":
        Image = typestore.types["sensor_msgs/msg/Image"]
        h, w = frame.shape[:2]
        return "sensor_msgs/msg/Image", Image(
            header=header,
            height=h,
            width=w,
            encoding="bgr8",
            is_bigendian=0,
            step=w * 3,
            data=frame[:, :, ::-1].reshape(-1).copy(),
        )
    import cv2

    Compressed = typestore.types["sensor_msgs/msg/CompressedImage"]
    ok, png = cv2.imencode(".png", frame[:, :, ::-1])
    return "sensor_msgs/msg/CompressedImage", Compressed(
        header=header, format="png", data=png.reshape(-1)
    )


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_ros2_bag_round_trip(tmp_path, storage):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    typestore = get_typestore(Stores.ROS2_HUMBLE)
    frames = _frames(2)
    bag = tmp_path / "bag"
    plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
    with Writer(bag, version=9, storage_plugin=plugin) as writer:
        conns = {}
        for i, frame in enumerate(frames):
            for fmt, topic in (("raw", "/cam/image_raw"), ("png", "/cam/image/compressed")):
                msgtype, msg = _rosbags_image(typestore, frame, fmt)
                if topic not in conns:
                    conns[topic] = writer.add_connection(topic, msgtype, typestore=typestore)
                writer.write(conns[topic], 1_000 + i, typestore.serialize_cdr(msg, msgtype))
    log = open_log(bag)
    assert log.kind == "ros2 bag"
    assert {t.name: t.count for t in log.topics()} == {
        "/cam/image_raw": 2,
        "/cam/image/compressed": 2,
    }
    for topic in ("/cam/image_raw", "/cam/image/compressed"):
        got = [m.data for m in log.messages(topics=[topic])]
        for g, want in zip(got, frames, strict=True):
            np.testing.assert_array_equal(g, want)
    assert find_inputs([tmp_path]) == [bag]


def test_ros1_bag_round_trip(tmp_path):
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    typestore = get_typestore(Stores.ROS1_NOETIC)
    frames = _frames(3)
    path = tmp_path / "cam.bag"
    with Writer(path) as writer:
        Image = typestore.types["sensor_msgs/msg/Image"]
        Header = typestore.types["std_msgs/msg/Header"]
        Time = typestore.types["builtin_interfaces/msg/Time"]
        conn = writer.add_connection("/camera/image", "sensor_msgs/msg/Image", typestore=typestore)
        for i, frame in enumerate(frames):
            h, w = frame.shape[:2]
            msg = Image(
                header=Header(seq=i, stamp=Time(sec=i, nanosec=0), frame_id="cam"),
                height=h,
                width=w,
                encoding="rgb8",
                is_bigendian=0,
                step=w * 3,
                data=frame.reshape(-1).copy(),
            )
            writer.write(
                conn, (i + 1) * 1_000_000, typestore.serialize_ros1(msg, "sensor_msgs/msg/Image")
            )
    log = open_log(path)
    assert log.kind == "ros1 bag"
    got = list(log.messages())
    assert [m.t_ns for m in got] == [1_000_000, 2_000_000, 3_000_000]
    for g, want in zip(got, frames, strict=True):
        np.testing.assert_array_equal(g.data, want)


def test_image_folder_in_file_name_order(tmp_path):
    import cv2

    frames = _frames(3)
    for name, frame in zip(["b.png", "a.png", "c.png"], frames, strict=True):
        cv2.imwrite(str(tmp_path / name), frame[:, :, ::-1])
    log = open_log(tmp_path)
    got = list(log.messages())
    order = [frames[1], frames[0], frames[2]]
    for g, want in zip(got, order, strict=True):
        np.testing.assert_array_equal(g.data, want)
    assert [m.t_ns for m in got] == [0, 100_000_000, 200_000_000]


def test_real_ros1_bags_decode_their_jpeg(real_data):
    sizes = {}
    for bag in sorted((real_data / "rosbag1").glob("*.bag")):
        log = open_log(bag)
        images = [m for m in log.messages() if m.is_image]
        assert len(images) == 1
        sizes[bag.name] = images[0].data.shape
    assert sizes == {
        "aruco_images.bag": (960, 1280, 3),
        "aruco_marker.bag": (720, 1280, 3),
        "fiducial_board_611.bag": (720, 1280, 3),
    }


@pytest.mark.parametrize(
    "content", [b"", b"hello world, not a log", b"\x89MCAP0\r\n" + b"\x00" * 40]
)
def test_garbage_named_mcap_is_bad_input(tmp_path, content):
    path = tmp_path / "x.mcap"
    path.write_bytes(content)
    with pytest.raises(BadInput, match="x.mcap"):
        open_log(path)


def test_empty_folder_is_bad_input(tmp_path):
    with pytest.raises(BadInput, match="no"):
        find_inputs([tmp_path])
    with pytest.raises(BadInput):
        open_log(tmp_path)
