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


#: the fewest frames (target visible, every input finite) an (observer, target) needs to be
#: fitted by default when its observer is not one of the soccer world's roles.
MIN_FRAMES = 30


def check_model_inputs(names) -> tuple[str, ...]:
    """The features mode's model inputs, as given (None: the table's); whether each is a
    column of the table (or ``u_turn``) is checked against the table."""
    names = tuple(str(c).strip() for c in names) if names is not None else ()
    if not names or not all(names) or len(set(names)) != len(names):
        raise VslearnError(
            "model inputs must be distinct column names of the table, or u_turn (u_v * u_phi), "
            f"not {', '.join(names) or 'none'}"
        )
    return names


def declared_inputs(table) -> list[str] | None:
    """The command columns a table declares (``vslearn.inputs``), None for vslearn's own."""
    from vslearn.logs.tables import INPUTS_KEY, table_inputs

    if INPUTS_KEY not in (table.schema.metadata or {}):
        return None
    return table_inputs(table)


def default_inputs(loaded: list[tuple[Path, Any]]) -> tuple[str, ...]:
    """The model inputs when none are given: the tables' (``table_inputs``: their cmd_
    columns, else u_v, u_phi), which must be the same in every table."""
    from vslearn.logs.tables import table_inputs

    found = [(path, table_inputs(table)) for path, table in loaded]
    if not found:
        from vslearn.actions import MODEL_INPUTS

        return MODEL_INPUTS
    path, first = found[0]
    for other, names in found[1:]:
        if names != first:
            raise BadInput(
                other,
                f"its inputs {', '.join(names)} differ from {', '.join(first)} of {path}; "
                "choose them with --model-inputs",
            )
    return tuple(first)


def _available(observer: str, columns: list[str]) -> dict[str, tuple[str, list[str]]]:
    """{target name: (column group, feature columns)} an observer's rows can model: the
    contract's ball, goal and robot (named by the other role for a soccer role), and any
    other prefix P with a ``P_visible`` column and numeric ``P_...`` columns."""
    from vslearn.logs.tables import ROLES, TARGET_FEATURES, target_name

    out: dict[str, tuple[str, list[str]]] = {}
    for group, cols in TARGET_FEATURES.items():
        name = target_name(observer, group) if observer in ROLES else group
        out[name] = (group, list(cols))
    known = {c for cols in TARGET_FEATURES.values() for c in cols}
    for c in columns:
        if not c.endswith("_visible"):
            continue
        group = c[: -len("_visible")]
        if group in TARGET_FEATURES or group in out:
            continue
        cols = [x for x in columns if x.startswith(group + "_") and x != c and x not in known]
        if cols:
            out[group] = (group, cols)
    return out


def _resolve(observer: str, target: str, available: dict) -> tuple[str, list[str]]:
    """(column group, columns) of an asked-for target (VslearnError naming the choices)."""
    from vslearn.logs.tables import TARGET_FEATURES, target_columns

    if target in available:
        return available[target]
    group = target_columns(target)  # the soccer roles name the robot columns
    if group == "robot" and target != observer:
        return "robot", list(TARGET_FEATURES["robot"])
    raise VslearnError(
        f"unknown target {target!r} for observer {observer} (its targets: {', '.join(available)})"
    )


def _input_columns(table, rows, names: tuple[str, ...], path) -> np.ndarray:
    """The model inputs of ``rows`` (None: every row): u_v, u_phi, u_turn from the soccer
    command, any other name a numeric column of the table (NaN where missing)."""
    from vslearn.actions import COMMAND_INPUTS, command_inputs
    from vslearn.logs.tables import INPUT_COLUMNS, table_inputs, table_to_numpy

    part = table if rows is None else table.take(rows)
    missing = [c for c in names if c not in COMMAND_INPUTS and c not in table.column_names]
    if missing:
        raise BadInput(
            path,
            f"model inputs {', '.join(missing)}: no such column (the table's inputs: "
            f"{', '.join(table_inputs(table))}; u_turn = u_v * u_phi)",
        )
    own = [c for c in names if c in COMMAND_INPUTS]
    out = np.empty((part.num_rows, len(names)), dtype=np.float64)
    if own:
        cmd = command_inputs(table_to_numpy(part, INPUT_COLUMNS), tuple(own))
        for j, c in enumerate(own):
            out[:, names.index(c)] = cmd[:, j]
    for c in names:
        if c not in COMMAND_INPUTS:
            out[:, names.index(c)] = numeric_columns(part, path, [c])[:, 0]
    return out


def run_breaks(key: np.ndarray, step: np.ndarray, finite_u: np.ndarray) -> np.ndarray:
    """True where an observer's row (in (file, log, episode, step) order) starts a new run:
    row 0, a change of ``key`` (rows x (file, log, episode) codes), a step gap, and an
    unknown input (no command yet, or too old), which splits the episode: windows and free
    runs start again after it. The one rule of the in-memory and the out-of-core paths."""
    brk = np.ones(step.size, dtype=bool)
    brk[1:] = (key[1:] != key[:-1]).any(axis=1) | (step[1:] != step[:-1] + 1)
    brk |= ~finite_u
    brk[1:] |= ~finite_u[:-1]
    return brk


def observer_order(found: set[str], source) -> list[str]:
    """The observers of a table: vslearn's roles first (Table 1's order), then the others."""
    from vslearn.logs.tables import ROLES

    if not found:
        raise BadInput(source, "the feature table has no rows")
    return [o for o in ROLES if o in found] + sorted(found - set(ROLES))


def check_targets(targets: dict | None, found: set[str], observers: list[str], source) -> None:
    """--targets must name observers the table has (or ``*``)."""
    unknown = sorted(set(targets or {}) - found - {"*"})
    if unknown:
        raise BadInput(
            source,
            f"--targets: no observer {', '.join(unknown)} in the table (its observers: "
            f"{', '.join(observers)})",
        )


def wanted_targets(role: str, targets: dict | None, foreign: bool) -> list[str] | None:
    """The targets to model for one observer: the ones --targets names, else Table 1's for
    vslearn's robots; None for any other observer: every target seen often enough."""
    if targets:
        return targets.get(role, targets.get("*", []))
    return None if foreign else DEFAULT_TARGETS.get(role, [])


def chosen_targets(role: str, wanted: list[str] | None, available: dict) -> list:
    """(target, group, columns) of each model to fit (``wanted`` None: every one available)."""
    if wanted is None:
        return [(t, g, cols) for t, (g, cols) in available.items()]
    return [(t, *_resolve(role, t, available)) for t in dict.fromkeys(wanted)]


def feature_series(
    loaded: list[tuple[Path, Any]],
    targets: dict[str, list[str]] | None = None,
    screen_columns: bool = True,
    model_inputs: tuple[str, ...] | None = None,
    *,
    strict: bool = False,
) -> list[Series]:
    """Cut the feature tables into one series per (observer, target).

    ``targets``: {observer: [target]} (``*``: every observer not named); None: the paper's
    Table 1 for the soccer roles of vslearn's own tables, and for any other observer every
    target visible (with finite inputs) in at least :data:`MIN_FRAMES` frames.
    ``model_inputs``: column names (``u_turn`` from the soccer command); None: every input
    there is (:data:`vslearn.actions.COMMAND_INPUTS` and the tables' cmd_ columns), for
    validation, which picks each model's own by name. ``strict``: an observer of
    ``targets`` that the tables lack, or no model at all, is bad input (else skipped)."""
    from vslearn.actions import COMMAND_INPUTS
    from vslearn.logs.tables import ROLES

    if model_inputs is None:
        extra = []
        for _, table in loaded:
            extra += [c for c in declared_inputs(table) or [] if c not in extra]
        model_inputs = tuple(COMMAND_INPUTS) + tuple(c for c in extra if c not in COMMAND_INPUTS)
    model_inputs = tuple(model_inputs)
    per_observer: dict[str, list] = {}
    foreign: set[str] = set()
    for index, (path, table) in enumerate(loaded):
        observer = np.array(table.column("observer").to_pylist(), dtype=object).astype(str)
        logs = np.array(table.column("log").to_pylist(), dtype=object)
        episode = table.column("episode").to_numpy(zero_copy_only=False)
        step = table.column("step").to_numpy(zero_copy_only=False)
        names = [o for o in ROLES if o in set(observer)]
        names += sorted(set(observer) - set(ROLES))
        for name in names:
            sel = np.flatnonzero(observer == name)
            per_observer.setdefault(name, []).append((path, index, table, sel, logs, episode, step))
            if name not in ROLES or declared_inputs(table) is not None:
                foreign.add(name)
    source = loaded[0][0] if loaded else "INPUT"
    observers = observer_order(set(per_observer), source)
    if strict:
        check_targets(targets, set(per_observer), observers, source)
    out: list[Series] = []
    for role in observers:
        parts = per_observer[role]
        columns = list(parts[0][2].column_names)
        wanted = wanted_targets(role, targets, role in foreign)
        chosen = chosen_targets(role, wanted, _available(role, columns))
        groups = {g: cols for _, g, cols in chosen}
        if not chosen:
            continue
        us, ys_by_group, keys, steps = [], {}, [], []
        for path, index, table, sel, logs, episode, step in parts:
            _, log_code = np.unique(logs[sel].astype(str), return_inverse=True)
            order = np.lexsort((step[sel], episode[sel], log_code))
            rows = sel[order]
            us.append(_input_columns(table, rows, model_inputs, path))
            part = table.take(rows)
            for group, cols in groups.items():
                missing = [c for c in [f"{group}_visible", *cols] if c not in table.column_names]
                if missing:
                    raise BadInput(path, f"{role}: no column(s) {', '.join(missing)}")
                vis = part.column(f"{group}_visible").to_numpy(zero_copy_only=False).astype(bool)
                y = numeric_columns(part, path, cols)
                y[~vis] = np.nan
                ys_by_group.setdefault(group, []).append(y)
            keys.append(
                np.stack([np.full(rows.size, index), log_code[order], episode[rows]], axis=1)
            )
            steps.append(step[rows])
        u = np.concatenate(us)
        finite_u = np.isfinite(u).all(axis=1)
        episodes = np.cumsum(run_breaks(np.concatenate(keys), np.concatenate(steps), finite_u))
        source = str(parts[0][0])
        for target, group, cols in chosen:
            both = sorted(set(model_inputs) & set(cols))
            if both:
                raise VslearnError(
                    f"{role}/{target}: {', '.join(both)} cannot be a model input and an output"
                )
            y = np.concatenate(ys_by_group[group])
            if wanted is None:
                seen = int((finite_u & np.isfinite(y).any(axis=1)).sum())
                if seen < MIN_FRAMES:
                    log(
                        f"identify: {role}/{target}: skipped, seen in {seen} frame(s) with "
                        f"known inputs (fewer than {MIN_FRAMES}; --targets chooses the models)"
                    )
                    continue
            series = Series(
                source, role, target, u, y, episodes, list(model_inputs), list(cols), []
            )
            out.append(screened(series) if screen_columns else series)
    if not out and strict:
        raise BadInput(
            loaded[0][0],
            f"no target is seen in {MIN_FRAMES} frames with known inputs "
            f"(observers: {', '.join(observers)}; choose the models with --targets)",
        )
    return out


def never_visible(source, observer, target) -> BadInput:
    return BadInput(
        source,
        f"{observer}/{target}: the target is never visible with finite features "
        "(choose the models with --targets)",
    )


def kept_columns(source, observer, target, problems, m: int, q: int) -> tuple[list, list]:
    """The input and output columns a series keeps after screening (``problems``: the
    constant and duplicated ones, each dropped with a warning); BadInput if no output is
    left. The rule of the in-memory and of the streamed features mode."""
    drop_u = {p.index for p in problems if p.group == "input"}
    drop_y = {p.index for p in problems if p.group == "output"}
    if len(drop_y) == q:
        raise BadInput(
            source, f"{observer}/{target}: every output column is constant or duplicated"
        )
    for p in problems:
        log(f"identify: {observer}/{target}: warning: {p.describe()}; dropped")
    return [j for j in range(m) if j not in drop_u], [j for j in range(q) if j not in drop_y]


def screened(s: Series) -> Series:
    """Drop constant and duplicated columns with a warning (the features-mode rule)."""
    from vslearn.sysid.channels import screen

    source, observer, target, u, y = s.source, s.observer, s.target, s.u, s.y
    inputs, outputs = s.inputs, s.outputs

    valid = np.isfinite(u).all(axis=1) & np.isfinite(y).all(axis=1)
    if valid.sum() == 0:
        raise never_visible(source, observer, target)
    problems = screen(u[valid], inputs, "input") + screen(y[valid], outputs, "output")
    keep_u, keep_y = kept_columns(source, observer, target, problems, len(inputs), len(outputs))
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
        except (pa.ArrowInvalid, OSError, UnicodeDecodeError) as exc:
            raise BadInput(path, f"not a readable CSV file ({str(exc).splitlines()[0]})") from None
    raise BadInput(path, "generic mode reads .parquet or .csv files")


def check_numeric(schema, path: Path, columns: list[str]) -> None:
    """BadInput unless every one of ``columns`` is a numeric (or bool, or null) column."""
    import pyarrow as pa

    missing = [c for c in columns if c not in schema.names]
    if missing:
        raise BadInput(
            path,
            f"unknown column(s) {', '.join(missing)} (the file has: "
            + ", ".join(schema.names)
            + ")",
        )
    for c in columns:
        t = schema.field(c).type
        if not (
            pa.types.is_integer(t)
            or pa.types.is_floating(t)
            or pa.types.is_boolean(t)
            or pa.types.is_null(t)
        ):
            raise BadInput(path, f"column {c!r} is {t}, not numeric")


def numeric_columns(table, path: Path, columns: list[str]) -> np.ndarray:
    from vslearn.logs.tables import table_to_numpy

    check_numeric(table.schema, path, columns)
    return table_to_numpy(table, columns)


def check_generic_columns(inputs: list[str], outputs: list[str]) -> None:
    dup = sorted({c for c in inputs + outputs if (inputs + outputs).count(c) > 1})
    if dup:
        raise VslearnError(f"column(s) {', '.join(dup)} named more than once in --inputs/--outputs")


def value_changes(column) -> np.ndarray:
    """True where a row's value differs from the row before (row 0: True): where a generic
    episode column starts a new episode. Values compare as text for floats (a NaN label
    equals itself), and two nulls are equal."""
    import pyarrow as pa
    import pyarrow.compute as pc

    arr = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    if pa.types.is_dictionary(arr.type):
        arr = arr.dictionary_decode()
    if pa.types.is_floating(arr.type):
        arr = pc.cast(arr, pa.string())
    n = len(arr)
    out = np.ones(n, dtype=bool)
    if n > 1:
        now, before = arr.slice(1), arr.slice(0, n - 1)
        now_null, before_null = now.is_null(), before.is_null()
        differ = pc.if_else(
            pc.and_(now_null, before_null),
            False,
            pc.if_else(pc.or_(now_null, before_null), True, pc.not_equal(now, before)),
        )
        out[1:] = differ.to_numpy(zero_copy_only=False)
    return out


def load_generic(
    paths: list[Path], inputs: list[str], outputs: list[str], episode_column: str | None, name: str
) -> Series:
    """One series from Parquet/CSV files; each file (and each episode value) is its own run."""
    from vslearn.sysid.channels import screen

    check_generic_columns(inputs, outputs)
    us, ys, eps = [], [], []
    offset = 0
    for path in paths:
        table = read_any_table(path)
        us.append(numeric_columns(table, path, inputs))
        ys.append(numeric_columns(table, path, outputs))
        if episode_column:
            if episode_column not in table.column_names:
                raise BadInput(path, f"unknown episode column {episode_column!r}")
            brk = value_changes(table.column(episode_column))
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
