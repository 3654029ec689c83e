"""Bad data through the commands: every case of tests/helpers/bad_data.py is exit 2, exactly
one stderr line naming the file, and nothing written to --out; a read-only --out likewise
for every command."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from tests.helpers.bad_data import (
    LOG_CASES,
    TABLE_CASES,
    bad_log,
    bad_table,
    collected_log,
    extracted_table,
)

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    root = tmp_path_factory.mktemp("corpus")
    log = collected_log(root / "valid")
    table = extracted_table(log, root / "valid.parquet")
    return {
        "root": root,
        "log": log,
        "table": table,
        # the huge frame first: info reads only the first frame of a topic
        "logs": {c: bad_log(log, root / f"{c}.mcap", c, index=0) for c in LOG_CASES},
        "tables": {c: bad_table(table, root / f"{c}.parquet", c) for c in TABLE_CASES},
    }


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """Models, a table they fit, and a shooter policy trained on it (briefly)."""
    from tests.helpers.rl import train_role, write_feature_table, write_role_models

    root = tmp_path_factory.mktemp("trained")
    models = root / "models"
    write_role_models(models, "passer", l=2)
    write_role_models(models, "shooter", l=1)
    data = write_feature_table(root / "f.parquet", "shooter")
    train_role(models, "shooter", root / "policy", env="log", data=data, episodes=2)
    return {"root": root, "models": models, "data": data, "policy": root / "policy"}


def one_line(err: str, *needles) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("vslearn: error: "), err
    for needle in needles:
        assert str(needle) in lines[0], (needle, err)
    return lines[0]


def nothing_in(folder: Path) -> None:
    assert not folder.exists() or not any(folder.iterdir()), sorted(folder.iterdir())


# --------------------------------------------------------------------------- logs
@pytest.mark.parametrize("case", list(LOG_CASES))
def test_extract_a_bad_log(corpus, cli, tmp_path, case):
    path = corpus["logs"][case]
    out = tmp_path / "out"
    code, _, err = cli("extract", path, "--out", out / "t.parquet")
    assert code == 2
    line = one_line(err, path, LOG_CASES[case].needle)
    if LOG_CASES[case].bad_frame:
        assert "/shooter/camera/image at t=1767225600.000000000 s: " in line  # the frame's time
    nothing_in(out)


@pytest.mark.parametrize("case", [c for c in LOG_CASES if LOG_CASES[c].bad_frame])
def test_extract_skip_bad_skips_and_counts_the_bad_frame(corpus, cli, tmp_path, case):
    import pyarrow.parquet as pq

    valid = tmp_path / "valid.parquet"
    assert cli("extract", corpus["log"], "--out", valid, "--json")[0] == 0
    out = tmp_path / "t.parquet"
    code, stdout, err = cli("extract", corpus["logs"][case], "--out", out, "--skip-bad", "--json")
    assert code == 0, err
    summary = json.loads(stdout)
    assert summary["skipped_frames"] == 1 and summary["skipped"] == 0
    (item,) = summary["skipped_frame_files"]
    assert item["frames"] == 1 and LOG_CASES[case].needle in item["first"]
    assert summary["rows"] == pq.read_metadata(valid).num_rows - 1


@pytest.mark.parametrize("case", ["huge_png", "huge_jpeg", "huge_raw", "non_cdr"])
def test_info_refuses_before_decoding(corpus, cli, case):
    path = corpus["logs"][case]
    code, _, err = cli("info", path)
    assert code == 2
    one_line(err, path, LOG_CASES[case].needle)


def test_identify_on_logs_names_the_log_not_its_temporary_table(corpus, cli, tmp_path):
    out = tmp_path / "models"
    for path in (corpus["logs"]["huge_png"], corpus["log"]):  # a bad frame; too short to fit
        code, _, err = cli("identify", path, "--out", out)
        assert code == 2
        line = one_line(err, f"vslearn: error: {path}: ")
        assert "vslearn-identify-" not in line and tempfile.gettempdir() + "/vslearn" not in line
        nothing_in(out)


# --------------------------------------------------------------------------- tables
@pytest.mark.parametrize("case", list(TABLE_CASES))
@pytest.mark.parametrize("command", ["identify", "train", "act"])
def test_a_bad_table(corpus, trained, cli, tmp_path, case, command):
    path = corpus["tables"][case]
    column, needle = TABLE_CASES[case]
    out = tmp_path / "out"
    args = {
        "identify": ["identify", path, "--out", out],
        "train": ["train", "--role", "shooter", "--models", trained["models"], "--env", "log"]
        + ["--data", path, "--episodes", "2", "--out", out],
        "act": ["act", path, "--policy", trained["policy"], "--out", out / "act.parquet"],
    }[command]
    code, _, err = cli(*args)
    assert code == 2
    one_line(err, f"{path}: column {column}: ", needle)
    nothing_in(out)


def test_the_bins_error_names_the_model_file(trained, cli, tmp_path):
    out = tmp_path / "out"
    code, _, err = cli(
        "train", "--role", "shooter", "--models", trained["models"], "--env", "log", "--data",
        trained["data"], "--episodes", "2", "--bins", "100000", "--out", out,
    )  # fmt: skip
    assert code == 2
    one_line(err, trained["models"] / "shooter_ball.json", "cannot place the bins")
    nothing_in(out)


# --------------------------------------------------------------------------- read-only --out
def _commands(inputs: Path) -> dict[str, list[str]]:
    """The cheapest run of every command, its --out left off (added per command)."""
    m, p, f = inputs / "models", inputs / "policy", inputs / "f.parquet"
    tiny = ["--world", "real", "--trials", "12", "--eval-trials", "2", "--select-trials", "0"]
    tiny += ["--task-trials", "0", "--relearn-episodes", "2", "--workers", "1"]
    return {
        "collect": ["collect", "--episodes", "1", "--steps", "3"],
        "extract": ["extract", str(inputs / "valid.mcap"), "--source", "features"],
        "identify": ["identify", str(f)],
        "train": ["train", "--role", "shooter", "--models", str(m), "--env", "log"]
        + ["--data", str(f), "--episodes", "2"],
        "evaluate": ["evaluate", "--trials", "2", "--workers", "1"],
        "transfer": ["transfer", "--models", str(m), "--passer", str(p), "--shooter", str(p)]
        + tiny,
        "act": ["act", str(f), "--policy", str(p)],
        "pipeline": ["pipeline", "--budget", "smoke", "--workers", "1"],
    }


@pytest.fixture(scope="module")
def readonly(corpus, trained):
    """A world-readable folder with the inputs and a read-only ``ro/``; as root (whom
    permissions do not stop) the commands run as user nobody."""
    work = Path(tempfile.mkdtemp(prefix="vslearn-ro-"))
    try:
        os.chmod(work, 0o755)
        for name in ("models", "policy"):
            shutil.copytree(trained["root"] / name, work / name)
        shutil.copy(trained["data"], work / "f.parquet")
        shutil.copy(corpus["log"], work / "valid.mcap")
        (work / "mpl").mkdir(mode=0o777)
        os.chmod(work / "mpl", 0o777)
        (work / "ro").mkdir()
        os.chmod(work / "ro", 0o555)
        yield work
    finally:
        os.chmod(work / "ro", 0o755)
        shutil.rmtree(work, ignore_errors=True)


#: run a program as user nobody (root writes anywhere: its permission checks need another user)
AS_NOBODY = ["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups"]


@pytest.mark.slow
@pytest.mark.parametrize(
    "command",
    ["collect", "extract", "identify", "train", "evaluate", "transfer", "act", "pipeline"],
)
def test_a_read_only_out_is_one_line(readonly, cli, command):
    args = _commands(readonly)[command]
    file_out = command in ("extract", "act")
    out = readonly / "ro" / ("x.parquet" if file_out else "x")
    args += ["--out", str(out)]
    if os.geteuid() != 0:
        code, _, err = cli(*args)
    else:
        if shutil.which(AS_NOBODY[0]) is None:
            pytest.skip("running as root without setpriv: permissions cannot be tested")
        env = dict(os.environ, PYTHONPATH=str(ROOT), MPLCONFIGDIR=str(readonly / "mpl"))
        env.update(VSLEARN_QUIET="1", MPLBACKEND="Agg", HOME=str(readonly))
        done = subprocess.run(
            [*AS_NOBODY, sys.executable, "-m", "vslearn", *args],
            cwd=readonly,
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
        code, err = done.returncode, done.stderr
    assert code == 2, err
    line = one_line(err, "cannot write (permission denied)")
    assert f"{out}: " in line or f"{out.parent}: " in line  # the output or its folder
    nothing_in(readonly / "ro")


def test_a_full_disk_is_one_line(corpus, cli, tmp_path, monkeypatch):
    import errno

    import vslearn.logs.artifacts as artifacts

    def full(*args, dir=None, **kw):
        raise OSError(errno.ENOSPC, "No space left on device", str(Path(dir) / ".t.part"))

    monkeypatch.setattr(artifacts.tempfile, "mkstemp", full)
    out = tmp_path / "out"
    code, _, err = cli("extract", corpus["log"], "--source", "features", "--out", out / "t.parquet")
    assert code == 2
    one_line(err, f"{out}: cannot write (no space left on the device)")
    nothing_in(out)


def test_a_bag_whose_yaml_is_broken_is_one_line(cli, tmp_path):
    from tests.helpers.bad_data import bag_with_broken_yaml

    bag = bag_with_broken_yaml(tmp_path / "bag")
    for args in (["info", bag], ["extract", bag, "--out", tmp_path / "out" / "t.parquet"]):
        code, _, err = cli(*args)
        assert code == 2
        one_line(err, f"{bag}: not a readable ROS bag", "Could not load YAML")
    nothing_in(tmp_path / "out")


def test_an_image_folder_with_a_bad_file(corpus, cli, tmp_path):
    from tests.helpers.bad_data import HUGE, image_folder_with_bad_frame

    bad = image_folder_with_bad_frame(corpus["log"], tmp_path / "frames")
    out = tmp_path / "out" / "t.parquet"
    code, _, err = cli("extract", bad.parent, "--out", out)
    assert code == 2
    one_line(err, f"{bad}: image of {HUGE}x{HUGE} pixels is above the bound")
    nothing_in(out.parent)
    code, stdout, err = cli("extract", bad.parent, "--out", out, "--skip-bad", "--json")
    assert code == 0, err
    summary = json.loads(stdout)
    frames = len(list(bad.parent.iterdir()))
    assert summary["skipped_frames"] == 1 and summary["rows"] == frames - 1
    assert str(bad) in summary["skipped_frame_files"][0]["first"]
