"""`vslearn extract` on real recordings: RoboCup MSL frames (msl profile) and ROS1 bags."""

from __future__ import annotations

import numpy as np
import pytest

from vslearn.logs.readers import open_log
from vslearn.logs.tables import read_feature_table
from vslearn.stages.extract import ExtractConfig, extract


def test_msl_ball_centre_inside_the_labelled_box(real_data, tmp_path):
    """The image folder goes through the whole pipeline; rows are frames in file-name order."""
    folder = real_data / "robocup-msl"
    out = tmp_path / "msl.parquet"
    summary = extract(ExtractConfig(colors="msl"), [folder], out)
    table = read_feature_table(out)
    files = open_log(folder).files
    assert summary["rows"] == len(files) == 48
    cx = table.column("ball_cx").to_numpy(zero_copy_only=False)
    cy = table.column("ball_cy").to_numpy(zero_copy_only=False)
    seen = table.column("ball_visible").to_numpy(zero_copy_only=False)
    steps = table.column("step").to_numpy(zero_copy_only=False)
    hits = with_ball = false_alarms = without_ball = 0
    for i, step in enumerate(steps):
        labels = np.loadtxt(files[step].with_suffix(".txt"), ndmin=2)
        balls = labels[labels[:, 0] == 0]
        if len(balls):
            with_ball += 1
            hits += bool(seen[i]) and any(
                abs(cx[i] - bx * 608) <= bw * 608 / 2 and abs(cy[i] - by * 800) <= bh * 800 / 2
                for _, bx, by, bw, bh in balls
            )
        else:
            without_ball += 1
            false_alarms += bool(seen[i])
    assert with_ball == 42 and without_ball == 6
    # issue 4: must be >= 70% (target 90%); measured 35/42 = 83%, 1 detection in the 6 ball-less frames
    assert hits / with_ball >= 0.70
    assert false_alarms <= 2


@pytest.mark.parametrize("name", ["aruco_images.bag", "aruco_marker.bag", "fiducial_board_611.bag"])
def test_each_ros1_bag_is_read(real_data, tmp_path, cli, name):
    bag = real_data / "rosbag1" / name
    out = tmp_path / "bag.parquet"
    code, stdout, err = cli("extract", bag, "--out", out)
    assert code == 0, err
    table = read_feature_table(out)
    assert table.num_rows == 1  # one CompressedImage (JPEG) per bag
    observer = table.column("observer")[0].as_py()
    assert (
        "image/compressed" in observer and table.column("t")[0].as_py() > 1e9
    )  # ROS time, seconds
