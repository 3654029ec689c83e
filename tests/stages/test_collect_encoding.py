"""collect's fast per-step encoding (json_payload, McapFileWriter) writes what the reference
path writes: every message of a collected episode, decoded and written again through
McapLogWriter.write_json (numpy conversion, json.dumps) in file order, gives the same bytes."""

from __future__ import annotations

import json

import pytest
from mcap.reader import make_reader

from vslearn.cli import run
from vslearn.logs.mcap_writer import McapLogWriter


def _rewrite(episode, copy) -> None:
    """``episode`` written again message by message through the reference JSON path."""
    with open(episode, "rb") as fh:
        reader = make_reader(fh)
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        records = [
            (channel.topic, message.log_time, json.loads(message.data))
            for _, channel, message in reader.iter_messages(log_time_order=False)
        ]
    with McapLogWriter(copy) as writer:
        writer.add_metadata("vslearn", metadata["vslearn"])  # str values: stored as they are
        for topic, t_ns, obj in records:
            writer.write_json(topic, t_ns, obj)
        writer.add_metadata("vslearn_summary", metadata["vslearn_summary"])


@pytest.mark.parametrize("world", ["sim", "real"])  # real: frame drops and feature noise
def test_collected_episodes_are_the_bytes_of_the_reference_encoding(tmp_path, world):
    out = tmp_path / "logs"
    argv = ["collect", "--out", str(out), "--episodes", "2", "--steps", "25", "--no-images"]
    argv += ["--world", world, "--behaviour", "chaser", "--seed", "4", "--workers", "1"]
    assert run(argv) == 0
    for episode in sorted(out.glob("episode_*.mcap")):
        copy = tmp_path / f"reference_{episode.name}"
        _rewrite(episode, copy)
        assert copy.read_bytes() == episode.read_bytes(), episode.name
