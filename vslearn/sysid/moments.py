"""Out-of-core CVA statistics: a Parquet table read in chunks of rows, never whole.

Everything the l/AIC search reads of the data is a sum over rows or over windows: the
channels' count, mean and co-moments (screening and scaling, :class:`ChannelMoments`)
and, per (l, k), the windows used and possible and their sum and Gram matrix
(:class:`~vslearn.sysid.windows.WindowStats`). So a table is cut into chunks of at
most ``chunk_rows`` rows (along its row groups); each chunk is one task of the executor
(a path and a row range, the worker reads the rows itself) and the results are summed
in chunk order.

A window must not be lost or counted twice where a chunk boundary falls inside a run:
a chunk is read with the ``l + k - 1`` rows before it carried over and counts the windows
whose last row is its own, so a window that straddles the boundary is counted once, by
the chunk that holds its end. The first row read is an episode start for the chunk,
which removes no counted window (none reaches back beyond the rows carried over).

The channel moments take one pass, then each pass gives the windows of the next
:data:`HORIZONS_PER_PASS` values of l the search will try. Memory is
bounded by a chunk (and the Parquet row groups it overlaps), not by the table.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vslearn.errors import BadInput, VslearnError
from vslearn.sysid import windows
from vslearn.sysid.channels import ChannelMoments

#: the most rows of a chunk: 2^18 rows of 6 channels are 13 MB of float64 (a few such per
#: worker); chunk boundaries follow the file's row groups where they can (:func:`chunks_of`)
CHUNK_ROWS = 1 << 18
#: the (l, k) whose windows one pass over the chunks computes (the search asks for one l
#: at a time and stops early; the moments of an l are computed at most once)
HORIZONS_PER_PASS = 3
#: rows per Arrow batch while a chunk is read
BATCH_ROWS = 1 << 16


@dataclass(frozen=True)
class Columns:
    """What a worker reads of one file: the inputs, outputs and episode column."""

    path: str
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    episode_column: str | None


@dataclass(frozen=True)
class Chunk:
    """Rows ``start .. stop-1`` of one file (the windows ending there are this chunk's)."""

    columns: Columns
    start: int
    stop: int


def _open(path: str):
    import pyarrow as pa
    import pyarrow.parquet as pq

    from vslearn.logs.tables import CORRUPTED_PAGE, check_schema_digest

    try:
        pf = pq.ParquetFile(path, page_checksum_verification=True)
        check_schema_digest(pf.schema_arrow, path)
        return pf
    except (pa.ArrowInvalid, OSError, UnicodeDecodeError) as exc:
        if "CRC checksum" in str(exc):
            raise BadInput(path, CORRUPTED_PAGE) from None
        raise BadInput(path, f"not a readable Parquet file ({str(exc).splitlines()[0]})") from None


def read_rows(path: str, names: list[str], start: int, stop: int, pf=None):
    """Rows ``start .. stop-1`` of columns ``names`` of a Parquet file as a pyarrow Table,
    decoding only the row groups that hold them, one batch at a time (``pf``: the file
    already opened, when a task reads several ranges)."""
    import pyarrow as pa

    from vslearn.logs.tables import CORRUPTED_PAGE

    pf = pf or _open(path)
    meta = pf.metadata
    sizes = [meta.row_group(i).num_rows for i in range(meta.num_row_groups)]
    offsets = np.concatenate([[0], np.cumsum(sizes, dtype=np.int64)])
    groups = [i for i in range(len(sizes)) if offsets[i] < stop and offsets[i + 1] > start]
    schema = pf.schema_arrow
    schema = pa.schema([schema.field(c) for c in names])
    parts = []
    if groups:
        pos = int(offsets[groups[0]])
        try:
            for batch in pf.iter_batches(BATCH_ROWS, row_groups=groups, columns=names):
                lo, hi = max(start - pos, 0), min(stop - pos, batch.num_rows)
                if hi > lo:
                    parts.append(batch.slice(lo, hi - lo))
                pos += batch.num_rows
                if pos >= stop:
                    break
        except (pa.ArrowInvalid, OSError, UnicodeDecodeError) as exc:
            problem = str(exc).splitlines()[0]
            if "CRC checksum" in problem:
                raise BadInput(path, CORRUPTED_PAGE) from None
            raise BadInput(path, f"not a readable Parquet file ({problem})") from None
    return pa.Table.from_batches(parts, schema=schema)


def _read(columns: Columns, start: int, stop: int) -> tuple[np.ndarray, np.ndarray]:
    """Raw [u, y] (rows x (m+q)) and the episode starts of rows start..stop-1 (row 0 of the
    chunk always starts one)."""
    from vslearn.logs.tables import table_to_numpy
    from vslearn.sysid.series import value_changes

    channels = [*columns.inputs, *columns.outputs]
    episode = [columns.episode_column] if columns.episode_column else []
    names = list(dict.fromkeys([*channels, *episode]))
    table = read_rows(columns.path, names, start, stop)
    raw = table_to_numpy(table, channels)
    if columns.episode_column:
        breaks = value_changes(table.column(columns.episode_column))
    else:
        breaks = np.zeros(table.num_rows, dtype=bool)
        breaks[:1] = True
    return raw, breaks


def _valid(raw: np.ndarray) -> np.ndarray:
    return np.isfinite(raw).all(axis=1)


def channel_task(chunk: Chunk) -> ChannelMoments:
    """Executor task: the moments of the valid rows [u, y] of one chunk (raw units)."""
    raw, _ = _read(chunk.columns, chunk.start, chunk.stop)
    return ChannelMoments.of(raw[_valid(raw)])


def window_task(
    task: tuple[Chunk, list[tuple[int, int]], np.ndarray, np.ndarray],
) -> list[windows.WindowStats]:
    """Executor task: for each (l, k), the windows of l past and k future rows that end in
    one chunk, on the data centred and scaled by (mean, scale); the chunk is read once."""
    chunk, horizons, mean, scale = task
    carry = max(l + k - 1 for l, k in horizons)  # noqa: E741
    first = max(0, chunk.start - carry)  # the rows carried over from the chunk before
    raw, breaks = _read(chunk.columns, first, chunk.stop)
    valid = _valid(raw)
    x = (raw - mean) / scale
    x[~valid] = 0.0
    ids = windows.run_ids(valid, breaks)
    # BLAS threads: the caller's limit (CVASearch.fit_data), which forked workers inherit
    return [
        windows.window_stats(x, ids, breaks, l, k, last_from=chunk.start - first)
        for l, k in horizons  # noqa: E741
    ]


#: tasks per call of the executor: their results wait in memory until summed, so a pass
#: over a table of any size holds at most this many (each a Gram matrix of a few 100 kB)
TASKS_PER_WAVE = 64


def summed_map(executor, fn, items: list, add, start, description: str):
    """``start`` + fn(item) for every item, in item order, mapped on the executor in waves
    of :data:`TASKS_PER_WAVE` (memory bounded whatever the number of chunks)."""
    total = start
    for a in range(0, len(items), TASKS_PER_WAVE):
        wave = items[a : a + TASKS_PER_WAVE]
        total = functools.reduce(add, executor.map(fn, wave, description, unit="chunks"), total)
    return total


class _InProcess:
    """The executor interface in the calling process (when none is given)."""

    def map(self, fn, items, description="", unit="items", sizes=None):
        return [fn(item) for item in items]


@dataclass
class StreamedSeries:
    """A series in Parquet files, prepared for the search without being loaded: the fields
    of :class:`~vslearn.sysid.cva.Prepared` that the search reads, and
    :meth:`window_stats`, one pass over the chunks on the executor."""

    source: str
    observer: str | None
    target: str
    chunks: list[Chunk]
    m: int
    q: int
    input_mean: np.ndarray
    input_scale: np.ndarray
    output_mean: np.ndarray
    output_scale: np.ndarray
    input_names: list[str]
    output_names: list[str]
    n_samples: int
    n_rows: int
    executor: Any = field(default_factory=_InProcess, repr=False)
    dropped: list[str] = field(default_factory=list)
    #: the executor task of a pass, (chunk, horizons, mean, scale) -> [WindowStats]: a
    #: generic table's or a feature table's series (vslearn.sysid.feature_stream)
    window_fn: Any = field(default=None, repr=False)
    _planned: list = field(default_factory=list, repr=False)  # the (l, k) to come
    _ready: dict = field(default_factory=dict, repr=False)  # stats of this pass not yet asked

    @property
    def inputs(self) -> list[str]:
        return self.input_names

    @property
    def outputs(self) -> list[str]:
        return self.output_names

    def plan(self, horizons: list[tuple[int, int]]) -> None:
        """The (l, k) the search will ask for, in order: each pass reads the chunks once
        for the next :data:`HORIZONS_PER_PASS` of them."""
        self._planned = list(horizons)

    def window_stats(self, l: int, k: int) -> windows.WindowStats:  # noqa: E741
        if (l, k) not in self._ready:
            planned = self._planned
            after = planned[planned.index((l, k)) + 1 :] if (l, k) in planned else []
            horizons = [(l, k), *after[: HORIZONS_PER_PASS - 1]]
            mean = np.concatenate([self.input_mean, self.output_mean])
            scale = np.concatenate([self.input_scale, self.output_scale])
            summed = summed_map(
                self.executor,
                self.window_fn or window_task,
                [(c, horizons, mean, scale) for c in self.chunks],
                lambda a, b: [x + y for x, y in zip(a, b, strict=True)],
                [windows.WindowStats.empty((h[0] + h[1]) * (self.m + self.q)) for h in horizons],
                f"identify: windows of l={', '.join(str(h[0]) for h in horizons)}",
            )
            self._ready = dict(zip(horizons, summed, strict=True))
        return self._ready.pop((l, k))


def chunks_of(columns: Columns, row_groups: list[int], chunk_rows: int) -> list[Chunk]:
    """Chunks of at most ``chunk_rows`` rows that start and end at row-group boundaries
    where they can (consecutive small groups together; a larger group cut in equal
    parts), so that no row group is decoded for two chunks when it need not be."""
    if chunk_rows < 1:
        raise ValueError("chunk_rows must be >= 1")
    chunks: list[Chunk] = []
    start = stop = 0
    for size in row_groups:
        if stop > start and stop - start + size > chunk_rows:
            chunks.append(Chunk(columns, start, stop))
            start = stop
        if size > chunk_rows:
            parts = -(-size // chunk_rows)
            edges = [start + size * i // parts for i in range(parts + 1)]
            chunks += [Chunk(columns, a, b) for a, b in zip(edges[:-1], edges[1:], strict=True)]
            start = stop = start + size
        else:
            stop += size
    if stop > start:
        chunks.append(Chunk(columns, start, stop))
    return chunks


def stream_generic(
    paths: list[Path],
    inputs: list[str],
    outputs: list[str],
    episode_column: str | None,
    name: str,
    *,
    executor=None,
    chunk_rows: int = CHUNK_ROWS,
) -> StreamedSeries:
    """:func:`~vslearn.sysid.series.load_generic` for Parquet files, out of core: the same
    checks (BadInput naming the file), the same screening and scaling, from one pass of
    channel moments; each file is its own run, as there."""
    from vslearn.sysid.series import check_generic_columns, check_numeric

    check_generic_columns(inputs, outputs)
    if not outputs:
        raise VslearnError("give at least one output column")
    chunks: list[Chunk] = []
    n_rows = 0
    for path in paths:
        path = Path(path)
        if not path.exists():
            raise BadInput(path, "no such file")
        if path.is_dir() or path.suffix != ".parquet":
            raise BadInput(path, "the out-of-core path reads .parquet files")
        pf = _open(str(path))
        schema = pf.schema_arrow
        check_numeric(schema, path, inputs)
        check_numeric(schema, path, outputs)
        if episode_column and episode_column not in schema.names:
            raise BadInput(path, f"unknown episode column {episode_column!r}")
        columns = Columns(str(path), tuple(inputs), tuple(outputs), episode_column)
        meta = pf.metadata
        groups = [meta.row_group(i).num_rows for i in range(meta.num_row_groups)]
        chunks += chunks_of(columns, groups, chunk_rows)
        n_rows += meta.num_rows
    executor = executor or _InProcess()
    width = len(inputs) + len(outputs)
    moments = summed_map(
        executor,
        channel_task,
        chunks,
        ChannelMoments.merge,
        ChannelMoments.of(np.zeros((0, width))),
        "identify: channel moments",
    )
    m = len(inputs)
    source = str(paths[0])
    u_mom, y_mom = moments.select(range(m)), moments.select(range(m, m + len(outputs)))
    problems = u_mom.screen(list(inputs), "input") + y_mom.screen(list(outputs), "output")
    if problems:
        raise BadInput(source, "; ".join(p.describe() for p in problems))
    imean, iscale = u_mom.mean_scale()
    omean, oscale = y_mom.mean_scale()
    return StreamedSeries(
        source=source,
        observer=None,
        target=name,
        chunks=chunks,
        m=m,
        q=len(outputs),
        input_mean=imean,
        input_scale=iscale,
        output_mean=omean,
        output_scale=oscale,
        input_names=list(inputs),
        output_names=list(outputs),
        n_samples=moments.n,
        n_rows=n_rows,
        executor=executor,
    )
