"""``vslearn info FOLDER``: one line per log, then the totals; an image folder stays one input."""

from __future__ import annotations

import json
from pathlib import Path

from tests.helpers.foreign_bags import write_foreign_bag

SAMPLE_LOGS = Path(__file__).resolve().parents[2] / "sample_logs"


def test_a_folder_of_our_logs_one_line_each_then_totals(cli):
    code, out, err = cli("info", SAMPLE_LOGS)
    assert code == 0, err
    lines = out.strip().splitlines()
    logs = sorted(SAMPLE_LOGS.glob("*.mcap"))
    assert len(lines) == len(logs) + 1
    for line, log in zip(lines, logs, strict=False):
        assert line.startswith(f"{log}: mcap, ") and "/shooter/camera/image" in line
    assert lines[-1].startswith(f"{SAMPLE_LOGS}: {len(logs)} logs ({len(logs)} mcap)")


def test_a_folder_of_bags_json_and_a_damaged_one(tmp_path, cli, real_data):
    code, out, err = cli("info", real_data / "rosbag1")
    assert code == 0, err
    assert out.strip().splitlines()[-1].startswith(f"{real_data / 'rosbag1'}: 3 logs (3 ros1 bag)")
    folder = tmp_path / "bags"
    folder.mkdir()
    t1 = write_foreign_bag(folder / "a.bag", "ros1", seconds=0.5)
    t2 = write_foreign_bag(folder / "b_ros2", "ros2", seconds=0.5)
    code, out, err = cli("info", folder, "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert doc["kind"] == "folder of logs" and doc["kinds"] == {"ros1 bag": 1, "ros2 bag": 1}
    assert [f["path"] for f in doc["files"]] == [str(t1["path"]), str(t2["path"])]
    assert all(f["image_topics"] == ["/my/cam"] for f in doc["files"])
    assert doc["messages"] == sum(f["messages"] for f in doc["files"])
    (folder / "c.mcap").write_bytes(b"not an mcap at all")
    code, out, err = cli("info", folder)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "c.mcap" in err
    assert f"{folder / 'c.mcap'}: unreadable: " in out and "1 unreadable" in out


def test_an_image_folder_stays_an_image_folder_and_an_empty_one_is_bad_input(
    tmp_path, cli, real_data
):
    code, out, _ = cli("info", real_data / "robocup-msl")
    assert code == 0 and out.splitlines()[0].endswith(": image folder")
    code, _, err = cli("info", tmp_path)
    assert code == 2 and "folder holds no logs, bags or image files" in err
