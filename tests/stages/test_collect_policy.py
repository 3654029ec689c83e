"""``vslearn collect --policy DIR --epsilon E``: a learned passer drives while collecting.

The policy is made by the real chain on a few logged episodes (collect -> extract ->
identify -> train --env log), kept tiny so the test stays fast.
"""

import json

import pytest

from vslearn.cli import run
from vslearn.logs.readers import open_log


@pytest.fixture(scope="module")
def passer_policy(tmp_path_factory):
    root = tmp_path_factory.mktemp("chain")
    logs, table, models, policy = root / "logs", root / "f.parquet", root / "models", root / "pol"
    assert (
        run(
            [
                "collect",
                "--out",
                str(logs),
                "--episodes",
                "6",
                "--no-images",
                "--scenario",
                "pass",
                "--workers",
                "1",
                "--json",
            ]
        )
        == 0
    )
    assert run(["extract", str(logs), "--out", str(table), "--source", "features"]) == 0
    assert run(["identify", str(table), "--out", str(models), "--lmax", "2", "--nmax", "3"]) == 0
    assert (
        run(
            [
                "train",
                "--models",
                str(models),
                "--role",
                "passer",
                "--out",
                str(policy),
                "--env",
                "log",
                "--data",
                str(table),
                "--episodes",
                "20",
                "--json",
            ]
        )
        == 0
    )
    return policy


def _collect(out, policy, epsilon="0.2"):
    return run(
        [
            "collect",
            "--out",
            str(out),
            "--episodes",
            "2",
            "--no-images",
            "--scenario",
            "pass",
            "--steps",
            "15",
            "--policy",
            str(policy),
            "--epsilon",
            epsilon,
            "--workers",
            "1",
            "--json",
        ]
    )


def test_policy_drives_the_passer_deterministically(tmp_path, passer_policy, capsys):
    assert _collect(tmp_path / "a", passer_policy) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["behaviours"] == {"passer": "policy", "shooter": "random"}
    assert _collect(tmp_path / "b", passer_policy) == 0
    for name in ("episode_00000.mcap", "episode_00001.mcap"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    meta = open_log(tmp_path / "a" / "episode_00000.mcap").metadata()["vslearn"]
    passer = json.loads(meta["behaviours"])["passer"]
    assert passer["name"] == "policy" and passer["epsilon"] == 0.2


def test_bad_policy_options_exit_2(tmp_path, passer_policy, capsys):
    assert _collect(tmp_path / "c", tmp_path) == 2  # not a policy folder
    assert "policy.json" in capsys.readouterr().err
    assert _collect(tmp_path / "d", passer_policy, epsilon="1.5") == 2
    assert run(["collect", "--out", str(tmp_path / "e"), "--epsilon", "0.2"]) == 2
    assert not (tmp_path / "d").exists() and not (tmp_path / "e").exists()
