"""`vslearn identify` on logs vslearn did not write: the inputs are the table's command
columns (``vslearn.inputs``), any observer and target by name, and a folder of foreign bags
given straight to identify extracts them from their images.

The truth (tests/helpers/foreign_bags.py): the ball's image position integrates the held
Twist, cx[k+1] = cx[k] + 8 linear.x, cy[k+1] = cy[k] + 5 angular.z, and nothing else moves
(radius 6 px). So the system from (cmd_linear_x, cmd_angular_z) to the ball's four columns has
order 2 (one integrator per image axis; ball_area and ball_r are constant up to noise), and
with no process noise the one-step prediction error of cx is, at best, the vision's own
measurement error e = measured cx - drawn cx (the state is known exactly from the past, the
frame's own e is not): the noise floor NRMSE is std(e) / std(cx). A finite past (l) averages
the past errors imperfectly, so the error lies between that floor and sqrt(2) times it (the
last-frame predictor cx[k] + 8 u[k] has error e[k+1] - e[k]).
"""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pytest

from tests.helpers.foreign_bags import write_foreign_bag
from vslearn.logs.tables import BALL_FEATURES, read_feature_table, write_table_atomic

EXTRACT = ["--camera-topic", "/my/cam=robot", "--command-topic", "/my/cmd_vel"]
SECONDS = 40.0
#: the one-step NRMSE must be within this factor of the noise floor: sqrt(2) is the
#: last-frame predictor's, and the model's A, B, C are estimated from 400 frames (measured:
#: 1.44 and 1.44 times the floor for cx and cy at seed 11, 1.59 and 1.23 at seed 12)
FACTOR = 2.0


def _name(kind: str, stem: str) -> str:
    return f"{stem}.bag" if kind == "ros1" else stem


@pytest.fixture(scope="module", params=["ros1", "ros2"])
def foreign(request, tmp_path_factory):
    """A training bag (in a folder of its own) and a held-out bag, of each kind."""
    kind = request.param
    root = tmp_path_factory.mktemp(f"foreign_{kind}")
    (root / "bags").mkdir()
    (root / "held").mkdir()
    seed = {"ros1": 11, "ros2": 12}[kind]
    train = write_foreign_bag(root / "bags" / _name(kind, "a"), kind, SECONDS, seed)
    held = write_foreign_bag(root / "held" / _name(kind, "b"), kind, SECONDS, seed + 10)
    return root, train, held


def _noise_floor(table, truth) -> dict[str, float]:
    """std(measured - drawn) / std(measured) per image axis, over the frames with a command."""
    ok = np.isfinite(np.asarray(truth["held"])[:, 0])
    out = {}
    for column, key in (("ball_cx", "cx"), ("ball_cy", "cy")):
        y = table.column(column).to_numpy()
        e = y - np.asarray(truth[key])
        out[column] = float(e[ok].std() / y[ok].std())
    return out


def test_a_foreign_bag_extracted_then_identified_and_the_folder_given_straight(
    foreign, cli, tmp_path, monkeypatch
):
    monkeypatch.delenv("VSLEARN_QUIET")  # the log lines are part of what is checked
    root, train, held = foreign
    t, v = tmp_path / "t.parquet", tmp_path / "v.parquet"
    for bag, table in ((train, t), (held, v)):
        code, _, err = cli("extract", bag["path"], *EXTRACT, "--out", table, "--workers", "1")
        assert code == 0, err
    # 1. the table: no option names the inputs, the observer or the target
    m = tmp_path / "m"
    args = ["--workers", "1", "--json"]
    code, out, err = cli("identify", t, "--out", m, "--validate", v, *args)
    assert code == 0, err
    result = json.loads(out)
    # goal and the other robot are never seen: skipped, and said so
    assert [(r["observer"], r["target"]) for r in result["models"]] == [("robot", "ball")]
    assert "robot/goal: skipped" in err and "robot/robot: skipped" in err
    model = json.loads((m / "robot_ball.json").read_text())
    assert model["inputs"] == ["cmd_linear_x", "cmd_angular_z"]
    assert model["outputs"] == BALL_FEATURES
    assert model["n"] == 2, model["search"]  # one integrator per image axis
    # the windows before the first command are not missing samples: the series starts there
    assert model["n_windows_dropped"] == 0
    # 2. the folder of bags straight to identify (the held-out bag too): the same model
    m2 = tmp_path / "m2"
    code, out2, err = cli(
        "identify", root / "bags", *EXTRACT, "--out", m2, "--validate", root / "held", *args
    )
    assert code == 0, err
    assert "--source images" in err
    assert (m2 / "robot_ball.json").read_bytes() == (m / "robot_ball.json").read_bytes()
    same = [{k: v for k, v in r.items() if k != "source"} for r in result["validation"]]
    assert [
        {k: v for k, v in r.items() if k != "source"} for r in json.loads(out2)["validation"]
    ] == same
    # 3. the one-step error on the held-out bag, against the noise floor
    report = result["validation"][0]
    nrmse = dict(zip(report["outputs"], report["one_step_nrmse"], strict=True))
    floor = _noise_floor(read_feature_table(v), held)
    for column in ("ball_cx", "ball_cy"):
        assert 0.8 * floor[column] < nrmse[column] < FACTOR * floor[column], (nrmse, floor)
    # the free run starts after the frames without a command (an integrator's free run
    # drifts, so only that it runs is checked)
    assert np.isfinite(report["free_run_nrmse"]).all()


def test_targets_model_inputs_and_unknown_commands_split_the_windows(foreign, cli, tmp_path):
    """--targets names a foreign observer; --model-inputs any columns; a stretch of unknown
    commands (NaN) in the middle is never inside a window."""
    _, train, _ = foreign
    t = tmp_path / "t.parquet"
    code, _, err = cli("extract", train["path"], *EXTRACT, "--out", t, "--workers", "1")
    assert code == 0, err
    table = read_feature_table(t)
    x = table.column("cmd_linear_x").to_numpy().copy()
    x[150:160] = np.nan  # the command link dropped for a second
    table = table.set_column(table.column_names.index("cmd_linear_x"), "cmd_linear_x", pa.array(x))
    gap = write_table_atomic(table, tmp_path / "gap.parquet")
    fixed = ["--l", "2", "--n", "2", "--workers", "1"]
    code, _, err = cli("identify", gap, "--out", tmp_path / "a", "--targets", "robot:ball", *fixed)
    assert code == 0, err
    model = json.loads((tmp_path / "a" / "robot_ball.json").read_text())
    finite = np.isfinite(x) & np.isfinite(table.column("cmd_angular_z").to_numpy())
    runs, length = [], 0
    for ok in list(finite) + [False]:
        if ok:
            length += 1
        elif length:
            runs.append(length)
            length = 0
    assert len(runs) == 2
    assert model["n_windows"] == sum(r - 4 + 1 for r in runs)  # l + k = 4 rows per window
    assert model["n_windows_dropped"] == 0
    # --model-inputs: one command column only; '*' for every observer
    code, _, err = cli(
        "identify",
        t,
        "--out",
        tmp_path / "b",
        "--targets",
        "*:ball",
        "--model-inputs",
        "cmd_linear_x",
        *fixed,
    )
    assert code == 0, err
    assert json.loads((tmp_path / "b" / "robot_ball.json").read_text())["inputs"] == [
        "cmd_linear_x"
    ]
    # bad choices: one line naming what there is
    for extra, message in (
        (["--targets", "shooter:ball"], "no observer shooter in the table (its observers: robot)"),
        (["--targets", "robot:marker"], "unknown target 'marker' for observer robot"),
        (["--model-inputs", "cmd_linear_y"], "model inputs cmd_linear_y: no such column"),
        (["--model-inputs", "ball_cx", "--targets", "robot:ball"], "cannot be a model input"),
        (["--camera-topic", "/my/cam=robot"], "--camera-topic: options for logs"),
    ):
        code, _, err = cli("identify", t, "--out", tmp_path / "c", *fixed, *extra)
        assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
        assert not (tmp_path / "c").exists()


def test_logs_identify_cannot_read_alone_say_which_extract_command_to_run(cli, tmp_path):
    """No command topic: the error names --command-topic and the extract command."""
    folder = tmp_path / "bags"
    folder.mkdir()
    bag = write_foreign_bag(folder / "a.bag", "ros1", seconds=2.0)
    code, _, err = cli("identify", folder, "--out", tmp_path / "m")
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "--command-topic" in err and "/my/cmd_vel" in err
    assert f"`vslearn extract {bag['path']} --camera-topic /my/cam=NAME" in err
    assert not (tmp_path / "m").exists()
    # --source features on a log without vslearn's feature topics: extract's own message
    code, _, err = cli(
        "identify", folder, *EXTRACT, "--source", "features", "--out", tmp_path / "m"
    )
    assert code == 2 and "camera feature topics" in err and "--source images" in err, err
