"""vslearn.logs.outputs: one writer per output, a folder replaced whole or not at all, and
no temporary name followed through a planted symlink."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from vslearn.errors import BadInput, VslearnError
from vslearn.logs import outputs

#: an output kind whose folder may hold anything (the guard has its own test)
KIND = (("*",), "a test output")


def snapshot(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` (relative name -> bytes): equal means byte for byte."""
    return {
        str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()
    }


def old_folder(tmp_path: Path) -> Path:
    out = tmp_path / "out"
    (out / "sub").mkdir(parents=True)
    (out / "a.json").write_text('{"old": 1}\n')
    (out / "sub" / "b.bin").write_bytes(b"\x00old")
    return out


def test_a_second_writer_is_refused_with_the_holders_pid_and_command(tmp_path):
    out = tmp_path / "out"
    with outputs.locked_output(out, "collect"):
        lock = json.loads(outputs.lock_path(out).read_text())
        assert lock["pid"] == os.getpid() and lock["command"].startswith("vslearn")
        with pytest.raises(VslearnError, match=rf"{out}: in use by pid {os.getpid()} \(vslearn"):
            with outputs.locked_output(out, "train"):
                pass  # pragma: no cover
    # released: the lock file is gone and the next writer gets it
    assert not outputs.lock_path(out).exists()
    with outputs.locked_output(out, "train"):
        pass


def test_the_lock_of_another_process_is_seen(tmp_path):
    out = tmp_path / "out"
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; from vslearn.logs.outputs import locked_output\n"
            "with locked_output(sys.argv[1], 'evaluate'):\n"
            "    print('held', flush=True); time.sleep(60)",
            str(out),
        ],
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])},
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(VslearnError, match=rf"in use by pid {holder.pid} \(vslearn evaluate"):
            with outputs.locked_output(out, "evaluate"):
                pass  # pragma: no cover
    finally:
        holder.kill()
        holder.wait()
    # its holder killed, the lock is free: taken over (its record left behind says who)
    assert outputs.lock_path(out).is_file()
    with outputs.locked_output(out, "evaluate"):
        assert json.loads(outputs.lock_path(out).read_text())["pid"] == os.getpid()


def test_a_stale_lock_of_a_dead_process_is_taken_over_with_a_log_line(
    tmp_path, monkeypatch, capsys
):
    monkeypatch.delenv("VSLEARN_QUIET", raising=False)
    out = tmp_path / "out"
    outputs.lock_path(out).write_text(json.dumps({"pid": 999999, "command": "vslearn collect"}))
    with outputs.locked_output(out, "collect"):
        pass
    assert "taking over the lock of pid 999999" in capsys.readouterr().err
    assert not outputs.lock_path(out).exists()


def test_a_symlink_at_the_lock_name_is_refused_not_followed(tmp_path):
    target = tmp_path / "elsewhere.txt"
    outputs.lock_path(tmp_path / "out").symlink_to(target)
    with pytest.raises(BadInput, match="lock file .out.lock is a symlink"):
        with outputs.locked_output(tmp_path / "out", "train"):
            pass  # pragma: no cover
    assert not target.exists()


def test_missing_parents_made_for_a_run_that_writes_nothing_are_removed(tmp_path):
    with pytest.raises(RuntimeError):
        with outputs.locked_output(tmp_path / "a" / "b" / "out", "train"):
            assert (tmp_path / "a" / "b").is_dir()
            raise RuntimeError("bad input")
    assert list(tmp_path.iterdir()) == []


def test_a_staged_folder_replaces_the_old_one_whole(tmp_path):
    out = old_folder(tmp_path)
    with outputs.locked_output(out, "identify"), outputs.staged_folder(out, *KIND) as stage:
        assert stage.parent == tmp_path and stage.name.startswith(".out.staging-")
        assert snapshot(out) == {"a.json": b'{"old": 1}\n', "sub/b.bin": b"\x00old"}
        (stage / "new.json").write_text("new")
    assert snapshot(out) == {"new.json": b"new"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


@pytest.mark.parametrize("exchange", [True, False])
def test_a_failed_staged_run_leaves_the_old_folder_byte_for_byte(tmp_path, monkeypatch, exchange):
    if not exchange:  # the two-rename swap of systems without renameat2
        monkeypatch.setattr(outputs, "_exchange", lambda a, b: False)
    out = old_folder(tmp_path)
    before = snapshot(out)
    with pytest.raises(OSError, match="disk full"):
        with outputs.locked_output(out, "identify"), outputs.staged_folder(out, *KIND) as stage:
            (stage / "a.json").write_text("half")
            raise OSError(28, "disk full")
    assert snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    with outputs.locked_output(out, "identify"), outputs.staged_folder(out, *KIND) as stage:
        (stage / "c").write_text("c")
    assert snapshot(out) == {"c": b"c"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_a_swap_cut_between_its_renames_is_undone_by_the_next_writer(tmp_path):
    out = old_folder(tmp_path)
    before = snapshot(out)
    out.rename(tmp_path / ".out.old-x1y2z3")  # killed after moving the old version aside
    (tmp_path / ".out.staging-abcdef").mkdir()  # ... and its staging folder left
    with outputs.locked_output(out, "train"):
        outputs.recover(out)
    assert snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == [".out.staging-abcdef", "out"]
    with outputs.locked_output(out, "train"), outputs.staged_folder(out, *KIND) as stage:
        (stage / "x").write_text("x")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_resume_continues_the_newest_leftover_staging_that_holds_the_mark(tmp_path):
    out = tmp_path / "out"
    older, newer, empty = (tmp_path / f".out.staging-{n}" for n in ("older1", "newer1", "empty1"))
    for i, folder in enumerate((older, newer)):
        (folder / "checkpoint").mkdir(parents=True)
        (folder / "checkpoint" / "state.json").write_text("{}")
        os.utime(folder, ns=(i * 10**9, i * 10**9))
    empty.mkdir()
    with outputs.locked_output(out, "train"):
        stage = outputs.new_staging(out, *KIND, keep_if="checkpoint/state.json", resume=True)
    assert stage == newer and newer.is_dir()  # kept: it holds a checkpoint
    assert not older.exists() and not empty.exists()
    with outputs.locked_output(out, "train"):
        fresh = outputs.new_staging(out, *KIND, keep_if="checkpoint/state.json")
        assert fresh != newer and not newer.exists()  # a fresh run drops the old checkpoint
    assert not fresh.exists()  # never checkpointed: removed with the lock


def test_symlinks_planted_at_staging_names_are_neither_continued_nor_followed(tmp_path):
    outside = tmp_path / "outside"
    (outside / "checkpoint").mkdir(parents=True)
    (outside / "checkpoint" / "state.json").write_text("precious")
    (outside / "keep.txt").write_text("precious")
    folder = tmp_path / "runs"
    folder.mkdir()
    out = folder / "out"
    (folder / ".out.staging-planted").symlink_to(outside)
    (folder / ".out.old-planted").symlink_to(outside)
    with outputs.locked_output(out, "train"):
        stage = outputs.new_staging(out, *KIND, keep_if="checkpoint/state.json", resume=True)
        assert stage.is_dir() and not stage.is_symlink()
        assert stage.resolve().parent == folder.resolve()
        (stage / "policy.json").write_text("new")
        outputs.commit(stage, out)
    assert snapshot(outside) == {"checkpoint/state.json": b"precious", "keep.txt": b"precious"}
    assert (out / "policy.json").read_text() == "new" and not out.is_symlink()


def test_staging_without_the_lock_is_a_bug_not_a_silent_race(tmp_path):
    with pytest.raises(RuntimeError, match="without holding its lock"):
        with outputs.staged_folder(tmp_path / "out", *KIND):
            pass  # pragma: no cover


def test_a_file_where_the_folder_goes_is_bad_input(tmp_path):
    (tmp_path / "out").write_text("not a folder")
    with pytest.raises(BadInput, match="exists and is not a folder"):
        with outputs.locked_output(tmp_path / "out", "identify"):
            with outputs.staged_folder(tmp_path / "out", *KIND):
                pass  # pragma: no cover


def test_an_in_place_run_that_fails_puts_the_previous_folder_back(tmp_path):
    out = old_folder(tmp_path)
    before = snapshot(out)
    with pytest.raises(BadInput):
        with outputs.locked_output(out, "transfer"), outputs.replaced_in_place(out, *KIND):
            assert snapshot(out) == {}  # written afresh, where it stays
            (out / "logs").mkdir()
            (out / "features.parquet").write_text("partial")
            raise BadInput(out, "no usable rows")
    assert snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    # a run into a folder that did not exist leaves nothing
    new = tmp_path / "new"
    with pytest.raises(BadInput):
        with outputs.locked_output(new, "transfer"), outputs.replaced_in_place(new, *KIND):
            (new / "logs").mkdir()
            raise BadInput(new, "no usable rows")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_a_killed_in_place_run_is_undone_by_the_next_writer(tmp_path):
    out = old_folder(tmp_path)
    before = snapshot(out)
    aside = tmp_path / ".out.previous-k1ll3d"
    aside.mkdir()
    out.rename(aside / "out")  # what replaced_in_place does first...
    (out / "logs").mkdir(parents=True)  # ... then the killed run's partial output
    with outputs.locked_output(out, "transfer"):
        outputs.recover_in_place(out)
    assert snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


@pytest.mark.parametrize("where", ["staged", "in place"])
def test_a_folder_holding_other_files_is_refused_never_emptied(tmp_path, where):
    out = old_folder(tmp_path)
    (out / ".out.lock").write_text("")  # vslearn's own temporaries do not count
    before = snapshot(out)
    kind = (("a.json",), "a model set")
    with pytest.raises(BadInput, match=r"out: holds 'sub', which is not part of a model set"):
        with outputs.locked_output(out, "identify"):
            if where == "staged":
                with outputs.staged_folder(out, *kind):
                    pass  # pragma: no cover
            else:
                with outputs.replaced_in_place(out, *kind):
                    pass  # pragma: no cover
    assert snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_a_checkpoint_is_replaced_as_a_pair_never_half(tmp_path):
    """A kill between a checkpoint's two files left them apart (the rerun could not resume):
    the pair is written in a folder of its own and swapped in whole."""
    ckpt = tmp_path / "checkpoint"
    ckpt.mkdir()
    (ckpt / "state.npz").write_text("token 1")
    (ckpt / "state.json").write_text("token 1")

    def interrupted(folder: Path) -> None:
        (folder / "state.npz").write_text("token 2")
        raise KeyboardInterrupt  # before state.json

    with pytest.raises(KeyboardInterrupt):
        outputs.replace_folder(ckpt, interrupted)
    assert snapshot(ckpt) == {"state.json": b"token 1", "state.npz": b"token 1"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint"]

    def complete(folder: Path) -> None:
        for name in ("state.npz", "state.json"):
            (folder / name).write_text("token 2")

    outputs.replace_folder(ckpt, complete)
    assert snapshot(ckpt) == {"state.json": b"token 2", "state.npz": b"token 2"}
    (tmp_path / ".checkpoint.staging-k1lled").mkdir()  # what a SIGKILL mid-save leaves
    outputs.remove_with_temporaries(ckpt)
    assert list(tmp_path.iterdir()) == []
