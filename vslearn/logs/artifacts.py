"""Atomic artifact writes and versioned JSON files.

Every output goes to a temporary name in the destination folder and is renamed into
place only once complete, so an interrupted run never leaves a half-written file.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from vslearn.errors import BadInput
from vslearn.logs.leftovers import temp_prefix


def _read_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _read_umask()


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    On any exception the temporary file is removed and ``path`` is left untouched; the
    temporary name holds this host and pid, so that a rerun removes what a killed run left
    (:func:`vslearn.logs.leftovers.remove_leftovers`).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=temp_prefix(path.name), suffix=".part", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    os.chmod(tmp_path, 0o666 & ~_UMASK)  # mkstemp makes 0600; outputs get the usual permissions
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise


def write_bytes_atomic(path: str | Path, data: bytes) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def _jsonable(obj: Any) -> Any:
    """numpy arrays and scalars to plain JSON; non-finite floats to null."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        value = float(obj)
        return value if math.isfinite(value) else None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def to_json_text(obj: Any) -> str:
    return json.dumps(_jsonable(obj), indent=2, sort_keys=False, allow_nan=False) + "\n"


def write_json_atomic(path: str | Path, obj: Any) -> Path:
    """Write ``obj`` (dicts, lists, numpy arrays, numbers) as JSON, atomically."""
    return write_bytes_atomic(path, to_json_text(obj).encode())


def read_json(path: str | Path) -> Any:
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise BadInput(path, "no such file") from None
    except IsADirectoryError:
        raise BadInput(path, "is a folder, expected a JSON file") from None
    except UnicodeDecodeError:
        raise BadInput(path, "not a text file (expected JSON)") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise BadInput(path, f"not valid JSON ({exc.msg} at line {exc.lineno})") from None


def read_versioned_json(path: str | Path, family: str, supported: tuple[int, ...] = (1,)) -> dict:
    """Read a JSON artifact whose ``format`` is ``"<family>/<version>"``.

    A missing format, another family or an unknown version is a clear error, so a
    policy is never read as a model, nor a file from a future vslearn half-understood.
    """
    data = read_json(path)
    if not isinstance(data, dict) or "format" not in data:
        raise BadInput(path, f"not a vslearn file (no 'format' field; expected {family}/N)")
    fmt = str(data["format"])
    name, _, version = fmt.partition("/")
    if name != family:
        raise BadInput(path, f"format is {fmt!r}, expected {family}/N")
    if not version.isdigit() or int(version) not in supported:
        raise BadInput(
            path,
            f"format version {fmt!r} is not supported (this vslearn reads {family}/"
            + ",".join(map(str, supported))
            + ")",
        )
    return data


def save_npz_atomic(path: str | Path, **arrays: np.ndarray) -> Path:
    """Save arrays as .npz (no pickled objects allowed) atomically."""
    for name, value in arrays.items():
        if np.asarray(value).dtype == object:
            raise ValueError(f"array {name!r} has dtype object; npz files must not need pickle")
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)
    return Path(path)


def load_npz(path: str | Path) -> dict[str, np.ndarray]:
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise BadInput(path, "no such file") from None
    except (ValueError, OSError) as exc:
        raise BadInput(path, f"not a readable .npz archive ({exc})") from None
