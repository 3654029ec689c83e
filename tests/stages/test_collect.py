"""``vslearn collect``: the log contract, determinism, reruns, parallel executors."""

import json

import numpy as np
import pytest

from vslearn.cli import run
from vslearn.feature_rows import TARGET_KEYS
from vslearn.logs.readers import open_log

ROLES = ("shooter", "passer")


def _collect(out, *extra, episodes=2):
    args = [
        "collect",
        "--out",
        str(out),
        "--episodes",
        str(episodes),
        "--steps",
        "12",
        "--seed",
        "3",
        "--workers",
        "1",
        "--json",
        *extra,
    ]
    return run(args)


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    out = tmp_path_factory.mktemp("logs")
    assert _collect(out, "--behaviour", "scripted", "--world", "real") == 0
    return out


def test_one_mcap_per_episode_with_the_contract_topics(logs):
    files = sorted(p.name for p in logs.glob("*.mcap"))
    assert files == ["episode_00000.mcap", "episode_00001.mcap"]
    log = open_log(logs / files[0])
    topics = {t.name: t for t in log.topics()}
    for role in ROLES:
        assert topics[f"/{role}/camera/image"].msgtype == "sensor_msgs/msg/Image"
        assert topics[f"/{role}/camera/image"].encoding == "cdr"
        for kind in ("camera/features", "cmd"):
            assert topics[f"/{role}/{kind}"].encoding == "json"
    assert topics["/world/truth"].encoding == "json" and topics["/episode"].encoding == "json"
    counts = {t.count for t in log.topics()}
    assert len(counts) == 1  # every topic once per step


def test_messages_follow_the_schemas(logs):
    log = open_log(logs / "episode_00000.mcap")
    start = json.loads(log.metadata()["vslearn"]["start_time_ns"])
    steps = []
    for msg in log.messages():
        assert msg.t_ns % 100_000_000 == 0
        if msg.topic.endswith("/camera/image"):
            assert msg.data.shape == (120, 160, 3) and msg.data.dtype == np.uint8
        elif msg.topic.endswith("/camera/features"):
            for target, keys in TARGET_KEYS.items():
                entry = msg.data[target]
                if entry["visible"]:
                    assert set(entry) == {"visible", *keys}
                else:
                    assert entry == {"visible": False}
        elif msg.topic.endswith("/cmd"):
            assert set(msg.data) == {"v", "phi"} and msg.data["v"] in (-1, 0, 1)
        elif msg.topic == "/world/truth":
            assert {"ball", "shooter", "passer"} <= set(msg.data)
        elif msg.topic == "/episode":
            assert set(msg.data) == {
                "episode",
                "step",
                "event",
                "reward_shooter",
                "reward_passer",
                "done",
            }
            assert msg.t_ns == start + msg.data["step"] * 100_000_000
            steps.append(msg.data)
    assert [s["step"] for s in steps] == list(range(len(steps)))
    assert steps[-1]["done"] and not any(s["done"] for s in steps[:-1])


def test_metadata_holds_profile_seed_dt_and_hidden_camera(logs):
    meta = open_log(logs / "episode_00001.mcap").metadata()["vslearn"]
    assert json.loads(meta["seed"]) == 3 and json.loads(meta["dt"]) == 0.1
    assert json.loads(meta["image_size"]) == [160, 120]
    assert meta["profile_name"] == "real"
    cams = json.loads(meta["cameras"])
    assert cams["passer"]["tilt_deg"] == 26.0 and cams["shooter"]["fx"] > 0
    assert json.loads(meta["profile"])["ball"]["mass"] == 0.14


def test_same_seed_same_logs_and_rerun_skips(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    assert _collect(a, "--no-images") == 0
    first = json.loads(capsys.readouterr().out)
    assert _collect(b, "--no-images") == 0
    capsys.readouterr()
    for name in ("episode_00000.mcap", "episode_00001.mcap"):
        assert (a / name).read_bytes() == (b / name).read_bytes()
    stamp = (a / "episode_00000.mcap").stat().st_mtime_ns
    assert _collect(a, "--no-images", episodes=3) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["skipped"] == 2 and again["written"] == 1 and again["episodes"] == 3
    assert (a / "episode_00000.mcap").stat().st_mtime_ns == stamp
    assert again["steps"] > first["steps"]
    # other settings into the same folder: refused, nothing overwritten
    assert _collect(a, "--no-images", "--seed", "4") == 2
    assert "other settings" in capsys.readouterr().err


def test_parallel_workers_give_the_same_logs(tmp_path):
    one, two = tmp_path / "one", tmp_path / "two"
    assert _collect(one, "--no-images", "--behaviour", "random") == 0
    assert (
        run(
            [
                "collect",
                "--out",
                str(two),
                "--episodes",
                "2",
                "--steps",
                "12",
                "--seed",
                "3",
                "--no-images",
                "--behaviour",
                "random",
                "--workers",
                "2",
            ]
        )
        == 0
    )
    for name in ("episode_00000.mcap", "episode_00001.mcap"):
        assert (one / name).read_bytes() == (two / name).read_bytes()


def test_different_episodes_differ(tmp_path):
    assert _collect(tmp_path, "--no-images", "--scenario", "shoot") == 0
    a = [
        m.data for m in open_log(tmp_path / "episode_00000.mcap").messages(topics=["/world/truth"])
    ]
    b = [
        m.data for m in open_log(tmp_path / "episode_00001.mcap").messages(topics=["/world/truth"])
    ]
    assert a[0]["ball"] != b[0]["ball"]


@pytest.mark.parametrize(
    "args, text",
    [
        (["--episodes", "0"], "--episodes"),
        (["--behaviour", "dance"], "unknown behaviour"),
        (["--scenario", "corner"], "unknown scenario"),
        (["--world", "moon"], "unknown world"),
    ],
)
def test_bad_options_exit_2(tmp_path, capsys, args, text):
    assert run(["collect", "--out", str(tmp_path / "x"), *args]) == 2
    assert text in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_dask_executor_matches_local(tmp_path):
    local, dask = tmp_path / "local", tmp_path / "dask"
    assert _collect(local, "--no-images") == 0
    assert (
        run(
            [
                "collect",
                "--out",
                str(dask),
                "--episodes",
                "2",
                "--steps",
                "12",
                "--seed",
                "3",
                "--no-images",
                "--executor",
                "dask",
                "--workers",
                "1",
            ]
        )
        == 0
    )
    assert (local / "episode_00001.mcap").read_bytes() == (dask / "episode_00001.mcap").read_bytes()
