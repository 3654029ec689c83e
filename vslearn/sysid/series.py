"""The series a model is fitted on: one per (observer, target) of a feature table, or one of
any Parquet or CSV time series (generic mode), with constant and duplicated channels
screened out."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vslearn.errors import BadInput, VslearnError
from vslearn.progress import log

#: the paper's Table 1: the targets each observer models.
DEFAULT_TARGETS = {"shooter": ["ball", "goal", "passer"], "passer": ["ball", "shooter"]}


@dataclass
class Series:
    """One model's data: inputs, outputs (NaN where missing), episode labels, names."""

    source: str
    observer: str | None
    target: str
    u: np.ndarray
    y: np.ndarray
    episodes: np.ndarray
    inputs: list[str]
    outputs: list[str]
    dropped: list[str]


def check_model_inputs(names) -> tuple[str, ...]:
    """The features mode's model inputs (None: the default), each one that follows from the
    command."""
    from vslearn.actions import COMMAND_INPUTS, MODEL_INPUTS

    names = tuple(MODEL_INPUTS if names is None else names)
    unknown = [c for c in names if c not in COMMAND_INPUTS]
    if unknown or not names or len(set(names)) != len(names):
        raise VslearnError(
            f"model inputs must be distinct names from {', '.join(COMMAND_INPUTS)}, not "
            f"{', '.join(names) or 'none'}"
        )
    return names


def feature_series(
    loaded: list[tuple[Path, Any]],
    targets: dict[str, list[str]] | None = None,
    screen_columns: bool = True,
    model_inputs: tuple[str, ...] | None = None,
) -> list[Series]:
    """Cut the feature tables into one series per (observer, target); the inputs
    ``model_inputs`` (None: all of :data:`vslearn.actions.COMMAND_INPUTS`) are computed
    from the logged command."""
    from vslearn.actions import COMMAND_INPUTS, command_inputs
    from vslearn.logs.tables import (
        INPUT_COLUMNS,
        ROLES,
        TARGET_FEATURES,
        table_to_numpy,
        target_columns,
    )

    targets = targets or DEFAULT_TARGETS
    model_inputs = tuple(model_inputs or COMMAND_INPUTS)
    per_observer: dict[str, list] = {}
    for index, (path, table) in enumerate(loaded):
        observer = np.array(table.column("observer").to_pylist(), dtype=object)
        logs = np.array(table.column("log").to_pylist(), dtype=object)
        episode = table.column("episode").to_numpy(zero_copy_only=False)
        step = table.column("step").to_numpy(zero_copy_only=False)
        unknown = sorted(set(observer) - set(ROLES))
        if unknown:
            raise BadInput(path, f"unknown observer(s) {unknown} (expected {', '.join(ROLES)})")
        for role in ROLES:
            sel = np.flatnonzero(observer == role)
            if sel.size:
                per_observer.setdefault(role, []).append(
                    (path, index, table, sel, logs, episode, step)
                )
    if not per_observer:
        raise BadInput(loaded[0][0] if loaded else "INPUT", "the feature table has no rows")
    out: list[Series] = []
    for role in ROLES:
        parts = per_observer.get(role)
        if not parts:
            continue
        us, ys_by_group, keys, steps = [], {}, [], []
        for _path, index, table, sel, logs, episode, step in parts:
            _, log_code = np.unique(logs[sel].astype(str), return_inverse=True)
            order = np.lexsort((step[sel], episode[sel], log_code))
            rows = sel[order]
            commands = table_to_numpy(table.take(rows), INPUT_COLUMNS)
            us.append(command_inputs(commands, model_inputs))
            for group, cols in TARGET_FEATURES.items():
                vis = (
                    table.column(f"{group}_visible")
                    .to_numpy(zero_copy_only=False)[rows]
                    .astype(bool)
                )
                y = table_to_numpy(table.take(rows), cols)
                y[~vis] = np.nan
                ys_by_group.setdefault(group, []).append(y)
            keys.append(
                np.stack([np.full(rows.size, index), log_code[order], episode[rows]], axis=1)
            )
            steps.append(step[rows])
        u = np.concatenate(us)
        key = np.concatenate(keys)
        st = np.concatenate(steps)
        brk = np.ones(st.size, dtype=bool)
        brk[1:] = (key[1:] != key[:-1]).any(axis=1) | (st[1:] != st[:-1] + 1)
        episodes = np.cumsum(brk)
        source = str(parts[0][0])
        for target in targets.get(role, []):
            group = target_columns(target)
            if group not in TARGET_FEATURES or (group == "robot" and target == role):
                raise VslearnError(f"unknown target {target!r} for observer {role}")
            y = np.concatenate(ys_by_group[group])
            series = Series(
                source,
                role,
                target,
                u,
                y,
                episodes,
                list(model_inputs),
                list(TARGET_FEATURES[group]),
                [],
            )
            out.append(screened(series) if screen_columns else series)
    return out


def screened(s: Series) -> Series:
    """Drop constant and duplicated columns with a warning (the features-mode rule)."""
    from vslearn.sysid.channels import screen

    source, observer, target, u, y = s.source, s.observer, s.target, s.u, s.y
    inputs, outputs = s.inputs, s.outputs

    valid = np.isfinite(u).all(axis=1) & np.isfinite(y).all(axis=1)
    if valid.sum() == 0:
        raise BadInput(
            source,
            f"{observer}/{target}: the target is never visible with finite features "
            "(choose the models with --targets)",
        )
    problems = screen(u[valid], inputs, "input") + screen(y[valid], outputs, "output")
    drop_u = {p.index for p in problems if p.group == "input"}
    drop_y = {p.index for p in problems if p.group == "output"}
    if len(drop_y) == len(outputs):
        raise BadInput(
            source, f"{observer}/{target}: every output column is constant or duplicated"
        )
    for p in problems:
        log(f"identify: {observer}/{target}: warning: {p.describe()}; dropped")
    keep_u = [j for j in range(len(inputs)) if j not in drop_u]
    keep_y = [j for j in range(len(outputs)) if j not in drop_y]
    return Series(
        source=source,
        observer=observer,
        target=target,
        u=u[:, keep_u],
        y=y[:, keep_y],
        episodes=s.episodes,
        inputs=[inputs[j] for j in keep_u],
        outputs=[outputs[j] for j in keep_y],
        dropped=[p.name for p in problems],
    )


def read_any_table(path: Path):
    """A Parquet or CSV file as a pyarrow Table (BadInput naming the file otherwise)."""
    from vslearn.logs.tables import read_parquet

    if not path.exists():
        raise BadInput(path, "no such file")
    if path.is_dir():
        raise BadInput(path, "is a folder; generic mode reads .parquet or .csv files")
    if path.suffix == ".parquet":
        return read_parquet(path)
    if path.suffix == ".csv":
        import pyarrow as pa
        import pyarrow.csv as pcsv

        try:
            return pcsv.read_csv(path)
        except (pa.ArrowInvalid, OSError) as exc:
            raise BadInput(path, f"not a readable CSV file ({str(exc).splitlines()[0]})") from None
    raise BadInput(path, "generic mode reads .parquet or .csv files")


def numeric_columns(table, path: Path, columns: list[str]) -> np.ndarray:
    import pyarrow as pa

    from vslearn.logs.tables import table_to_numpy

    missing = [c for c in columns if c not in table.column_names]
    if missing:
        raise BadInput(
            path,
            f"unknown column(s) {', '.join(missing)} (the file has: "
            + ", ".join(table.column_names)
            + ")",
        )
    for c in columns:
        t = table.schema.field(c).type
        if not (
            pa.types.is_integer(t)
            or pa.types.is_floating(t)
            or pa.types.is_boolean(t)
            or pa.types.is_null(t)
        ):
            raise BadInput(path, f"column {c!r} is {t}, not numeric")
    return table_to_numpy(table, columns)


def load_generic(
    paths: list[Path], inputs: list[str], outputs: list[str], episode_column: str | None, name: str
) -> Series:
    """One series from Parquet/CSV files; each file (and each episode value) is its own run."""
    from vslearn.sysid.channels import screen

    dup = sorted({c for c in inputs + outputs if (inputs + outputs).count(c) > 1})
    if dup:
        raise VslearnError(f"column(s) {', '.join(dup)} named more than once in --inputs/--outputs")
    us, ys, eps = [], [], []
    offset = 0
    for path in paths:
        table = read_any_table(path)
        us.append(numeric_columns(table, path, inputs))
        ys.append(numeric_columns(table, path, outputs))
        if episode_column:
            if episode_column not in table.column_names:
                raise BadInput(path, f"unknown episode column {episode_column!r}")
            values = np.array(table.column(episode_column).to_pylist(), dtype=object).astype(str)
            brk = np.ones(values.size, dtype=bool)
            brk[1:] = values[1:] != values[:-1]
        else:
            brk = np.zeros(table.num_rows, dtype=bool)
            brk[:1] = True
        eps.append(np.cumsum(brk) + offset)
        offset = int(eps[-1][-1]) if eps[-1].size else offset
    u, y, episodes = np.concatenate(us), np.concatenate(ys), np.concatenate(eps)
    source = str(paths[0])
    valid = np.isfinite(u).all(axis=1) & np.isfinite(y).all(axis=1)
    problems = screen(u[valid], inputs, "input") + screen(y[valid], outputs, "output")
    if problems:
        raise BadInput(source, "; ".join(p.describe() for p in problems))
    return Series(
        source=source,
        observer=None,
        target=name,
        u=u,
        y=y,
        episodes=episodes,
        inputs=list(inputs),
        outputs=list(outputs),
        dropped=[],
    )


def targets_of(models: list[dict]) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for m in models:
        out.setdefault(m["observer"], []).append(m["target"])
    return out
