"""The Parquet feature table of DESIGN.md: schema, validation, streaming writes.

In memory a table is a :class:`pyarrow.Table` (or a dict of numpy columns); no pandas.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from vslearn.errors import BadInput
from vslearn.logs.artifacts import atomic_path

BALL_FEATURES = ["ball_area", "ball_cx", "ball_cy", "ball_r"]
GOAL_FEATURES = ["goal_area", "goal_cx", "goal_cy"] + [
    f"goal_{axis}{i}" for i in range(1, 5) for axis in ("x", "y")
]
ROBOT_FEATURES = ["robot_area", "robot_cx", "robot_cy", "robot_h", "robot_w"]
TARGET_FEATURES: dict[str, list[str]] = {
    "ball": BALL_FEATURES,
    "goal": GOAL_FEATURES,
    "robot": ROBOT_FEATURES,
}
TARGETS = tuple(TARGET_FEATURES)
INPUT_COLUMNS = ["u_v", "u_phi"]
ROLES = ("shooter", "passer")

#: name -> arrow type, in the contract's order.
FEATURE_SCHEMA = pa.schema(
    [
        ("log", pa.string()),
        ("episode", pa.int64()),
        ("step", pa.int64()),
        ("t", pa.float64()),
        ("observer", pa.string()),
        ("u_v", pa.int8()),
        ("u_phi", pa.int8()),
        *[(c, pa.float64()) for c in BALL_FEATURES + GOAL_FEATURES + ROBOT_FEATURES],
        ("ball_visible", pa.bool_()),
        ("goal_visible", pa.bool_()),
        ("robot_visible", pa.bool_()),
        ("reward", pa.float64()),
        ("event", pa.string()),
        ("done", pa.bool_()),
    ]
)
FEATURE_COLUMNS = FEATURE_SCHEMA.names

#: Parquet key-value metadata of a table with commands read from a foreign command topic:
#: the JSON list of its float input columns (``cmd_...``), in order, and where each came from
INPUTS_KEY = b"vslearn.inputs"
INPUT_SOURCES_KEY = b"vslearn.input_sources"
COMMAND_PREFIX = "cmd_"
#: Parquet key-value metadata of a table with a colour profile's custom targets (``[marker]``):
#: the JSON list of their names, in the order of their columns
TARGETS_KEY = b"vslearn.targets"
#: the features of a custom target, like the ball's: columns ``NAME_area`` ... ``NAME_r``
CUSTOM_TARGET_KEYS = ("area", "cx", "cy", "r")


def custom_target_columns(target: str) -> list[str]:
    """The columns of a custom target, in table order: ``NAME_visible`` then its features."""
    return [f"{target}_visible", *[f"{target}_{k}" for k in CUSTOM_TARGET_KEYS]]


def feature_schema(
    inputs: list[str] | None = None,
    sources: dict | None = None,
    targets: list[str] | tuple[str, ...] | None = None,
) -> pa.Schema:
    """The contract schema, plus the columns of custom ``targets`` after it (bool
    ``NAME_visible`` and float64 ``NAME_area, NAME_cx, NAME_cy, NAME_r``, listed in the metadata
    as ``vslearn.targets``), then float64 command columns ``inputs``, listed as
    ``vslearn.inputs``. Without either: exactly :data:`FEATURE_SCHEMA`."""
    if not inputs and not targets:
        return FEATURE_SCHEMA
    import json

    extra = []
    for target in targets or ():
        visible, *features = custom_target_columns(target)
        extra += [(visible, pa.bool_()), *[(c, pa.float64()) for c in features]]
    schema = pa.schema([*FEATURE_SCHEMA, *extra, *[(c, pa.float64()) for c in inputs or ()]])
    meta = {}
    if targets:
        meta[TARGETS_KEY] = json.dumps(list(targets)).encode()
    if inputs:
        meta[INPUTS_KEY] = json.dumps(list(inputs)).encode()
        if sources:
            meta[INPUT_SOURCES_KEY] = json.dumps(sources).encode()
    return schema.with_metadata(meta)


def table_targets(table_or_schema: pa.Table | pa.Schema) -> list[str]:
    """The custom targets a table declares (``vslearn.targets``), else none."""
    import json

    schema = table_or_schema if isinstance(table_or_schema, pa.Schema) else table_or_schema.schema
    raw = (schema.metadata or {}).get(TARGETS_KEY)
    try:
        names = json.loads(raw) if raw else []
    except ValueError:
        return []
    if isinstance(names, list) and all(isinstance(n, str) for n in names):
        return names
    return []


def table_inputs(table_or_schema: pa.Table | pa.Schema) -> list[str]:
    """The command columns a table declares (``vslearn.inputs``), else the soccer world's
    ``u_v, u_phi``: what identify and train read as inputs when not told otherwise."""
    import json

    schema = table_or_schema if isinstance(table_or_schema, pa.Schema) else table_or_schema.schema
    raw = (schema.metadata or {}).get(INPUTS_KEY)
    if raw:
        try:
            names = json.loads(raw)
        except ValueError:
            names = None
        if isinstance(names, list) and names and all(isinstance(n, str) for n in names):
            return names
    return list(INPUT_COLUMNS)


def other_role(role: str) -> str:
    return "passer" if role == "shooter" else "shooter"


def target_name(observer: str, target: str) -> str:
    """The model name of a target: the ``robot`` columns are named by the other robot's role."""
    return other_role(observer) if target == "robot" else target


def target_columns(target: str) -> str:
    """Inverse of :func:`target_name`: which column group ('ball', 'goal', 'robot') a model reads."""
    return "robot" if target in ROLES else target


def _compatible(actual: pa.DataType, expected: pa.DataType) -> bool:
    if actual == expected:
        return True
    if pa.types.is_integer(expected):
        return pa.types.is_integer(actual)
    if pa.types.is_floating(expected):
        return (
            pa.types.is_floating(actual) or pa.types.is_integer(actual) or pa.types.is_null(actual)
        )
    if pa.types.is_string(expected):
        return (
            pa.types.is_string(actual)
            or pa.types.is_large_string(actual)
            or pa.types.is_dictionary(actual)
        )
    return False


def validate_feature_table(table: pa.Table, source: str | Path) -> pa.Table:
    """Check the contract columns and types; return the table cast to the contract schema.

    Extra columns are kept, and so is the key-value metadata (``vslearn.inputs``). The error names every missing or mistyped column.
    """
    missing = [c for c in FEATURE_COLUMNS if c not in table.column_names]
    if missing:
        raise BadInput(
            source, "not a vslearn feature table: missing column(s) " + ", ".join(missing)
        )
    wrong = [
        f"{f.name} is {table.schema.field(f.name).type}, expected {f.type}"
        for f in FEATURE_SCHEMA
        if not _compatible(table.schema.field(f.name).type, f.type)
    ]
    if wrong:
        raise BadInput(source, "mistyped column(s): " + "; ".join(wrong))
    check_feature_values(table, source)
    columns = []
    names = []
    for f in FEATURE_SCHEMA:
        col = table.column(f.name)
        columns.append(col if col.type == f.type else col.cast(f.type))
        names.append(f.name)
    for name in table.column_names:
        if name not in FEATURE_SCHEMA.names:
            columns.append(table.column(name))
            names.append(name)
    out = pa.table(columns, names=names)
    return out.replace_schema_metadata(table.schema.metadata) if table.schema.metadata else out


#: the bound on ``episode`` and ``step``: |value| < 2**53, the integers a float64 holds exactly
#: (train keys an episode by its log and number, and the states read steps as floats)
INDEX_BOUND = 2**53
#: the soccer world's action codes, the contract range of ``u_v`` and ``u_phi``
COMMAND_CODES = (-1, 1)


def check_feature_values(table: pa.Table, source: str | Path) -> None:
    """The values the stages rely on, checked before any cast: ``episode`` and ``step``
    integers without nulls within :data:`INDEX_BOUND`, ``u_v``/``u_phi`` the action codes
    -1, 0, 1 without nulls, the image features and the declared command columns
    (``vslearn.inputs``) finite or NaN (a gap). One BadInput naming the file and the column
    otherwise."""
    import pyarrow.compute as pc

    def bounded(name: str, lo: int, hi: int, what: str) -> None:
        col = table.column(name)
        if col.null_count:
            raise BadInput(
                source, f"column {name}: {col.null_count} null value(s), expected {what}"
            )
        if len(col) == 0:
            return
        low, high = (v.as_py() for v in pc.min_max(col).values())
        bad = low if low < lo else high if high > hi else None
        if bad is not None:
            raise BadInput(source, f"column {name}: value {bad} out of range, expected {what}")

    for name in ("episode", "step"):
        bounded(name, 1 - INDEX_BOUND, INDEX_BOUND - 1, "integers with |value| < 2**53")
    lo, hi = COMMAND_CODES
    for name in INPUT_COLUMNS:
        bounded(name, lo, hi, "the action codes -1, 0, 1")
    declared = table_inputs(table)
    commands = [c for c in declared if c not in INPUT_COLUMNS]
    for name, gap in [(c, "no command is known") for c in commands] + [
        (c, "not visible") for c in BALL_FEATURES + GOAL_FEATURES + ROBOT_FEATURES
    ]:
        if name not in table.column_names or not pa.types.is_floating(table.column(name).type):
            continue
        values = table.column(name).to_numpy(zero_copy_only=False)
        infinite = int(np.count_nonzero(np.isinf(values)))
        if infinite:
            raise BadInput(
                source,
                f"column {name}: {infinite} infinite value(s), expected finite numbers "
                f"(NaN where {gap})",
            )


#: the problem of a Parquet page whose CRC does not match (vslearn writes page checksums).
CORRUPTED_PAGE = "corrupted Parquet page (checksum mismatch)"


#: the key of a table's schema digest: the page checksums cover the values, not the footer
#: (column names, types, metadata such as vslearn.inputs), so vslearn signs that itself
SCHEMA_DIGEST = b"vslearn.schema_digest"


def schema_digest(schema: pa.Schema) -> bytes:
    """``sha256:<hex>`` of a schema's fields and metadata (the digest key left out)."""
    import hashlib
    import json

    meta = sorted((k.hex(), v.hex()) for k, v in (schema.metadata or {}).items())
    body = {
        "fields": [[f.name, str(f.type), f.nullable] for f in schema],
        "metadata": [kv for kv in meta if kv[0] != SCHEMA_DIGEST.hex()],
    }
    text = json.dumps(body, separators=(",", ":"))
    return b"sha256:" + hashlib.sha256(text.encode()).hexdigest().encode()


def signed_schema(schema: pa.Schema) -> pa.Schema:
    """``schema`` with its digest in its metadata (what vslearn writes)."""
    meta = {k: v for k, v in (schema.metadata or {}).items() if k != SCHEMA_DIGEST}
    schema = schema.with_metadata(meta)
    return schema.with_metadata({**meta, SCHEMA_DIGEST: schema_digest(schema)})


def check_schema_digest(schema: pa.Schema, path: str | Path) -> None:
    """BadInput when a table signed by vslearn has another schema or metadata than it signed
    (a table without the key, from another writer, is read as it is)."""
    signed = (schema.metadata or {}).get(SCHEMA_DIGEST)
    if signed is not None and signed != schema_digest(schema):
        raise BadInput(path, "corrupted: its columns or metadata do not match their digest")


def read_parquet(path: str | Path, columns: list[str] | None = None) -> pa.Table:
    """Read any Parquet file with errors that name it; page checksums, if any, are verified,
    and so is the digest of the schema vslearn signs."""
    path = Path(path)
    if not path.exists():
        raise BadInput(path, "no such file")
    try:
        if columns is not None:
            check_schema_digest(pq.read_schema(path), path)
        table = pq.read_table(path, columns=columns, page_checksum_verification=True)
        if columns is None:
            check_schema_digest(table.schema, path)
        return table
    except (pa.ArrowInvalid, OSError, UnicodeDecodeError) as exc:
        if "CRC checksum" in str(exc):
            raise BadInput(path, CORRUPTED_PAGE) from None
        raise BadInput(path, f"not a readable Parquet file ({str(exc).splitlines()[0]})") from None
    except KeyError as exc:
        raise BadInput(path, f"no column {exc}") from None


def read_feature_table(path: str | Path) -> pa.Table:
    return validate_feature_table(read_parquet(path), path)


def columns_to_table(
    columns: Mapping[str, Iterable], schema: pa.Schema = FEATURE_SCHEMA
) -> pa.Table:
    """Build a contract table from numpy columns; missing feature columns must be given."""
    arrays = []
    names = []
    for f in schema:
        if f.name not in columns:
            raise KeyError(f"column {f.name!r} missing")
        arrays.append(
            pa.array(
                np.asarray(columns[f.name]) if f.type != pa.string() else list(columns[f.name]),
                type=f.type,
            )
        )
        names.append(f.name)
    for name, values in columns.items():
        if name not in schema.names:
            arrays.append(pa.array(values))
            names.append(name)
    return pa.table(arrays, names=names)


def table_to_numpy(table: pa.Table, columns: list[str]) -> np.ndarray:
    """Stack numeric columns as a float64 (rows x columns) array; nulls become NaN."""
    out = np.empty((table.num_rows, len(columns)), dtype=np.float64)
    for j, name in enumerate(columns):
        # cast in Arrow first: a null of a bool or int column becomes NaN, not None
        out[:, j] = table.column(name).cast(pa.float64()).to_numpy(zero_copy_only=False)
    return out


class FeatureTableWriter:
    """Stream row batches into one Parquet file; it appears under its name only on close().

    Memory stays bounded by one batch whatever the log size. Use as a context manager:
    an exception discards the partial file.
    """

    def __init__(self, path: str | Path, schema: pa.Schema = FEATURE_SCHEMA):
        self.path = Path(path)
        self.schema = schema = signed_schema(schema)
        self.rows = 0
        self._ctx = atomic_path(self.path)
        self._tmp = self._ctx.__enter__()
        self._writer = pq.ParquetWriter(
            self._tmp, schema, compression="zstd", write_page_checksum=True
        )

    def write(self, batch: pa.Table | Mapping[str, Iterable]) -> None:
        table = batch if isinstance(batch, pa.Table) else columns_to_table(batch, self.schema)
        table = table.select(self.schema.names).cast(self.schema)
        if table.num_rows:
            self._writer.write_table(table)
            self.rows += table.num_rows

    def close(self) -> Path:
        self._writer.close()
        self._ctx.__exit__(None, None, None)
        return self.path

    def abort(self, exc: BaseException | None = None) -> None:
        self._writer.close()
        self._ctx.__exit__(type(exc) if exc else RuntimeError, exc or RuntimeError("aborted"), None)

    def __enter__(self) -> FeatureTableWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            self.close()
        else:
            try:
                self.abort(exc)
            except BaseException:
                pass
        return False


def write_table_atomic(table: pa.Table, path: str | Path) -> Path:
    table = table.replace_schema_metadata(signed_schema(table.schema).metadata)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, compression="zstd", write_page_checksum=True)
    return Path(path)


# --------------------------------------------------------------------------- pipes
#: the file name that stands for stdin (an input table) or stdout (an output table)
STDIO = "-"


def is_stdio(path: str | Path | None) -> bool:
    return path is not None and str(path) == STDIO


def read_stdin_table() -> pa.Table:
    """The Parquet table piped on stdin, read whole into memory: Parquet's footer (the schema
    and where the columns are) is at the end, so a reader needs the whole file anyway, and
    every stage that reads a table holds it in memory; a temp file would only add a copy on
    disk and its cleanup."""
    import sys

    data = sys.stdin.buffer.read()
    if not data:
        raise BadInput(
            STDIO, "stdin is empty (expected a Parquet table, e.g. from extract --out -)"
        )
    try:
        table = pq.read_table(pa.BufferReader(data), page_checksum_verification=True)
        check_schema_digest(table.schema, STDIO)
        return table
    except (pa.ArrowInvalid, OSError, UnicodeDecodeError) as exc:
        if "CRC checksum" in str(exc):
            raise BadInput(STDIO, CORRUPTED_PAGE) from None
        problem = str(exc).splitlines()[0]
        raise BadInput(STDIO, f"stdin is not a readable Parquet table ({problem})") from None


def read_feature_table_arg(path: str | Path) -> pa.Table:
    """:func:`read_feature_table` of a file, or of stdin for ``-``."""
    if is_stdio(path):
        return validate_feature_table(read_stdin_table(), STDIO)
    return read_feature_table(path)


def check_stdout_free() -> None:
    """Binary Parquet on a terminal helps nobody: ``--out -`` wants a pipe or a file."""
    import sys

    if sys.stdout.isatty():
        raise BadInput(STDIO, "stdout is a terminal: pipe --out - into a command or a file")


def copy_to_stdout(path: str | Path) -> None:
    """The bytes of a finished table file onto stdout (written complete first: a failed run
    sends nothing down the pipe)."""
    import shutil
    import sys

    with open(path, "rb") as src:
        shutil.copyfileobj(src, sys.stdout.buffer, 1 << 20)
    sys.stdout.buffer.flush()
