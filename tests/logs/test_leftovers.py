"""Temporary names say whose they are; a rerun removes those of dead processes only."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile

from hypothesis import given
from hypothesis import strategies as st

from vslearn.logs.artifacts import atomic_path
from vslearn.logs.leftovers import host_tag, owner, remove_leftovers, temp_prefix


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_atomic_path_names_its_temporary_file_after_this_process(tmp_path):
    with atomic_path(tmp_path / "episode_00000.mcap") as tmp:
        assert owner(tmp) == ("episode_00000.mcap", host_tag(), os.getpid())
        assert remove_leftovers(tmp_path) == [] and tmp.exists()  # ours, and we are alive
        tmp.write_bytes(b"x")
    assert owner(tmp_path / "episode_00000.mcap") is None


def test_only_the_leftovers_of_dead_processes_of_this_host_go(tmp_path):
    dead, host = _dead_pid(), host_tag()
    sub = tmp_path / "checkpoint"
    sub.mkdir()
    gone = [
        tmp_path / f".episode_00001.mcap.{host}-{dead}-abc123.part",
        sub / f".state.npz.{host}-{dead}-x_y.part",
        tmp_path / f".f.parquet.parts-{host}-{dead}-k9",
    ]
    kept = [
        tmp_path / f".episode_00002.mcap.{host}-{os.getpid()}-abc.part",  # alive
        tmp_path / f".episode_00003.mcap.otherhost-{dead}-abc.part",  # another host's
        tmp_path / ".episode_00004.mcap.part",  # not a vslearn temporary name
        tmp_path / "episode_00005.mcap",
    ]
    for path in gone[:2] + kept:
        path.write_bytes(b"x")
    gone[2].mkdir()
    (gone[2] / "000000.parquet").write_bytes(b"x")
    assert remove_leftovers(tmp_path) == sorted(gone)
    assert all(p.exists() for p in kept) and not any(p.exists() for p in gone)


def test_names_restrict_the_cleanup_to_those_outputs_in_the_folder_itself(tmp_path):
    dead, host = _dead_pid(), host_tag()
    mine = tmp_path / f".f.parquet.parts-{host}-{dead}-k9"
    other = tmp_path / f".g.parquet.{host}-{dead}-k9.part"
    deeper = tmp_path / "sub" / f".f.parquet.{host}-{dead}-k9.part"
    mine.mkdir()
    deeper.parent.mkdir()
    other.write_bytes(b"x")
    deeper.write_bytes(b"x")
    assert remove_leftovers(tmp_path, names=("f.parquet",)) == [mine]
    assert other.exists() and deeper.exists()


def test_a_parts_folder_made_with_the_prefix_is_recognised(tmp_path):
    folder = tempfile.mkdtemp(prefix=temp_prefix("f.parquet", folder=True), dir=tmp_path)
    assert owner(folder) == ("f.parquet", host_tag(), os.getpid())
    assert remove_leftovers(tmp_path) == []


@given(
    name=st.text(st.characters(blacklist_characters="/\x00"), min_size=1, max_size=40),
    folder=st.booleans(),
    letters=st.text("abcdefghijklmnopqrstuvwxyz0123456789_", min_size=1, max_size=12),
)
def test_owner_reads_back_every_temporary_name(name, folder, letters):
    temp = temp_prefix(name, folder) + letters + ("" if folder else ".part")
    assert owner(temp) == (name, host_tag(), os.getpid())
