"""Temporary names that say whose they are, and the removal of those a killed run left.

Every output is first written under a temporary name beside it (:func:`temp_prefix`):
``.<name>.<host>-<pid>-<random>.part`` for a file, ``.<name>.parts-<host>-<pid>-<random>``
for a folder of parts. A run killed with SIGKILL (or by the OOM killer, or a power cut)
cannot remove them, so each stage that writes a folder calls :func:`remove_leftovers` first:
it removes the temporary names of *this host* whose process is gone, and never those of a
live process (a run writing into the same folder now) nor of another host (a shared file
system: a pid means nothing there).
"""

from __future__ import annotations

import os
import re
import shutil
import socket
from collections.abc import Collection
from pathlib import Path

#: a temporary name: the target's name, the host, the pid, mkstemp's random letters
_TEMP = re.compile(
    r"^\.(?P<name>.+?)(?:\.(?P<file>)|\.parts-(?P<folder>))"
    r"(?P<host>[A-Za-z0-9_]+)-(?P<pid>\d+)-[a-z0-9_]+(?(file)\.part|)\Z",
    re.DOTALL,
)


def host_tag() -> str:
    """This host's name as it goes into temporary names (letters, digits and _ only)."""
    name = socket.gethostname().split(".")[0] or "host"
    return re.sub(r"[^A-Za-z0-9_]", "_", name)


def temp_prefix(name: str, folder: bool = False) -> str:
    """The prefix of a temporary file (or parts folder) for the output ``name``, owned by this
    process; mkstemp/mkdtemp add the random letters (and ``.part`` for a file)."""
    kind = "parts-" if folder else ""
    return f".{name}.{kind}{host_tag()}-{os.getpid()}-"


def owner(path: str | Path) -> tuple[str, str, int] | None:
    """(target name, host, pid) of a temporary name written by vslearn, else None."""
    m = _TEMP.match(Path(path).name)
    if m is None:
        return None
    return m["name"], m["host"], int(m["pid"])


def alive(pid: int) -> bool:
    """Whether a process ``pid`` runs on this host (another user's counts; a zombie, dead but
    not yet reaped by its new parent, does not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:  # no /proc (not Linux), or it went meanwhile: os.kill's answer stands
        return True
    return stat.rsplit(")", 1)[-1].split()[:1] != ["Z"]


def remove_leftovers(folder: str | Path, names: Collection[str] | None = None) -> list[Path]:
    """Remove the temporary files and parts folders that dead processes of this host left in
    ``folder`` and its subfolders; returns what was removed.

    ``names``: only the temporaries of these outputs, and only in ``folder`` itself (a stage
    that writes one file into a folder it does not own, e.g. extract's ``--out``).
    """
    folder = Path(folder)
    host, removed = host_tag(), []
    if not folder.is_dir():
        return removed
    pending = [folder]
    while pending:
        current = pending.pop()
        try:
            entries = list(os.scandir(current))
        except OSError:  # gone or unreadable: nothing of ours to clean there
            continue
        for entry in entries:
            found = owner(entry.name)
            is_dir = entry.is_dir(follow_symlinks=False)
            if found is None:
                if is_dir and names is None:
                    pending.append(Path(entry.path))
                continue
            name, their_host, pid = found
            if their_host != host or alive(pid) or (names is not None and name not in names):
                continue
            path = Path(entry.path)
            if is_dir:
                shutil.rmtree(path, ignore_errors=True)
            else:
                path.unlink(missing_ok=True)
            removed.append(path)
    return sorted(removed)
