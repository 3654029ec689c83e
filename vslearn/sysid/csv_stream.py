"""A CSV time series for the out-of-core generic mode: copied block by block into a
temporary Parquet file (bounded memory: one block of the CSV and one row group at a
time), which :func:`~vslearn.sysid.moments.stream_generic` then reads in chunks.

The in-memory path reads a CSV with ``pyarrow.csv.read_csv``, which infers each column's
type from the whole file; a streaming reader infers it from the first block. So the
inputs and outputs are read as float64 (what the search reads them as), after the first
block has shown them numeric, and a file the streaming reader cannot convert the same way
(a boolean or text column, an episode column whose type changes further down, a missing
column, a file that is not CSV at all) returns None: the caller reads it into memory,
where it gets the in-memory path's model or its error message.
"""

from __future__ import annotations

from pathlib import Path

#: bytes of CSV per block the reader converts at a time (one thread; its readahead, a few
#: dozen blocks, is the memory this step takes: measured ~50 MB at 1 MB blocks, ~120 at 4)
BLOCK_BYTES = 1 << 20


def csv_as_parquet(
    path: Path,
    inputs: list[str],
    outputs: list[str],
    episode_column: str | None,
    out: Path,
) -> Path | None:
    """``out``: the columns ``inputs``, ``outputs`` (float64) and ``episode_column`` of the
    CSV ``path`` as Parquet, one row group per block; None when it cannot be streamed."""
    import pyarrow as pa
    import pyarrow.csv as pcsv
    import pyarrow.parquet as pq

    from vslearn.errors import BadInput
    from vslearn.sysid.series import check_numeric

    if not path.is_file():
        return None
    channels = [*inputs, *outputs]
    needed = list(dict.fromkeys([*channels, *([episode_column] if episode_column else [])]))
    read = pcsv.ReadOptions(block_size=BLOCK_BYTES, use_threads=False)
    try:
        # a Python file: with its own file reader Arrow reads far ahead of the conversion
        # (measured: its pool peaked at 94 MB on an 84 MB file), with a Python one 14 MB
        with open(path, "rb") as source:
            schema = pcsv.open_csv(source, read_options=read).schema
        check_numeric(schema, path, channels)
        if episode_column and episode_column not in schema.names:
            return None
        convert = pcsv.ConvertOptions(
            column_types={c: pa.float64() for c in channels}, include_columns=needed
        )
        with open(path, "rb") as source:
            reader = pcsv.open_csv(source, read_options=read, convert_options=convert)
            with pq.ParquetWriter(out, reader.schema) as writer:
                for batch in reader:
                    writer.write_batch(batch)
    except (BadInput, pa.ArrowInvalid, OSError, UnicodeDecodeError):
        out.unlink(missing_ok=True)
        return None
    return out
