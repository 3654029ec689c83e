"""`vslearn extract`: our MCAP logs, foreign topics, image folders, joins, parallel runs, bad input."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.helpers.drawing import fill
from vslearn.errors import BadInput, VslearnError
from vslearn.logs.mcap_writer import McapLogWriter
from vslearn.logs.tables import FEATURE_COLUMNS, read_feature_table
from vslearn.stages import extract as extract_mod
from vslearn.stages.extract import ExtractConfig, default_observer, extract, parse_camera_topics
from vslearn.vision.colors import CONTRACT_RGB

W, H = 160, 120
STEP_NS = 100_000_000


def scene(step: int, observer: str):
    """A frame and its geometry: the ball moves right one pixel per step; goal and robot still."""
    img = np.full((H, W, 3), CONTRACT_RGB["field"], np.uint8)
    goal = np.array([[40.3, 10.2], [110.6, 10.2], [110.6, 40.7], [40.3, 40.7]])
    robot = np.array([[120.2, 60.4], [140.7, 60.4], [140.7, 90.1], [120.2, 90.1]])
    other = "passer" if observer == "shooter" else "shooter"
    fill(img, goal, CONTRACT_RGB["goal"])
    fill(img, robot, CONTRACT_RGB[other])
    cx, cy, r = 20.3 + step, 80.6, 6.0
    a = np.arange(64) * 2 * np.pi / 64
    fill(img, np.stack([cx + r * np.cos(a), cy + r * np.sin(a)], axis=1), CONTRACT_RGB["ball"])
    features = {
        "ball": {"visible": True, "area": math.pi * r * r, "cx": cx, "cy": cy, "r": r},
        "goal": {
            "visible": True,
            "area": 70.3 * 30.5,
            "cx": 75.45,
            "cy": 25.45,
            **{
                k: float(v)
                for i, (x, y) in enumerate(goal, 1)
                for k, v in ((f"x{i}", x), (f"y{i}", y))
            },
        },
        "robot": {"visible": False}
        if step % 2
        else {
            "visible": True,
            "area": 20.5 * 29.7,
            "cx": 130.45,
            "cy": 75.25,
            "h": 29.7,
            "w": 20.5,
        },
    }
    return img, features


def write_log(path, steps=6, episode=3, images=True, cmd_every=1, features=True):
    """One of our episodes: per step images, features, commands and the /episode record, same t."""
    with McapLogWriter(path, metadata={"profile": "test", "episode": episode}) as w:
        for k in range(steps):
            t = k * STEP_NS
            for role in ("shooter", "passer"):
                img, feats = scene(k, role)
                if images:
                    w.write_image(f"/{role}/camera/image", t, img, frame_id=f"{role}_camera")
                if features:
                    w.write_json(f"/{role}/camera/features", t, feats)
            if k % cmd_every == 0:
                w.write_json("/shooter/cmd", t, {"v": 1, "phi": -1 if k % 2 else 1})
                w.write_json("/passer/cmd", t, {"v": -1, "phi": 0})
            w.write_json(
                "/episode",
                t,
                {
                    "episode": episode,
                    "step": k,
                    "event": "goal" if k == steps - 1 else "",
                    "reward_shooter": 1.0 if k == steps - 1 else 0.0,
                    "reward_passer": -0.3 if k == 2 else 0.0,
                    "done": k == steps - 1,
                },
            )
    return path


def _rows(path):
    table = read_feature_table(path)
    return table, {c: table.column(c).to_pylist() for c in table.column_names}


def test_our_log_images_one_row_per_observer_per_step(tmp_path, cli):
    log = write_log(tmp_path / "ep.mcap", steps=6, cmd_every=2)
    out = tmp_path / "features.parquet"
    code, stdout, err = cli("extract", log, "--out", out)
    assert code == 0, err
    assert "12 rows from 1 log(s)" in stdout
    table, c = _rows(out)
    assert table.column_names[: len(FEATURE_COLUMNS)] == FEATURE_COLUMNS
    assert sorted(zip(c["observer"], c["step"], strict=True)) == [
        (o, k) for o in ("passer", "shooter") for k in range(6)
    ]
    assert set(c["episode"]) == {3} and set(c["log"]) == {str(log)}
    shooter = {
        k: i
        for i, (o, k) in enumerate(zip(c["observer"], c["step"], strict=True))
        if o == "shooter"
    }
    passer = {
        k: i for i, (o, k) in enumerate(zip(c["observer"], c["step"], strict=True)) if o == "passer"
    }
    # commands every second step: the latest at or before the frame
    assert [c["u_phi"][shooter[k]] for k in range(6)] == [1, 1, 1, 1, 1, 1]
    assert [c["u_v"][passer[k]] for k in range(6)] == [-1] * 6
    assert [c["t"][shooter[k]] for k in range(6)] == pytest.approx([0.1 * k for k in range(6)])
    # rewards per role, event and done of the step
    assert c["reward"][shooter[5]] == 1.0 and c["reward"][passer[5]] == 0.0
    assert c["reward"][passer[2]] == pytest.approx(-0.3) and c["reward"][shooter[2]] == 0.0
    assert c["event"][shooter[5]] == "goal" and c["done"][passer[5]] and not c["done"][passer[4]]
    # the vision found what was drawn
    for k in range(6):
        i = shooter[k]
        assert c["ball_visible"][i] and abs(c["ball_cx"][i] - (20.3 + k)) < 0.3
        assert c["goal_visible"][i] and abs(c["goal_cx"][i] - 75.45) < 0.6
        assert c["robot_visible"][i] and abs(c["robot_w"][i] - 20.5) <= 1.5


def test_features_source_is_the_logged_geometry(tmp_path):
    log = write_log(tmp_path / "ep.mcap", steps=4, images=False)
    out = tmp_path / "f.parquet"
    summary = extract(ExtractConfig(source="features"), [log], out)
    assert summary["rows"] == 8 and summary["colors"] is None and summary["source"] == "features"
    _, c = _rows(out)
    for i, (obs, k) in enumerate(zip(c["observer"], c["step"], strict=True)):
        _, feats = scene(k, obs)
        assert c["ball_cx"][i] == feats["ball"]["cx"]
        assert c["robot_visible"][i] == (k % 2 == 0)
        if not c["robot_visible"][i]:
            assert math.isnan(c["robot_area"][i]) and math.isnan(c["robot_w"][i])
    # a log without images cannot be read for pixels: one clear line, exit 2
    with pytest.raises(BadInput, match="no camera image topics.*try --source features"):
        extract(ExtractConfig(), [log], tmp_path / "g.parquet")
    assert not (tmp_path / "g.parquet").exists()


def test_images_and_features_agree(tmp_path):
    log = write_log(tmp_path / "ep.mcap", steps=5)
    extract(ExtractConfig(), [log], tmp_path / "img.parquet")
    extract(ExtractConfig(source="features"), [log], tmp_path / "geo.parquet")
    _, a = _rows(tmp_path / "img.parquet")
    _, b = _rows(tmp_path / "geo.parquet")
    assert list(zip(a["observer"], a["step"], strict=True)) == list(
        zip(b["observer"], b["step"], strict=True)
    )
    err = np.hypot(np.subtract(a["ball_cx"], b["ball_cx"]), np.subtract(a["ball_cy"], b["ball_cy"]))
    assert np.median(err) < 0.3
    assert (
        np.median(np.abs(np.subtract(a["ball_area"], b["ball_area"])) / np.array(b["ball_area"]))
        < 0.08
    )


def test_foreign_topic_mapping_and_multiple_logs_in_input_order(tmp_path, cli):
    for name, shift in (("b_first.mcap", 0), ("a_second.mcap", 30)):
        with McapLogWriter(tmp_path / name, metadata={"episode": 4}) as w:
            for k in range(3):
                img, _ = scene(k + shift, "shooter")
                w.write_image("/front_cam/image_raw", 1_700_000_000_000_000_000 + k * STEP_NS, img)
    out = tmp_path / "t.parquet"
    code, stdout, err = cli(
        "extract",
        tmp_path / "b_first.mcap",
        tmp_path / "a_second.mcap",
        "--out",
        out,
        "--camera-topic",
        "/front_cam/image_raw=shooter",
        "--workers",
        "2",
        "--json",
    )
    assert code == 0, err
    _, c = _rows(out)
    assert c["log"] == [str(tmp_path / "b_first.mcap")] * 3 + [str(tmp_path / "a_second.mcap")] * 3
    assert set(c["observer"]) == {"shooter"} and c["step"] == [0, 1, 2] * 2
    assert set(c["episode"]) == {4}  # no /episode records: the vslearn metadata record
    assert c["ball_cx"][3] - c["ball_cx"][0] == pytest.approx(30, abs=0.3)
    assert set(c["u_v"]) == {0} and set(c["reward"]) == {
        0.0
    }  # a foreign log has no commands or rewards
    # without the mapping the topic name is the observer
    summary = extract(ExtractConfig(), [tmp_path / "b_first.mcap"], tmp_path / "u.parquet")
    assert summary["observers"] == ["front_cam/image_raw"]


def test_image_folder_frames_in_file_name_order(tmp_path):
    folder = tmp_path / "frames"
    folder.mkdir()
    for k in (2, 0, 1):
        img, _ = scene(k * 10, "shooter")
        cv2.imwrite(str(folder / f"img_{k:03d}.png"), img[:, :, ::-1])
    out = tmp_path / "f.parquet"
    summary = extract(ExtractConfig(camera_topics={"/image": "passer"}), [folder], out)
    _, c = _rows(out)
    assert summary["logs"] == 1 and c["step"] == [0, 1, 2] and set(c["observer"]) == {"passer"}
    assert np.diff(c["ball_cx"]) == pytest.approx([10, 10], abs=0.3)
    assert extract(ExtractConfig(), [folder], tmp_path / "g.parquet")["observers"] == ["camera"]


def test_streamed_in_batches_gives_the_same_table(tmp_path, monkeypatch):
    log = write_log(tmp_path / "ep.mcap", steps=10)
    extract(ExtractConfig(), [log], tmp_path / "one.parquet")
    monkeypatch.setattr(extract_mod, "BATCH_ROWS", 3)
    extract(ExtractConfig(), [log], tmp_path / "many.parquet")
    assert pq.ParquetFile(tmp_path / "many.parquet").num_row_groups >= 7
    assert_same_table(tmp_path / "many.parquet", tmp_path / "one.parquet")


def assert_same_table(path_a, path_b):
    """Same columns and values, NaN equal to NaN."""
    a, b = read_feature_table(path_a), read_feature_table(path_b)
    assert a.column_names == b.column_names and a.num_rows == b.num_rows
    for name in a.column_names:
        x, y = (
            a.column(name).to_numpy(zero_copy_only=False),
            b.column(name).to_numpy(zero_copy_only=False),
        )
        if x.dtype.kind == "f":
            np.testing.assert_array_equal(x, y)  # treats NaN == NaN
        else:
            assert list(x) == list(y), name


def test_parallel_run_equals_serial_run(tmp_path):
    from vslearn.parallel import get_executor

    logs = [write_log(tmp_path / f"ep{i}.mcap", steps=3 + i, episode=i) for i in range(3)]
    extract(
        ExtractConfig(),
        logs,
        tmp_path / "serial.parquet",
        executor=get_executor("local", workers=1),
    )
    extract(ExtractConfig(), logs, tmp_path / "parallel.parquet", executor="local")
    assert_same_table(tmp_path / "serial.parquet", tmp_path / "parallel.parquet")
    episodes = read_feature_table(tmp_path / "parallel.parquet").column("episode").to_pylist()
    assert episodes == [0] * 6 + [1] * 8 + [2] * 10  # input order kept


def test_bad_inputs_one_line_exit_2_no_partial_output_and_skip_bad(tmp_path, cli):
    good = write_log(tmp_path / "good.mcap", steps=3)
    data = good.read_bytes()
    (tmp_path / "truncated.mcap").write_bytes(data[: len(data) // 2])
    (tmp_path / "garbage.mcap").write_bytes(b"not an mcap file at all")
    out = tmp_path / "out.parquet"
    for bad in ("truncated.mcap", "garbage.mcap", "missing.mcap"):
        code, stdout, err = cli("extract", good, tmp_path / bad, "--out", out)
        assert code == 2 and bad in err and len(err.strip().splitlines()) == 1, err
        assert not out.exists() and not list(tmp_path.glob(".out.parquet*"))
    code, stdout, err = cli(
        "extract",
        good,
        tmp_path / "truncated.mcap",
        tmp_path / "garbage.mcap",
        tmp_path / "missing.mcap",
        "--out",
        out,
        "--skip-bad",
        "--json",
    )
    assert code == 0, err
    import json

    summary = json.loads(stdout)
    assert summary["skipped"] == 3 and summary["logs"] == 1 and summary["rows"] == 6
    assert {s["path"] for s in summary["skipped_files"]} == {
        str(tmp_path / n) for n in ("truncated.mcap", "garbage.mcap", "missing.mcap")
    }
    assert read_feature_table(out).num_rows == 6
    # every input bad: still an error, even with --skip-bad
    code, _, err = cli(
        "extract", tmp_path / "garbage.mcap", "--out", tmp_path / "x.parquet", "--skip-bad"
    )
    assert code == 2 and "none of the 1 input(s)" in err


def test_missing_topics_and_unknown_encodings(tmp_path, cli):
    log = write_log(tmp_path / "ep.mcap", steps=2)
    code, _, err = cli(
        "extract", log, "--out", tmp_path / "o.parquet", "--camera-topic", "/nope/image=shooter"
    )
    assert code == 2 and "missing topic(s) /nope/image" in err
    from mcap_ros2._dynamic import serialize_dynamic

    from vslearn.logs.ros_msgs import IMAGE_MSGDEF, IMAGE_TYPE

    weird = tmp_path / "weird.mcap"
    with McapLogWriter(
        weird
    ) as w:  # an Image channel whose frames are in an encoding we cannot read
        encode = serialize_dynamic(IMAGE_TYPE, IMAGE_MSGDEF)[IMAGE_TYPE]
        channel = w._channel("/cam/image", "cdr", w._image_schema)
        payload = encode(
            {
                "header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "c"},
                "height": 2,
                "width": 2,
                "encoding": "yuv444_planar",
                "is_bigendian": 0,
                "step": 6,
                "data": bytes(12),
            }
        )
        w._add("/cam/image", channel, 0, payload)
    code, _, err = cli("extract", weird, "--out", tmp_path / "o.parquet")
    assert code == 2 and "unsupported image encoding 'yuv444_planar'" in err and str(weird) in err
    assert not (tmp_path / "o.parquet").exists()


def test_usage_errors(tmp_path, cli):
    log = write_log(tmp_path / "ep.mcap", steps=1)
    for args, message in (
        (("--source", "pixels"), "unknown --source 'pixels'"),
        (("--camera-topic", "no-equals-sign"), "expected TOPIC=OBSERVER"),
        (("--colors", "nope"), "unknown colour profile 'nope'"),
    ):
        code, _, err = cli("extract", log, "--out", tmp_path / "o.parquet", *args)
        assert code == 2 and message in err, err
    code, _, err = cli("extract", log, "--out", tmp_path / "o.csv")
    assert code == 2 and ".parquet" in err
    with pytest.raises(VslearnError):
        extract(ExtractConfig(), [], tmp_path / "o.parquet")


def test_user_colour_file_applies(tmp_path):
    log = write_log(tmp_path / "ep.mcap", steps=2)
    colours = tmp_path / "ball_only.toml"
    colours.write_text("[ball]\nhsv_min = [0, 120, 60]\nhsv_max = [26, 255, 255]\n")
    summary = extract(ExtractConfig(colors=str(colours)), [log], tmp_path / "o.parquet")
    assert summary["colors"] == "ball_only"
    assert summary["visible"] == {"ball": 1.0, "goal": 0.0, "robot": 0.0}


@given(
    topic=st.text(st.characters(blacklist_characters="=\n"), min_size=1).filter(str.strip),
    observer=st.text(st.characters(blacklist_characters="=\n"), min_size=1).filter(str.strip),
)
def test_camera_topic_parsing(topic, observer):
    assert parse_camera_topics([f"{topic}={observer}"]) == {topic.strip(): observer.strip()}
    assert parse_camera_topics(None) is None


def test_default_observers():
    assert default_observer("/shooter/camera/image") == "shooter"
    assert default_observer("/image") == "camera"
    assert default_observer("raspicam_node/image/compressed") == "raspicam_node/image/compressed"


def test_ros2_bag_raw_bgr8_and_compressed_png_topics(tmp_path, cli):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    Image, Compressed = (
        store.types["sensor_msgs/msg/Image"],
        store.types["sensor_msgs/msg/CompressedImage"],
    )
    Header, Time = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    bag = tmp_path / "bag"
    with Writer(bag, version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        raw = writer.add_connection("/front/image_raw", "sensor_msgs/msg/Image", typestore=store)
        png = writer.add_connection(
            "/back/image/compressed", "sensor_msgs/msg/CompressedImage", typestore=store
        )
        for k in range(3):
            img, _ = scene(5 * k, "shooter")
            header = Header(stamp=Time(sec=k, nanosec=0), frame_id="cam")
            bgr = np.ascontiguousarray(img[:, :, ::-1])
            msg = Image(
                header=header,
                height=H,
                width=W,
                encoding="bgr8",
                is_bigendian=0,
                step=W * 3,
                data=bgr.reshape(-1),
            )
            writer.write(raw, (k + 1) * STEP_NS, store.serialize_cdr(msg, "sensor_msgs/msg/Image"))
            data = cv2.imencode(".png", bgr)[1].reshape(-1)
            writer.write(
                png,
                (k + 1) * STEP_NS,
                store.serialize_cdr(
                    Compressed(header=header, format="png", data=data),
                    "sensor_msgs/msg/CompressedImage",
                ),
            )
    out = tmp_path / "o.parquet"
    code, _, err = cli(
        "extract",
        tmp_path,
        "--out",
        out,
        "--camera-topic",
        "/front/image_raw=shooter",
        "--camera-topic",
        "/back/image/compressed=passer",
    )
    assert code == 0, err
    _, c = _rows(out)
    assert sorted(c["observer"]) == ["passer"] * 3 + ["shooter"] * 3
    by = {(o, s): i for i, (o, s) in enumerate(zip(c["observer"], c["step"], strict=True))}
    for k in range(3):
        for observer in ("shooter", "passer"):  # the same pixels through both encodings
            assert abs(c["ball_cx"][by[observer, k]] - (20.3 + 5 * k)) < 0.3


@settings(max_examples=25, deadline=None)
@given(
    frames=st.lists(st.integers(0, 50), min_size=1, max_size=12),
    cmds=st.lists(st.tuples(st.integers(0, 50), st.sampled_from([-1, 0, 1])), max_size=12),
)
def test_command_is_the_latest_at_or_before_each_frame(tmp_path_factory, frames, cmds):
    """The join by time against a brute-force reference, equal timestamps included."""
    path = tmp_path_factory.mktemp("join") / "j.mcap"
    frames = sorted(frames)
    with McapLogWriter(path) as w:
        for t in frames:
            w.write_json("/shooter/camera/features", t, {"ball": {"visible": False}})
        for t, v in cmds:
            w.write_json("/shooter/cmd", t, {"v": v, "phi": 0})
    out = path.with_suffix(".parquet")
    extract(ExtractConfig(source="features"), [path], out, executor="local")
    got = read_feature_table(out).column("u_v").to_pylist()
    expected = []
    for t in frames:
        earlier = [(tc, i, v) for i, (tc, v) in enumerate(cmds) if tc <= t]
        # among equal times the file order (write order) decides: the last written wins
        expected.append(max(earlier)[2] if earlier else 0)
    assert got == expected


_num = st.floats(-1e4, 1e4, allow_nan=False)


@given(
    ball=st.one_of(
        st.just({"visible": False}),
        st.fixed_dictionaries(
            {"visible": st.just(True), "area": _num, "cx": _num, "cy": _num, "r": _num}
        ),
    ),
    robot=st.one_of(
        st.just({"visible": False}),
        st.fixed_dictionaries(
            {"visible": st.just(True), "area": _num, "cx": _num, "cy": _num, "h": _num, "w": _num}
        ),
    ),
    goal_visible=st.booleans(),
    corners=st.lists(_num, min_size=11, max_size=11),
)
def test_logged_features_become_the_same_columns_as_the_foundation_converter(
    ball, robot, goal_visible, corners
):
    from vslearn.feature_rows import TARGET_KEYS, features_to_row

    goal = dict(zip(TARGET_KEYS["goal"], corners, strict=True)) if goal_visible else {}
    feats = {"ball": ball, "goal": {"visible": goal_visible, **goal}, "robot": robot}
    vec = extract_mod.features_vector(feats)
    row = features_to_row(feats)
    np.testing.assert_array_equal(vec, [row[c] for c in extract_mod.VECTOR_COLUMNS])
