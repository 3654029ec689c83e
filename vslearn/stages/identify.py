"""``vslearn identify``: CVA local predictive models with the paper's l/AIC search.

Two modes:

* **features** (default): INPUT is a feature table (Parquet, DESIGN.md) or logs, which are
  first turned into one by the extract stage. One model per (observer, target), as in the
  paper's Table 1 (shooter: ball, goal, passer; passer: ball, shooter), fitted in parallel;
  inputs ``u_v, u_phi`` (``model_inputs`` adds ``u_turn`` = ``u_v * u_phi``, the yaw-rate
  command, computed from the logged command), outputs the target's feature columns. Windows
  break at file, log, episode and observer boundaries, at step gaps and where the target is
  not visible.
* **generic**: any Parquet or CSV time series with ``inputs``/``outputs`` column names and
  an optional episode column; one model.

Every fit (and every validation) is done before anything is written, so bad input leaves
the output folder untouched.
"""

from __future__ import annotations

import importlib.util
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vslearn.errors import BadInput, VslearnError
from vslearn.progress import log

#: the paper's Table 1: the targets each observer models.
DEFAULT_TARGETS = {"shooter": ["ball", "goal", "passer"], "passer": ["ball", "shooter"]}
TABLE_SUFFIXES = (".parquet", ".csv")


@dataclass
class SearchOptions:
    """The l/AIC search: l in 1..lmax (or fixed l), n in 1..nmax (or fixed n)."""

    lmax: int = 10
    nmax: int = 10
    criterion: str = "aic"
    l: int | None = None  # noqa: E741
    n: int | None = None
    k: int | None = None  # future horizon; None: k = l
    logdet_stop: float = 0.0
    future_inputs: str = "remove"

    def check(self) -> None:
        if self.criterion not in ("aic", "bic"):
            raise VslearnError(f"--criterion must be aic or bic, not {self.criterion!r}")
        for name in ("lmax", "nmax", "l", "n", "k"):
            value = getattr(self, name)
            if value is not None and value < 1:
                raise VslearnError(f"--{name} must be >= 1 (got {value})")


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


# --------------------------------------------------------------------------- fitting


def fit_series(series: Series, options: SearchOptions):
    """Run the search on one series; returns the fitted CVASearch (raises VslearnError)."""
    from vslearn.sysid import CVASearch

    search = CVASearch(
        lmax=options.lmax,
        nmax=options.nmax,
        criterion=options.criterion,
        k=options.k,
        logdet_stop=options.logdet_stop,
        future_inputs=options.future_inputs,
        ls=[options.l] if options.l else None,
        orders=[options.n] if options.n else None,
    )
    return search.fit(
        series.u, series.y, series.episodes, input_names=series.inputs, output_names=series.outputs
    )


def _fit_task(task: tuple[Series, SearchOptions]) -> dict[str, Any]:
    """Executor task (top-level, picklable): a model dict or an error message, never a raise."""
    series, options = task
    try:
        search = fit_series(series, options)
    except VslearnError as exc:
        return {"error": str(exc)}
    model = search.best_
    model.info_.update({"dropped_columns": series.dropped, "stop_reason": search.stop_reason_})
    return {
        "model": model.to_dict(observer=series.observer, target=series.target),
        "stop_reason": search.stop_reason_,
    }


def model_file_name(observer: str | None, target: str) -> str:
    return f"{observer}_{target}.json" if observer else f"{target}.json"


def summary_row(model: dict) -> dict[str, Any]:
    """One row of the paper's Table 1 (plus the windows used and dropped)."""
    return {
        "observer": model.get("observer") or "-",
        "target": model["target"],
        "l": model["l"],
        "n": model["n"],
        "log|R|": round(float(model["log_det_R"]), 4),
        "AIC": round(float(model["aic"]), 2),
        "windows": model["n_windows"],
        "dropped": model["n_windows_dropped"],
    }


# --------------------------------------------------------------------------- entry point


def identify(
    inputs: list[str | Path],
    out: str | Path,
    *,
    options: SearchOptions | None = None,
    input_columns: list[str] | None = None,
    output_columns: list[str] | None = None,
    episode_column: str | None = None,
    name: str = "model",
    targets: dict[str, list[str]] | None = None,
    validate: list[str | Path] | None = None,
    model_inputs: list[str] | tuple[str, ...] | None = None,
    executor: str = "local",
    scheduler: str | None = None,
    workers: int | None = None,
) -> dict[str, Any]:
    """Identify models from ``inputs`` into the folder ``out``; returns a JSON-able summary.

    Generic mode when ``input_columns``/``output_columns`` are given, features mode otherwise.
    ``model_inputs`` (features mode): the inputs computed from the logged command, default
    :data:`vslearn.actions.MODEL_INPUTS`; docs/identify.md says when to add ``u_turn``.
    """
    from vslearn.logs.artifacts import write_json_atomic
    from vslearn.parallel import get_executor

    options = options or SearchOptions()
    options.check()
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise BadInput(out, "--out must be a folder")
    paths = [Path(p) for p in inputs]
    if not paths:
        raise VslearnError("give at least one INPUT")
    generic = input_columns is not None or output_columns is not None
    if generic and model_inputs is not None:
        raise VslearnError("--model-inputs is for features mode; generic mode takes --inputs")
    if generic:
        if not output_columns:
            raise VslearnError("generic mode needs --outputs (and usually --inputs)")
        series_list = [
            load_generic(paths, input_columns or [], output_columns, episode_column, name)
        ]
    else:
        series_list = load_features(paths, targets, model_inputs=check_model_inputs(model_inputs))

    tasks = [(s, options) for s in series_list]
    with get_executor(executor, scheduler, workers if len(tasks) > 1 else 1) as pool:
        results = pool.map(_fit_task, tasks, "identify")
    errors = [(s, r["error"]) for s, r in zip(series_list, results, strict=True) if "error" in r]
    if errors:
        s, msg = errors[0]
        if s.observer:
            raise BadInput(
                s.source, f"{s.observer}/{s.target}: {msg} (choose the models with --targets)"
            )
        raise BadInput(s.source, msg)
    models = [r["model"] for r in results]

    validation = []
    if validate:
        validation = run_validation(
            models,
            [Path(p) for p in validate],
            generic,
            input_columns,
            output_columns,
            episode_column,
            name,
        )

    files = []
    for model in models:
        files.append(
            str(write_json_atomic(out / model_file_name(model["observer"], model["target"]), model))
        )
    if validation:
        files += write_validation(out, models, validation)
    rows = [summary_row(m) for m in models]
    for m, r in zip(models, results, strict=True):
        log(
            f"{m.get('observer') or '-'}/{m['target']}: l={m['l']} n={m['n']} "
            f"({r['stop_reason']}); windows used {m['n_windows']}, dropped {m['n_windows_dropped']}"
        )
    return {
        "mode": "generic" if generic else "features",
        "models": rows,
        "files": files,
        "validation": [{k: v for k, v in r.items() if k != "_arrays"} for r in validation],
        "options": asdict(options),
    }


# --------------------------------------------------------------------------- features mode


def _expand(paths: list[Path]) -> tuple[list[Path], list[Path]]:
    """Split INPUTs into feature tables and logs (for extraction)."""
    tables, logs = [], []
    for path in paths:
        if not path.exists():
            raise BadInput(path, "no such file or folder")
        if path.is_file() and path.suffix in TABLE_SUFFIXES:
            tables.append(path)
        elif (
            path.is_dir()
            and not any(path.rglob("*.mcap"))
            and not any(path.rglob("*.bag"))
            and any(path.glob("*.parquet"))
        ):
            tables.extend(sorted(path.glob("*.parquet")))
        else:
            logs.append(path)
    return tables, logs


def _extract(logs: list[Path], tmpdir: Path) -> Path:
    if importlib.util.find_spec("vslearn.stages.extract") is None:
        raise BadInput(
            logs[0],
            "is not a feature table, and this vslearn has no extract stage "
            "to read logs: give a feature-table .parquet",
        )
    from vslearn.stages import extract as extract_stage

    out = tmpdir / "features.parquet"
    log(f"identify: extracting features from {len(logs)} input(s)")
    extract_stage.extract(inputs=logs, out=out, source="features")
    return out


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


def load_features(
    paths: list[Path],
    targets: dict[str, list[str]] | None = None,
    screen_columns: bool = True,
    model_inputs: tuple[str, ...] | None = None,
) -> list[Series]:
    """Every (observer, target) series of the feature tables (or of logs, via extract);
    ``model_inputs`` None: every input that follows from the command (for validation, which
    picks the model's own by name)."""
    from vslearn.logs.tables import read_feature_table

    tables, logs = _expand(paths)
    with tempfile.TemporaryDirectory(prefix="vslearn-identify-") as tmp:
        if logs:
            tables.append(_extract(logs, Path(tmp)))
        loaded = []
        for path in tables:
            if path.suffix != ".parquet":
                raise BadInput(path, "a CSV needs generic mode: give --inputs and --outputs")
            loaded.append((path, read_feature_table(path)))
        return feature_series(loaded, targets, screen_columns, model_inputs)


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
            out.append(_screened(series) if screen_columns else series)
    return out


def _screened(s: Series) -> Series:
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


# --------------------------------------------------------------------------- generic mode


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


def _numeric(table, path: Path, columns: list[str]) -> np.ndarray:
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
        us.append(_numeric(table, path, inputs))
        ys.append(_numeric(table, path, outputs))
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


# --------------------------------------------------------------------------- validation


def run_validation(
    models: list[dict],
    paths: list[Path],
    generic: bool,
    input_columns,
    output_columns,
    episode_column,
    name,
) -> list[dict]:
    """One-step and free-run fit of every model on held-out data (nothing written yet)."""
    from vslearn.sysid.model_file import model_from_dict
    from vslearn.sysid.validate import validate as validate_model

    if generic:
        held = {
            (None, name): load_generic(
                paths, input_columns or [], output_columns, episode_column, name
            )
        }
    else:
        held = {
            (s.observer, s.target): s
            for s in load_features(paths, _targets_of(models), screen_columns=False)
        }
    results = []
    for model in models:
        key = (model["observer"], model["target"])
        series = held.get(key)
        if series is None:
            raise BadInput(paths[0], f"no {key[0]}/{key[1]} data to validate on")
        cva = model_from_dict(model)
        cols_u = [series.inputs.index(c) if c in series.inputs else None for c in model["inputs"]]
        cols_y = [
            series.outputs.index(c) if c in series.outputs else None for c in model["outputs"]
        ]
        if None in cols_u or None in cols_y:
            raise BadInput(
                series.source, f"{key[0]}/{key[1]}: the validation data lack columns the model uses"
            )
        report, one, free = validate_model(
            cva, series.u[:, cols_u], series.y[:, cols_y], series.episodes
        )
        report.update(
            {"observer": model["observer"], "target": model["target"], "source": series.source}
        )
        report["_arrays"] = (series.y[:, cols_y], one, free)
        results.append(report)
    return results


def _targets_of(models: list[dict]) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for m in models:
        out.setdefault(m["observer"], []).append(m["target"])
    return out


def write_validation(out: Path, models: list[dict], validation: list[dict]) -> list[str]:
    """validation.json and, per model, predicted-vs-measured and AIC(n)-per-l PNG plots."""
    from vslearn.logs.artifacts import write_json_atomic
    from vslearn.sysid.validate import plot_predictions, plot_search

    files = []
    for model, report in zip(models, validation, strict=True):
        stem = model_file_name(model["observer"], model["target"])[: -len(".json")]
        y, one, free = report["_arrays"]
        title = f"{stem}: l={model['l']} n={model['n']}"
        files.append(
            str(
                plot_predictions(
                    out / f"{stem}_validation.png", y, one, free, model["outputs"], title
                )
            )
        )
        files.append(
            str(
                plot_search(
                    out / f"{stem}_search.png",
                    model["search"],
                    title,
                    model.get("criterion", "aic"),
                )
            )
        )
    clean = [{k: v for k, v in r.items() if k != "_arrays"} for r in validation]
    files.append(
        str(
            write_json_atomic(
                out / "validation.json", {"format": "vslearn.validation/1", "models": clean}
            )
        )
    )
    return files
