"""``vslearn info`` checks a model or policy file as the other commands read it."""

from __future__ import annotations

import json

from tests.helpers.rl import write_role_models


def test_info_on_a_broken_model_file_is_bad_input_like_train(tmp_path, cli):
    folder = write_role_models(tmp_path / "models", "passer", l=2)
    path = next(iter(sorted(folder.glob("*.json"))))
    code, out, err = cli("info", path)
    assert code == 0 and "vslearn.cva/1" in out, err
    doc = json.loads(path.read_text())
    doc["A"] = doc["A"][:-1]  # one row short: A is no longer n x n
    path.write_text(json.dumps(doc))
    code, out, err = cli("info", path)
    assert code == 2 and str(path) in err and len(err.strip().splitlines()) == 1
    code, _, err2 = cli("train", "--models", folder, "--role", "passer", "--out", tmp_path / "p")
    assert code == 2 and str(path) in err2


def test_info_on_a_foreign_table_names_its_command_columns(cli, tmp_path):
    from tests.helpers.foreign_bags import write_foreign_bag

    truth = write_foreign_bag(tmp_path / "f.bag", "ros1", seconds=3.0, seed=2)
    table = tmp_path / "t.parquet"
    code, _, err = cli(
        "extract", truth["path"], "--camera-topic", "/my/cam=robot",
        "--command-topic", "/my/cmd_vel", "--out", table,
    )  # fmt: skip
    assert code == 0, err
    code, out, err = cli("info", table, "--json")
    assert code == 0, err
    info = json.loads(out)
    assert info["commands"] == ["cmd_linear_x", "cmd_angular_z"]
    assert info["visible"]["ball"] > 0.5
