"""Output folders: one writer at a time, and a folder replaced as a whole or not at all.

A lock file ``.NAME.lock`` beside an output ``NAME`` (an advisory ``fcntl.flock``, which the
kernel drops when its holder dies, so a killed run never leaves a folder locked) holds the
writer's pid and command line; a second writer is refused with one line naming them.

A staged folder is written under a fresh name beside it (``.NAME.staging-XXXXXXXX``, made
with an exclusive ``mkdir``) and swapped in when complete, so a failed or killed run leaves
the previous output byte for byte; a killed run's staging folder is removed (or, for
``train --resume``, continued) by the next writer, which holds the lock. Temporary names are
never followed through a symlink: ``mkdir`` and ``O_NOFOLLOW`` refuse one planted there.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import fnmatch
import functools
import inspect
import json
import os
import shlex
import shutil
import stat
import sys
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

from vslearn.errors import BadInput, VslearnError
from vslearn.progress import log

STAGING = "staging"
OLD = "old"
PREVIOUS = "previous"
#: the outputs this process holds the lock of (the staging helpers run only under it), each
#: with its staging folders not yet swapped in and the file that keeps one (or None)
_HELD: dict[Path, list[tuple[Path, str | None]]] = {}


def canonical(path: str | Path) -> Path:
    """The path the lock and the staging names are made from: two spellings of one folder
    (relative, through the user's symlink) share one lock."""
    return Path(os.path.realpath(path))


def lock_path(path: str | Path) -> Path:
    final = canonical(path)
    return final.parent / f".{final.name}.lock"


def command_line(command: str) -> str:
    """This process's command line when it is the vslearn CLI, else ``vslearn COMMAND``."""
    argv = sys.argv
    if argv and (Path(argv[0]).name == "vslearn" or argv[0].endswith("vslearn/__main__.py")):
        return shlex.join(["vslearn", *argv[1:]])
    return f"vslearn {command}"


def _holder(fd: int) -> dict:
    os.lseek(fd, 0, os.SEEK_SET)
    text = os.read(fd, 65536).decode(errors="replace")
    try:
        holder = json.loads(text)
    except ValueError:
        return {}
    return holder if isinstance(holder, dict) else {}


def _open_lock(lock: Path, shown: Path) -> int:
    try:
        return os.open(lock, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise BadInput(shown, f"its lock file {lock.name} is a symlink; remove it") from None
        if exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOSPC):
            # the output's folder is not writable: the CLI's one line for that, naming OUT
            raise OSError(exc.errno, exc.strerror, str(shown)) from None
        raise BadInput(shown, f"cannot create the lock file {lock.name}: {exc.strerror}") from None


def _acquire(lock: Path, shown: Path) -> int:
    """The lock file's descriptor, locked; retried when the file was removed by the holder
    that released it between our open and our flock (then ours is not the one on disk)."""
    while True:
        fd = _open_lock(lock, shown)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(fd)
            os.close(fd)
            who = f"pid {holder.get('pid', '?')} ({holder.get('command', 'unknown command')})"
            raise VslearnError(
                f"{shown}: in use by {who}; wait for it or stop it, or write to another folder"
            ) from None
        try:
            same = os.stat(lock, follow_symlinks=False).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return fd
        os.close(fd)


@contextlib.contextmanager
def locked_output(path: str | Path, command: str) -> Iterator[Path]:
    """Hold the lock of the output ``path`` (a folder or a file) for the block; yields its
    canonical path. Missing parent folders are made, and removed again if left empty."""
    final = canonical(path)
    made = []
    for parent in reversed(final.parents):
        if not parent.exists():
            made.append(parent)
    final.parent.mkdir(parents=True, exist_ok=True)
    lock = lock_path(final)
    fd = _acquire(lock, Path(path))  # messages name the output as the user gave it
    try:
        stale = _holder(fd)
        if stale.get("pid"):
            log(
                f"vslearn: {path}: taking over the lock of pid {stale['pid']} "
                f"({stale.get('command', '?')}), which is no longer running"
            )
        record = {"pid": os.getpid(), "command": command_line(command)}
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(record) + "\n").encode(), 0)
        _HELD[final] = []
        try:
            yield final
        finally:
            for staging, keep_if in _HELD.pop(final):
                if not (keep_if and (staging / keep_if).is_file()):
                    discard(staging)
            with contextlib.suppress(FileNotFoundError):
                os.unlink(lock)  # still holding it: a waiting opener retries on a new file
    finally:
        os.close(fd)
        for parent in reversed(made):
            with contextlib.suppress(OSError):
                parent.rmdir()  # only if empty: a run that wrote nothing leaves nothing


def locks_output(
    command: str,
    where: str | Callable[[dict], str | Path | None],
    *,
    in_place: tuple[tuple[str, ...], str] | None = None,
):
    """Decorate a stage so that it runs holding the lock of its output: ``where`` names the
    parameter that holds the output path, or maps the bound arguments to it (None: no lock,
    the stage reports the missing option itself; "-": stdout). ``in_place`` (the output's top-level name
    patterns and what it is): the folder is written where it stays, the previous version put
    back if the stage fails (:func:`replaced_in_place`)."""

    def decorate(fn):
        signature = inspect.signature(fn)

        @functools.wraps(fn)
        def run(*args, **kwargs):
            bound = signature.bind(*args, **kwargs)
            bound.apply_defaults()
            arguments = bound.arguments
            path = where(arguments) if callable(where) else arguments[where]
            if path is None or str(path) == "-":  # "-": stdout, nothing to lock
                return fn(*args, **kwargs)
            with locked_output(path, command) as final:
                if in_place is None:
                    return fn(*args, **kwargs)
                with replaced_in_place(final, *in_place):
                    return fn(*args, **kwargs)

        return run

    return decorate


# --------------------------------------------------------------------------- staging


def _temporaries(final: Path, kind: str) -> list[Path]:
    """This output's temporary folders of ``kind`` (real folders of ours, never a symlink),
    newest first."""
    found = []
    for entry in final.parent.glob(f".{final.name}.{kind}-*"):
        try:
            st = os.stat(entry, follow_symlinks=False)
        except FileNotFoundError:
            continue
        if stat.S_ISDIR(st.st_mode) and st.st_uid == os.getuid():
            found.append((st.st_mtime_ns, entry))
    return [p for _, p in sorted(found, reverse=True)]


#: names vslearn's own temporaries have (they may be found in any output folder)
TEMPORARIES = (".*.lock", ".*.staging-*", ".*.old-*", ".*.previous-*", ".*.part", ".*.parts-*")


def _check_replaceable(path: str | Path, replaces: tuple[str, ...], what: str) -> None:
    """Replacing a folder deletes its previous version: only one that holds nothing but what
    this kind of output has (``replaces``: patterns of its top-level names) is replaced, so
    ``--out .`` or a folder of other files is refused, never emptied."""
    if not Path(path).is_dir():
        return
    for entry in sorted(os.listdir(path)):
        if not any(fnmatch.fnmatchcase(entry, p) for p in (*replaces, *TEMPORARIES)):
            raise BadInput(
                path,
                f"holds {entry!r}, which is not part of {what}; the folder is replaced as a "
                "whole: give a new or empty folder, or move that out",
            )


def _held(path: str | Path) -> Path:
    final = canonical(path)
    if final not in _HELD:
        raise RuntimeError(f"{final}: staged without holding its lock")  # a vslearn bug
    if final.exists() and not final.is_dir():
        raise BadInput(final, "exists and is not a folder")
    return final


def _make_temporary(final: Path, kind: str) -> Path:
    """A fresh, empty folder beside ``final``: mkdtemp's exclusive mkdir fails on anything
    already there (a planted symlink included) and tries another name."""
    folder = Path(tempfile.mkdtemp(prefix=f".{final.name}.{kind}-", dir=final.parent))
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(folder, 0o777 & ~mask)  # mkdtemp makes 0700; outputs get the usual permissions
    return folder


def recover(path: str | Path) -> None:
    """Under the lock: undo what killed runs left. A swap cut between its two renames (the
    output missing, its previous version aside) is completed backwards; older leftovers of
    a finished swap are removed."""
    final = _held(path)
    old = _temporaries(final, OLD)
    if old and not os.path.lexists(final):
        log(f"vslearn: {final}: restoring the previous output from {old[0].name}")
        os.rename(old[0], final)
        old = old[1:]
    for folder in old:
        shutil.rmtree(folder, ignore_errors=True)


def new_staging(
    path: str | Path,
    replaces: tuple[str, ...],
    what: str,
    *,
    keep_if: str | None = None,
    resume: bool = False,
) -> Path:
    """Under the lock: the staging folder to write ``path``'s new version (``what``, whose
    top-level names match ``replaces``) in. Not swapped in when the lock is released, it is
    removed, unless it holds the file ``keep_if`` (e.g. a checkpoint). With ``resume``, the
    newest leftover staging folder that holds ``keep_if`` is continued (the run that made it
    was interrupted); every other leftover is removed."""
    final = _held(path)
    recover(final)
    _check_replaceable(path, replaces, what)
    chosen = None
    leftovers = _temporaries(final, STAGING)
    if resume and keep_if is not None:
        chosen = next((f for f in leftovers if (f / keep_if).is_file()), None)
    for folder in leftovers:
        if folder != chosen:
            shutil.rmtree(folder, ignore_errors=True)
    staging = chosen if chosen is not None else _make_temporary(final, STAGING)
    _HELD[final].append((staging, keep_if))
    return staging


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one step (Linux renameat2 RENAME_EXCHANGE); False where the system
    or the file system cannot."""
    renameat2 = getattr(ctypes.CDLL(None, use_errno=True), "renameat2", None)
    if renameat2 is None:
        return False
    at_fdcwd, rename_exchange = -100, 2
    if renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(a))


def swap_in(new: Path, final: Path) -> None:
    """Put the complete folder ``new`` at ``final`` and remove the previous version: one
    atomic exchange where the system has it; else the previous version is renamed aside
    first (a kill between the two renames is undone by :func:`recover`)."""
    if not os.path.lexists(final):
        os.rename(new, final)
    elif _exchange(new, final):
        shutil.rmtree(new)  # now the previous version
    else:
        aside = _make_temporary(final, OLD)
        os.rename(final, aside)  # onto the empty folder just made: replaces it
        os.rename(new, final)
        shutil.rmtree(aside)


def commit(staging: Path, path: str | Path) -> Path:
    """Swap the complete ``staging`` folder in for ``path`` (held) and remove the previous
    version."""
    final = _held(path)
    _HELD[final] = [(s, k) for s, k in _HELD[final] if s != staging]
    swap_in(staging, final)
    return final


def replace_folder(folder: Path, write: Callable[[Path], object]) -> None:
    """Rewrite ``folder`` (inside an output being staged, e.g. a checkpoint of several files
    that must match) whole: ``write`` fills a fresh folder beside it, swapped in when
    complete, so a kill leaves the previous version or the new one, never a mix."""
    new = _make_temporary(folder, STAGING)
    try:
        write(new)
    except BaseException:
        discard(new)
        raise
    swap_in(new, folder)


def remove_with_temporaries(folder: Path) -> None:
    """Remove ``folder`` and what killed :func:`replace_folder` calls left beside it."""
    for leftover in [folder, *_temporaries(folder, STAGING), *_temporaries(folder, OLD)]:
        shutil.rmtree(leftover, ignore_errors=True)


def discard(staging: Path) -> None:
    shutil.rmtree(staging, ignore_errors=True)


@contextlib.contextmanager
def staged_folder(path: str | Path, replaces: tuple[str, ...], what: str) -> Iterator[Path]:
    """Under the lock: yield a fresh staging folder for ``path``; swap it in when the block
    ends, remove it if the block fails (see :func:`new_staging`)."""
    staging = new_staging(path, replaces, what)
    try:
        yield staging
    except BaseException:
        discard(staging)
        raise
    commit(staging, path)


def final_name(file: str | Path, staging: Path, path: str | Path) -> str:
    """The name a file written in ``staging`` has once the folder is swapped in."""
    return str(Path(path) / Path(file).relative_to(staging))


# --------------------------------------------------------------------------- in place


@contextlib.contextmanager
def replaced_in_place(path: str | Path, replaces: tuple[str, ...], what: str) -> Iterator[Path]:
    """Under the lock: for an output whose files name each other by path (transfer), so it
    must be written where it stays. A folder ``.NAME.previous-XXXXXXXX`` beside it receives
    the previous version (renamed, byte for byte; none: it stays empty) and marks the run as
    under way; a failed run's folder is removed and the previous one put back, and so is a
    killed run's, by the next writer (:func:`recover_in_place`)."""
    final = _held(path)
    recover_in_place(final)
    _check_replaceable(path, replaces, what)
    aside = _make_temporary(final, PREVIOUS)
    if os.path.lexists(final):
        os.rename(final, aside / final.name)
    try:
        final.mkdir()
        yield final
    except BaseException:
        _put_back(final, aside)
        raise
    shutil.rmtree(aside)


def _put_back(final: Path, aside: Path) -> None:
    if os.path.lexists(final):
        shutil.rmtree(final)
    if os.path.lexists(aside / final.name):
        os.rename(aside / final.name, final)
    shutil.rmtree(aside)


def recover_in_place(path: str | Path) -> None:
    """Under the lock: what a killed in-place run wrote is removed and the previous version
    it had put aside restored."""
    final = _held(path)
    asides = _temporaries(final, PREVIOUS)
    if asides:
        log(f"vslearn: {final}: a run was interrupted; restoring the output it replaced")
        _put_back(final, asides[0])
    for aside in asides[1:]:
        shutil.rmtree(aside, ignore_errors=True)
