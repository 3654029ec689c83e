"""The features mode out of core: a feature table's (observer, target) series from Parquet
files read in chunks of rows, never whole, with the in-memory path's model.

The in-memory path (:func:`~vslearn.sysid.series.feature_series`) takes each observer's
rows of a table in (log, episode, step) order and breaks its runs at file, log and
episode changes, step gaps, unknown inputs and invisible targets. Here a chunk is a row
range of one file; its worker reads the rows and keeps one observer's. Where every
observer's rows already come in that order in the file (vslearn's tables do: extract
writes them so), the file order is the in-memory order and windows break where they
break there (the same :func:`~vslearn.sysid.series.run_breaks`). A table that
interleaves observers is fine; one whose rows of an observer are out of order is read
into memory instead (:func:`stream_features` returns None).

A window across a chunk boundary is counted once, by the chunk of its last row, as in
:mod:`vslearn.sysid.moments`; the rows carried over are the observer's last
``carry`` rows before the chunk, wherever they are in the file (the first pass records
where each chunk's last ``carry`` rows of each observer are), read as a few short row
ranges. The first pass also gives every (observer, target) its channel moments (the
screening, the scaling), the rows a target is seen in, and the order check.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vslearn.errors import BadInput, VslearnError
from vslearn.progress import log
from vslearn.sysid import windows
from vslearn.sysid.channels import ChannelMoments, DegenerateChannelError
from vslearn.sysid.moments import CHUNK_ROWS, StreamedSeries, _open, chunks_of, read_rows

#: carried rows closer than this in the file are read as one row range (the rows of the
#: other observers between them are read and dropped)
RANGE_GAP = 256


@dataclass(frozen=True)
class FeatureChunk:
    """Rows ``start .. stop-1`` of the ``file``-th feature table (``name``: what errors call
    it; each table is runs of its own, as in memory)."""

    file: int
    path: str
    name: str
    start: int
    stop: int


@dataclass(frozen=True)
class Selection:
    """What one series reads of an observer's rows: every model input (an unknown one breaks
    the run), the ones kept, the target's column group and its kept output columns."""

    observer: str
    model_inputs: tuple[str, ...]
    keep_inputs: tuple[int, ...]
    group: str
    outputs: tuple[str, ...]


@dataclass(frozen=True)
class SeriesChunk:
    """A window task's rows: its chunk, and the row ranges holding the observer's carried
    rows (the ``carry`` rows of the observer just before the chunk)."""

    chunk: FeatureChunk
    carried: tuple[tuple[int, int], ...]
    selection: Selection


@dataclass
class ObserverPart:
    """What the first pass learns of one observer's rows in one chunk."""

    rows: int
    first: tuple
    last: tuple
    ordered: bool
    tail: np.ndarray  # file row numbers of its last ``carry`` rows
    #: per (group, columns): the moments of [u, y] and the rows the target is seen with u known
    moments: dict[tuple, ChannelMoments] = field(default_factory=dict)
    seen: dict[tuple, int] = field(default_factory=dict)


def _names(schema, model_inputs, observer_groups) -> list[str]:
    """The columns a window task reads: the keys, the inputs' sources, the targets'."""
    from vslearn.actions import COMMAND_INPUTS
    from vslearn.logs.tables import INPUT_COLUMNS

    names = ["observer", "log", "episode", "step"]
    names += [*INPUT_COLUMNS] if any(c in COMMAND_INPUTS for c in model_inputs) else []
    names += [c for c in model_inputs if c not in COMMAND_INPUTS]
    for group, cols in observer_groups:
        names += [f"{group}_visible", *cols]
    return [c for c in dict.fromkeys(names) if c in schema.names]


def _read(path: str, name: str, columns_of, ranges) -> object:
    """The rows of ``ranges`` (in order) of the columns ``columns_of(schema)`` as one
    table, with the file's metadata; errors name the table by ``name``."""
    import pyarrow as pa

    try:
        pf = _open(path)
        schema = pf.schema_arrow
        columns = columns_of(schema)
        parts = [read_rows(path, columns, a, b, pf) for a, b in ranges if b > a]
        if not parts:
            parts = [read_rows(path, columns, 0, 0, pf)]
    except BadInput as exc:
        raise BadInput(name, exc.problem) from None
    return pa.concat_tables(parts).replace_schema_metadata(schema.metadata)


def _text(column):
    """A text column as the in-memory path reads it (``astype(str)``: a null is "None")."""
    import pyarrow.compute as pc

    return pc.fill_null(column.cast("string"), "None")


def _observer_rows(table, name: str, observer: str, model_inputs) -> tuple:
    """(rows, part, u, keys) of one observer's rows of a table, in file order: their row
    numbers in the table, the table of them, the model inputs, and (log codes, log names,
    episode, step), the log as a code per row and the name of each code."""
    import pyarrow.compute as pc

    from vslearn.sysid.series import _input_columns

    mask = pc.equal(_text(table.column("observer")), observer)
    rows = np.flatnonzero(mask.to_numpy(zero_copy_only=False))
    part = table.filter(mask)
    logs = pc.dictionary_encode(_text(part.column("log"))).combine_chunks()
    codes = logs.indices.to_numpy(zero_copy_only=False).astype(np.int64)
    names = logs.dictionary.to_pylist()
    episode = part.column("episode").to_numpy(zero_copy_only=False)
    step = part.column("step").to_numpy(zero_copy_only=False)
    u = _input_columns(part, None, tuple(model_inputs), Path(name))
    return rows, part, u, (codes, names, episode, step)


def _target(part, name: str, group: str, cols) -> np.ndarray:
    """The target's columns, NaN where it is not visible (as the in-memory path reads them)."""
    from vslearn.sysid.series import numeric_columns

    vis = part.column(f"{group}_visible").to_numpy(zero_copy_only=False).astype(bool)
    y = numeric_columns(part, Path(name), list(cols))
    y[~vis] = np.nan
    return y


def _breaks(keys: tuple, finite_u: np.ndarray) -> np.ndarray:
    from vslearn.sysid.series import run_breaks

    codes, _, episode, step = keys
    return run_breaks(np.stack([codes, episode], axis=1), step, finite_u)


def _in_order(keys: tuple) -> bool:
    """Whether (log, episode, step) never decreases: the order the in-memory path sorts
    the rows into (its sort is stable, so equal keys keep the file order)."""
    codes, names, episode, step = keys
    if codes.size < 2:
        return True
    same = codes[1:] == codes[:-1]
    changes = np.flatnonzero(~same)  # a log changes: its name must come later
    if any(names[codes[i]] > names[codes[i + 1]] for i in changes):
        return False
    e0, e1, s0, s1 = episode[:-1], episode[1:], step[:-1], step[1:]
    up = ~same | (e0 < e1) | ((e0 == e1) & (s0 <= s1))
    return bool(up.all())


def _key(keys: tuple, i: int) -> tuple:
    codes, names, episode, step = keys
    return (str(names[codes[i]]), int(episode[i]), int(step[i]))


def groups_of(observer: str, schema) -> list[tuple[str, list[str]]]:
    """The column groups an observer's rows can model in a table with ``schema`` (those whose
    columns it has, numeric: the others are checked when chosen)."""
    from vslearn.sysid.series import _available, check_numeric

    out = {}
    for group, cols in _available(observer, list(schema.names)).values():
        if f"{group}_visible" not in schema.names:
            continue
        try:
            check_numeric(schema, Path("-"), cols)
        except BadInput:
            continue
        out[group] = cols
    return list(out.items())


def scan_task(task: tuple[FeatureChunk, tuple[str, ...], int]) -> dict[str, ObserverPart]:
    """Executor task (first pass): per observer of one chunk, its rows' order, the file
    rows of its last ``carry`` rows, and per column group the moments of [u, y] over the
    rows where both are known and the rows the target is seen in."""
    from vslearn.logs.tables import check_feature_values

    chunk, model_inputs, carry = task
    # every column: the values check reads the contract's, the targets may be any
    table = _read(chunk.path, chunk.name, lambda s: list(s.names), [(chunk.start, chunk.stop)])
    schema = table.schema
    check_feature_values(table, chunk.name)
    observers = sorted(set(_text(table.column("observer")).unique().to_pylist()))
    out: dict[str, ObserverPart] = {}
    for observer in observers:
        rows, part, u, keys = _observer_rows(table, chunk.name, observer, model_inputs)
        if rows.size == 0:
            continue
        finite_u = np.isfinite(u).all(axis=1)
        found = ObserverPart(
            rows=int(rows.size),
            first=_key(keys, 0),
            last=_key(keys, -1),
            ordered=_in_order(keys),
            tail=chunk.start + rows[-carry:],
        )
        for group, cols in groups_of(observer, schema):
            y = _target(part, chunk.name, group, cols)
            valid = finite_u & np.isfinite(y).all(axis=1)
            found.moments[group, tuple(cols)] = ChannelMoments.of(np.hstack([u, y])[valid])
            found.seen[group, tuple(cols)] = int((finite_u & np.isfinite(y).any(axis=1)).sum())
        out[observer] = found
    return out


def _series_rows(item: SeriesChunk) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """[u, y] of the kept columns, the run breaks and the valid rows of one window task's
    rows (the carried ones first), and how many rows were carried."""
    chunk, sel = item.chunk, item.selection
    cols = list(sel.outputs)
    ranges = [*item.carried, (chunk.start, chunk.stop)]
    table = _read(
        chunk.path,
        chunk.name,
        lambda schema: _names(schema, sel.model_inputs, [(sel.group, cols)]),
        ranges,
    )
    rows, part, u, keys = _observer_rows(table, chunk.name, sel.observer, sel.model_inputs)
    carried = int(np.searchsorted(rows, table.num_rows - (chunk.stop - chunk.start)))
    brk = _breaks(keys, np.isfinite(u).all(axis=1))
    raw = np.hstack([u[:, list(sel.keep_inputs)], _target(part, chunk.name, sel.group, cols)])
    return raw, brk, np.isfinite(raw).all(axis=1), carried


def series_moments_task(item: SeriesChunk) -> ChannelMoments:
    """Executor task: the moments of a series' kept columns over the rows of one chunk
    where they are all known (once columns are dropped, the rows the fit uses)."""
    raw, _, valid, carried = _series_rows(item)
    return ChannelMoments.of(raw[carried:][valid[carried:]])


def series_window_task(task) -> list[windows.WindowStats]:
    """Executor task: :func:`~vslearn.sysid.moments.window_task` for one series of a
    feature table: for each (l, k), the windows of the observer's rows that end in the
    chunk, on the data centred and scaled by (mean, scale)."""
    item, horizons, mean, scale = task
    raw, brk, valid, carried = _series_rows(item)
    x = (raw - mean) / scale
    x[~valid] = 0.0
    ids = windows.run_ids(valid, brk)
    return [windows.window_stats(x, ids, brk, l, k, last_from=carried) for l, k in horizons]  # noqa: E741


def search_carry(search) -> int:
    """The rows a chunk must carry over for every (l, k) the search may try."""
    ls = list(search.ls) if search.ls is not None else list(range(1, search.lmax + 1))
    return max([l + (search.k or l) - 1 for l in ls] or [1])  # noqa: E741


def total_rows(paths: list[Path]) -> int:
    """The rows of Parquet files from their footers (0 for one that cannot be read: the
    in-memory path, which reads it, says what is wrong with it)."""
    total = 0
    for path in paths:
        try:
            total += _open(str(path)).metadata.num_rows
        except BadInput:
            return 0
    return total


def _ranges(positions: np.ndarray) -> tuple[tuple[int, int], ...]:
    if positions.size == 0:
        return ()
    cut = np.flatnonzero(np.diff(positions) > RANGE_GAP)
    starts = positions[np.r_[0, cut + 1]]
    ends = positions[np.r_[cut, positions.size - 1]] + 1
    return tuple((int(a), int(b)) for a, b in zip(starts, ends, strict=True))


@dataclass
class _Scan:
    """The first pass over the files: their chunks and, per chunk, its observers' parts."""

    files: list[tuple[int, str, object]]  # (index, name, schema)
    chunks: list[FeatureChunk]
    parts: list[dict[str, ObserverPart]]

    def observer_parts(self, observer: str) -> list[tuple[int, ObserverPart]]:
        return [(i, p[observer]) for i, p in enumerate(self.parts) if observer in p]

    def in_order(self, observer: str) -> bool:
        """Whether the observer's rows are in order within every chunk and across chunks."""
        before: dict[int, tuple] = {}
        for i, part in self.observer_parts(observer):
            file = self.chunks[i].file
            if not part.ordered or (file in before and before[file] > part.first):
                return False
            before[file] = part.last
        return True

    def series_chunks(self, observer: str, selection: Selection, carry: int) -> list:
        """One window task per chunk holding the observer's rows, with its carried rows."""
        out = []
        tails: dict[int, np.ndarray] = {}
        for i, part in self.observer_parts(observer):
            chunk = self.chunks[i]
            carried = tails.get(chunk.file, np.zeros(0, dtype=np.int64))[-carry:]
            out.append(SeriesChunk(chunk, _ranges(carried), selection))
            tails[chunk.file] = np.concatenate([carried, part.tail])[-carry:]
        return out


def _append(done: list, part) -> list:
    done.append(part)
    return done


def _scan(files, model_inputs, carry, executor, chunk_rows) -> _Scan:
    from vslearn.logs.tables import validate_feature_table
    from vslearn.sysid.moments import summed_map

    opened, chunks = [], []
    for index, (path, name) in enumerate(files):
        try:
            pf = _open(str(path))
        except BadInput as exc:
            raise BadInput(name, exc.problem) from None
        schema = pf.schema_arrow
        validate_feature_table(schema.empty_table(), name)  # the contract's columns, types
        opened.append((index, name, schema))
        meta = pf.metadata
        sizes = [meta.row_group(i).num_rows for i in range(meta.num_row_groups)]
        chunks += [
            FeatureChunk(index, str(path), name, c.start, c.stop)
            for c in chunks_of(None, sizes, chunk_rows)
        ]
    parts = summed_map(
        executor,
        scan_task,
        [(c, tuple(model_inputs), carry) for c in chunks],
        _append,
        [],
        "identify: channel moments",
    )
    return _Scan(opened, chunks, parts)


def stream_features(
    files: list[tuple[Path, str]],
    targets: dict[str, list[str]] | None,
    model_inputs: tuple[str, ...] | None,
    carry: int,
    *,
    executor=None,
    chunk_rows: int = CHUNK_ROWS,
) -> list[StreamedSeries] | None:
    """:func:`~vslearn.sysid.series.feature_series` (strict, columns screened) for Parquet
    feature tables ``files`` ((path, name) pairs), out of core: the same series, checks and
    messages, each a :class:`~vslearn.sysid.moments.StreamedSeries` whose windows carry
    ``carry`` rows over chunk boundaries. None when an observer's rows are not in (log,
    episode, step) order in a file (the caller reads the tables into memory)."""
    from vslearn.logs.tables import INPUTS_KEY, ROLES
    from vslearn.sysid.moments import _InProcess
    from vslearn.sysid.series import (
        MIN_FRAMES,
        _available,
        check_numeric,
        check_targets,
        chosen_targets,
        observer_order,
        wanted_targets,
    )
    from vslearn.sysid.series import default_inputs as table_default_inputs

    executor = executor or _InProcess()
    schemas = []
    for path, name in files:
        try:
            schemas.append((Path(name), _open(str(path)).schema_arrow))
        except BadInput as exc:
            raise BadInput(name, exc.problem) from None
    model_inputs = tuple(model_inputs or table_default_inputs(schemas))
    scan = _scan(files, model_inputs, carry, executor, chunk_rows)
    found = {o for part in scan.parts for o in part}
    observers = observer_order(found, files[0][1] if files else "INPUT")
    for observer in observers:
        if not scan.in_order(observer):
            log(
                f"identify: the rows of observer {observer} are not in (log, episode, step) "
                "order: the tables are read into memory (sort them to read them out of core)"
            )
            return None
    check_targets(targets, found, observers, files[0][1])
    out: list[StreamedSeries] = []
    for role in observers:
        with_role = {scan.chunks[i].file for i, _ in scan.observer_parts(role)}
        holding = [f for f in scan.files if f[0] in with_role]
        foreign = role not in ROLES or any(INPUTS_KEY in (s.metadata or {}) for *_, s in holding)
        available = _available(role, list(holding[0][2].names))
        wanted = wanted_targets(role, targets, foreign)
        chosen = chosen_targets(role, wanted, available)
        for _, group, cols in chosen:
            for _, name, schema in holding:
                missing = [c for c in [f"{group}_visible", *cols] if c not in schema.names]
                if missing:
                    raise BadInput(name, f"{role}: no column(s) {', '.join(missing)}")
                check_numeric(schema, Path(name), list(cols))
        parts = [p for _, p in scan.observer_parts(role)]
        source = holding[0][1]
        if any((g, tuple(c)) not in p.moments for _, g, c in chosen for p in parts):
            log(
                f"identify: {role}: the tables' target columns differ: the tables are read "
                "into memory"
            )
            return None
        for target, group, cols in chosen:
            both = sorted(set(model_inputs) & set(cols))
            if both:
                raise VslearnError(
                    f"{role}/{target}: {', '.join(both)} cannot be a model input and an output"
                )
            if wanted is None:
                seen = sum(p.seen[group, tuple(cols)] for p in parts)
                if seen < MIN_FRAMES:
                    log(
                        f"identify: {role}/{target}: skipped, seen in {seen} frame(s) with "
                        f"known inputs (fewer than {MIN_FRAMES}; --targets chooses the models)"
                    )
                    continue
            series = _series(scan, role, target, group, cols, model_inputs, source, carry, executor)
            out.append(series)
    if not out:
        raise BadInput(
            files[0][1],
            f"no target is seen in {MIN_FRAMES} frames with known inputs "
            f"(observers: {', '.join(observers)}; choose the models with --targets)",
        )
    return out


def _series(scan, role, target, group, cols, model_inputs, source, carry, executor):
    """One screened series (:func:`~vslearn.sysid.series.screened`'s rule and messages)."""
    from vslearn.sysid.moments import summed_map
    from vslearn.sysid.series import kept_columns, never_visible

    parts = [p for _, p in scan.observer_parts(role)]
    m0 = len(model_inputs)
    moments = ChannelMoments.of(np.zeros((0, m0 + len(cols))))
    for part in parts:
        moments = moments.merge(part.moments[group, tuple(cols)])
    if moments.n == 0:
        raise never_visible(source, role, target)
    inputs, outputs = list(model_inputs), list(cols)
    problems = moments.select(range(m0)).screen(inputs, "input") + moments.select(
        range(m0, m0 + len(cols))
    ).screen(outputs, "output")
    keep_u, keep_y = kept_columns(source, role, target, problems, m0, len(outputs))
    selection = Selection(
        role, tuple(model_inputs), tuple(keep_u), group, tuple(outputs[j] for j in keep_y)
    )
    chunks = scan.series_chunks(role, selection, carry)
    kept = moments.select([*keep_u, *(m0 + j for j in keep_y)])
    if problems:  # the rows with every kept column known: maybe more than before
        width = len(keep_u) + len(keep_y)
        kept = summed_map(
            executor,
            series_moments_task,
            chunks,
            ChannelMoments.merge,
            ChannelMoments.of(np.zeros((0, width))),
            f"identify: {role}/{target}: channel moments",
        )
        names_u, names_y = [inputs[j] for j in keep_u], [outputs[j] for j in keep_y]
        again = kept.select(range(len(keep_u))).screen(names_u, "input") + kept.select(
            range(len(keep_u), width)
        ).screen(names_y, "output")
        if again:
            raise BadInput(
                source,
                f"{role}/{target}: {DegenerateChannelError(again)} "
                "(choose the models with --targets)",
            )
    imean, iscale = kept.select(range(len(keep_u))).mean_scale()
    omean, oscale = kept.select(range(len(keep_u), len(keep_u) + len(keep_y))).mean_scale()
    return StreamedSeries(
        source=source,
        observer=role,
        target=target,
        chunks=chunks,
        m=len(keep_u),
        q=len(keep_y),
        input_mean=imean,
        input_scale=iscale,
        output_mean=omean,
        output_scale=oscale,
        input_names=[inputs[j] for j in keep_u],
        output_names=[outputs[j] for j in keep_y],
        n_samples=kept.n,
        n_rows=sum(p.rows for p in parts),
        executor=executor,
        dropped=[p.name for p in problems],
        window_fn=series_window_task,
    )
