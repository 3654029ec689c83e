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
import tokenize
import zipfile
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vslearn.errors import BadInput
from vslearn.logs.digest import check_digest, with_digest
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
    """Write ``obj`` (dicts, lists, numpy arrays, numbers) as JSON, atomically.

    A versioned artifact (a dict with a ``"format": "vslearn.…"`` field) gets its content
    digest (:mod:`vslearn.logs.digest`), which :func:`read_versioned_json` checks."""
    doc = _jsonable(obj)
    if isinstance(doc, dict) and str(doc.get("format", "")).startswith("vslearn."):
        doc = with_digest(doc)
    return write_bytes_atomic(path, to_json_text(doc).encode())


#: the resource limits of every JSON file vslearn reads (docs/formats.md, *Limits*): a file
#: larger is refused before it is read; one nested deeper, or holding an integer of more
#: digits or a number that overflows a float (1e999 would read as infinity), is refused
#: before anything of it is used. json's own parser stays the fast C one: the limits are
#: checked on its result (a nesting too deep for the parser is a RecursionError, caught).
MAX_JSON_BYTES = 64 * 1024 * 1024
MAX_JSON_DEPTH = 32
MAX_JSON_INT_DIGITS = 40


def _json_constant(token: str):
    raise _JsonLimit(f"{token} is not a JSON number (vslearn writes null)")


class _JsonLimit(ValueError):
    """A limit of :func:`read_json` hit."""


def _check_json_tree(data: Any) -> None:
    """Depth, integer and float limits over a parsed document (one pass, no recursion)."""
    big = 10**MAX_JSON_INT_DIGITS
    stack = [(data, 0)]
    while stack:
        node, depth = stack.pop()
        if type(node) is dict:
            values = node.values()
        elif type(node) is list:
            values = node
        else:
            values = (node,)
            depth -= 1
        if depth >= MAX_JSON_DEPTH:
            raise _JsonLimit(f"nested more than {MAX_JSON_DEPTH} deep")
        for value in values:
            kind = type(value)
            if kind is float:
                if value - value != 0.0:  # inf (NaN never gets here: _json_constant)
                    raise _JsonLimit("a number out of range (it overflows a float)")
            elif kind is int:
                if not -big < value < big:
                    raise _JsonLimit(f"an integer of more than {MAX_JSON_INT_DIGITS} digits")
            elif kind is dict or kind is list:
                stack.append((value, depth + 1))


def read_json(path: str | Path) -> Any:
    """A JSON file within the limits above (BadInput naming ``path`` on anything else)."""
    path = Path(path)
    try:
        if path.stat().st_size > MAX_JSON_BYTES:
            raise BadInput(path, f"JSON file larger than {MAX_JSON_BYTES // 2**20} MiB")
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise BadInput(path, "no such file") from None
    except IsADirectoryError:
        raise BadInput(path, "is a folder, expected a JSON file") from None
    except PermissionError:
        raise BadInput(path, "cannot be read (permission denied)") from None
    except UnicodeDecodeError:
        raise BadInput(path, "not a text file (expected JSON)") from None
    except OSError as exc:
        raise BadInput(path, f"cannot be read ({exc.strerror or exc})") from None
    try:
        data = json.loads(text, parse_constant=_json_constant)
        _check_json_tree(data)
    except json.JSONDecodeError as exc:
        raise BadInput(path, f"not valid JSON ({exc.msg} at line {exc.lineno})") from None
    except RecursionError:
        raise BadInput(path, f"not valid JSON (nested more than {MAX_JSON_DEPTH} deep)") from None
    except _JsonLimit as exc:
        raise BadInput(path, f"not valid JSON ({exc})") from None
    except ValueError:  # an integer past Python's own digit limit
        raise BadInput(
            path, f"not valid JSON (an integer of more than {MAX_JSON_INT_DIGITS} digits)"
        ) from None
    return data


def read_versioned_json(path: str | Path, family: str, supported: tuple[int, ...] = (1,)) -> dict:
    """Read a JSON artifact whose ``format`` is ``"<family>/<version>"``.

    A missing format, another family or an unknown version is a clear error, so a
    policy is never read as a model, nor a file from a future vslearn half-understood.
    """
    data = read_json(path)
    if not isinstance(data, dict) or "format" not in data:
        raise BadInput(path, f"not a vslearn file (no 'format' field; expected {family}/N)")
    fmt = data["format"]
    if not isinstance(fmt, str):
        raise BadInput(path, f"format is {fmt!r}, expected the string {family}/N")
    name, _, version = fmt.partition("/")
    if name != family:
        raise BadInput(path, f"format is {fmt!r}, expected {family}/N")
    if not (version.isascii() and version.isdigit()) or int(version) not in supported:
        raise BadInput(
            path,
            f"format version {fmt!r} is not supported (this vslearn reads {family}/"
            + ",".join(map(str, supported))
            + ")",
        )
    check_digest(data, path)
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


#: .npz limits (docs/formats.md, *Limits*): the members' total uncompressed size, read from
#: the zip directory and each member's .npy header before any array is loaded
MAX_NPZ_BYTES = 1024 * 1024 * 1024
_ZIP_METHODS = (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED)
_NPY_VERSIONS = {
    (1, 0): np.lib.format.read_array_header_1_0,
    (2, 0): np.lib.format.read_array_header_2_0,
}


class _NpzRefused(ValueError):
    """An .npz whose directory or headers break the reader's expectations (its own message)."""


#: what a damaged zip or .npy raises inside zipfile, zlib and numpy
_NPZ_ERRORS = (
    tokenize.TokenError,  # a damaged .npy header (numpy parses it as a Python literal)
    SyntaxError,
    zipfile.BadZipFile,
    zlib.error,
    EOFError,
    ValueError,
    OSError,
    NotImplementedError,
    RuntimeError,
    OverflowError,
)


@dataclass(frozen=True)
class ArraySpec:
    """What a reader expects of one .npz member: its exact shape and dtype (e.g. ``"<f8"``)."""

    shape: tuple[int, ...]
    dtype: str

    @property
    def nbytes(self) -> int:
        return math.prod(self.shape) * np.dtype(self.dtype).itemsize


def _npz_directory(
    zf: zipfile.ZipFile, expected, max_bytes: int, declared_by: str
) -> dict[str, zipfile.ZipInfo]:
    """The members by array name, checked against ``expected`` and the size bound."""
    members: dict[str, zipfile.ZipInfo] = {}
    for info in zf.infolist():
        name = info.filename.removesuffix(".npy")
        if name == info.filename or name in members:
            raise _NpzRefused(f"unexpected member {info.filename!r}")
        if info.flag_bits & 0x1 or info.compress_type not in _ZIP_METHODS:
            raise _NpzRefused(
                f"member {info.filename!r} is encrypted or compressed by another method"
            )
        members[name] = info
    declared = members if expected is None else expected
    extra = sorted(set(members) - set(declared))
    if extra:
        raise _NpzRefused(f"holds an array {extra[0]!r} that {declared_by} does not declare")
    missing = sorted(set(declared) - set(members))
    if missing:
        raise _NpzRefused(f"lacks the array {missing[0]!r} that {declared_by} declares")
    total = sum(info.file_size for info in members.values())
    if total > max_bytes:
        raise _NpzRefused(
            f"arrays of {total} bytes uncompressed (at most {max_bytes}, MAX_NPZ_BYTES)"
        )
    return members


def _check_npy_header(
    zf: zipfile.ZipFile, name: str, info: zipfile.ZipInfo, spec, declared_by: str
) -> None:
    """A member's .npy header against its spec and its size in the zip directory."""
    with zf.open(info) as fh:
        version = np.lib.format.read_magic(fh)
        if version not in _NPY_VERSIONS:
            raise _NpzRefused(f"array {name!r} has .npy version {version}")
        shape, _, dtype = _NPY_VERSIONS[version](fh)
        header = fh.tell()
    if dtype.hasobject:
        raise _NpzRefused(f"array {name!r} holds Python objects (no pickle in vslearn files)")
    if spec is not None and (tuple(shape) != spec.shape or dtype != np.dtype(spec.dtype)):
        raise _NpzRefused(
            f"array {name!r} is {dtype.str} {tuple(shape)}; {declared_by} declares "
            f"{spec.dtype} {spec.shape}"
        )
    if header + math.prod(shape) * dtype.itemsize != info.file_size:
        raise _NpzRefused(f"array {name!r}: its size in the zip disagrees with its .npy header")


def _read_member(zf: zipfile.ZipFile, info: zipfile.ZipInfo) -> np.ndarray:
    with zf.open(info) as fh:
        array = np.lib.format.read_array(fh, allow_pickle=False)
        if fh.read(1):  # reading to the end also checks the member's CRC
            raise _NpzRefused(f"member {info.filename!r} has bytes after its array")
    return array


def load_npz(
    path: str | Path,
    expected: dict[str, ArraySpec] | None = None,
    max_bytes: int = MAX_NPZ_BYTES,
    declared_by: str = "the reader",
) -> dict[str, np.ndarray]:
    """The arrays of a .npz file, never pickled; ``expected`` (name -> ArraySpec): exactly
    these members with these shapes and dtypes (``declared_by``: who declares them, for the
    messages). The zip directory and every .npy header
    are checked against ``expected`` and ``max_bytes`` before any array is loaded, so a
    zip bomb or an unused huge member costs nothing; a damaged archive is BadInput."""
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as zf:
            members = _npz_directory(zf, expected, max_bytes, declared_by)
            for name, info in members.items():
                spec = None if expected is None else expected[name]
                _check_npy_header(zf, name, info, spec, declared_by)
            return {name: _read_member(zf, info) for name, info in members.items()}
    except FileNotFoundError:
        raise BadInput(path, "no such file") from None
    except IsADirectoryError:
        raise BadInput(path, "is a folder, expected a .npz file") from None
    except PermissionError:
        raise BadInput(path, "cannot be read (permission denied)") from None
    except _NpzRefused as exc:
        raise BadInput(path, str(exc)) from None
    except _NPZ_ERRORS as exc:
        raise BadInput(path, f"not a readable .npz archive ({exc})") from None
