"""Held-out tables fed to :class:`~vslearn.sysid.validate_stream.StreamedValidation`
chunk by chunk, with the in-memory path's rows, order and breaks.

Generic mode: the chunks and checks of :func:`~vslearn.sysid.moments.stream_generic`
(the same screening and messages), each chunk read with the row before it so that an
episode label compares with the previous chunk's last (each file its own run, as in
memory). Features mode: each observer's rows in file order, which is the in-memory
(log, episode, step) order where :mod:`vslearn.sysid.feature_stream` streams a table;
a chunk's first row of an observer continues its run unless
:func:`~vslearn.sysid.series.run_breaks` would break it there. Anything the in-memory
path would see differently (rows out of order, a target or column it would reject)
returns None: the caller validates in memory, with its messages.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vslearn.errors import BadInput, VslearnError
from vslearn.progress import log
from vslearn.sysid.validate_stream import StreamedValidation


def _model_columns(model: dict, inputs: list[str], outputs: list[str]):
    """Positions of the model's inputs and outputs among the data's (None: one lacks)."""
    if any(c not in inputs for c in model["inputs"]) or any(
        c not in outputs for c in model["outputs"]
    ):
        return None
    return [inputs.index(c) for c in model["inputs"]], [outputs.index(c) for c in model["outputs"]]


def _generic_rows(chunk) -> tuple[np.ndarray, np.ndarray]:
    """[u, y] of a chunk and True where a row starts an episode (the row before the chunk,
    read too, tells whether its first row does)."""
    from vslearn.logs.tables import table_to_numpy
    from vslearn.sysid.moments import read_rows
    from vslearn.sysid.series import value_changes

    c = chunk.columns
    before = max(chunk.start - 1, 0)
    channels = [*c.inputs, *c.outputs]
    names = list(dict.fromkeys([*channels, *([c.episode_column] if c.episode_column else [])]))
    table = read_rows(c.path, names, before, chunk.stop)
    raw = table_to_numpy(table, channels)
    if c.episode_column:
        breaks = value_changes(table.column(c.episode_column))
    else:
        breaks = np.zeros(table.num_rows, dtype=bool)
    skip = chunk.start - before
    breaks[:1] |= chunk.start == 0  # each file its own run
    return raw[skip:], breaks[skip:]


def validate_generic(model: dict, cva, paths, inputs, outputs, episode_column, name, chunk_rows):
    """The generic model's :class:`StreamedValidation` over Parquet files, and the data's
    source (BadInput as :func:`~vslearn.sysid.series.load_generic` raises it)."""
    from vslearn.sysid.moments import stream_generic

    series = stream_generic(paths, inputs, outputs, episode_column, name, chunk_rows=chunk_rows)
    cols = _model_columns(model, series.inputs, series.outputs)
    if cols is None:
        raise BadInput(
            series.source, f"None/{name}: the validation data lack columns the model uses"
        )
    cols_u, cols_y = cols
    m = series.m
    run = StreamedValidation(cva)
    for chunk in series.chunks:
        raw, breaks = _generic_rows(chunk)
        run.feed(raw[:, cols_u], raw[:, m:][:, cols_y], breaks)
    return run, series.source


def _resolved(model: dict, schema_names: list[str]):
    """(group, columns) of a model's target in a table, or None where the in-memory path
    would reject it."""
    from vslearn.sysid.series import _available, chosen_targets

    role, target = model["observer"], model["target"]
    try:
        [(_, group, cols)] = chosen_targets(role, [target], _available(role, schema_names))
    except VslearnError:
        return None
    if any(c not in schema_names for c in [f"{group}_visible", *cols]):
        return None
    return group, list(cols)


def _continues(prev, keys, finite_u0: bool) -> bool:
    """Whether an observer's first row of a chunk continues the run of its last row before
    (``prev``: its (log, episode, step) and whether its inputs were known)."""
    from vslearn.sysid.feature_stream import _key

    if prev is None:
        return False
    (log, episode, step), finite_before = prev
    log0, episode0, step0 = _key(keys, 0)
    return log0 == log and episode0 == episode and step0 == step + 1 and finite_u0 and finite_before


def _in_memory(why: str) -> None:
    log(f"identify: --validate: {why}: the held-out tables are read into memory")


def validate_features(models: list[dict], cvas: list, named, model_inputs, chunk_rows):
    """Each model's (:class:`StreamedValidation`, source) over the feature tables ``named``
    ((path, name) pairs, Parquet), one pass over their chunks; None where the in-memory path
    must validate (rows out of order, a target or column it rejects)."""
    from vslearn.logs.tables import check_feature_values, validate_feature_table
    from vslearn.sysid.feature_stream import (
        _breaks,
        _in_order,
        _key,
        _observer_rows,
        _read,
        _target,
    )
    from vslearn.sysid.moments import _open, chunks_of

    model_inputs = list(model_inputs)
    runs = [StreamedValidation(c) for c in cvas]
    sources: list[str | None] = [None] * len(models)
    observers = list(dict.fromkeys(m["observer"] for m in models))
    for path, name in named:
        try:
            pf = _open(str(path))
        except BadInput as exc:
            raise BadInput(name, exc.problem) from None
        schema = pf.schema_arrow
        validate_feature_table(schema.empty_table(), name)
        sizes = [pf.metadata.row_group(i).num_rows for i in range(pf.metadata.num_row_groups)]
        # per model, its target's (group, columns) and its columns' positions in this file
        found = [_resolved(model, list(schema.names)) for model in models]
        where = [
            f and _model_columns(m, model_inputs, f[1]) for m, f in zip(models, found, strict=True)
        ]
        prev: dict[str, tuple] = {}  # per observer: its last row in this file
        for chunk in chunks_of(None, sizes, chunk_rows):
            table = _read(str(path), name, lambda s: list(s.names), [(chunk.start, chunk.stop)])
            check_feature_values(table, name)
            for observer in observers:
                rows, part, u, keys = _observer_rows(table, name, observer, model_inputs)
                if rows.size == 0:
                    continue
                if not _in_order(keys) or (observer in prev and prev[observer][0] > _key(keys, 0)):
                    return _in_memory(f"the rows of observer {observer} are not in order")
                finite_u = np.isfinite(u).all(axis=1)
                breaks = _breaks(keys, finite_u)
                breaks[0] = not _continues(prev.get(observer), keys, bool(finite_u[0]))
                prev[observer] = (_key(keys, -1), bool(finite_u[-1]))
                for i, model in enumerate(models):
                    if model["observer"] != observer:
                        continue
                    if not where[i]:
                        return _in_memory(f"{name} lacks columns of {observer}/{model['target']}")
                    y = _target(part, name, *found[i])
                    runs[i].feed(u[:, where[i][0]], y[:, where[i][1]], breaks)
                    sources[i] = sources[i] or str(Path(name))
    return list(zip(runs, sources, strict=True))
