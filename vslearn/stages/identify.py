"""``vslearn identify``: CVA local predictive models with the paper's l/AIC search.

Two modes:

* **features** (default): INPUT is a feature table (Parquet, docs/formats.md) or logs, which are
  first turned into one by the extract stage (``--source auto``: the logged geometry where a
  log has it, the images otherwise, with the extract options ``IdentifyConfig.extract``).
  One model per (observer, target), fitted in parallel: for vslearn's own tables the
  paper's Table 1 (shooter: ball, goal, passer; passer: ball, shooter), for any other
  observer every target it sees often enough. Inputs the table's (its ``cmd_`` columns,
  else ``u_v, u_phi``; ``model_inputs`` chooses, ``u_turn`` = ``u_v * u_phi`` is the
  yaw-rate command), outputs the target's feature columns. Windows break at file, log,
  episode and observer boundaries, at step gaps, where the target is not visible and where
  an input is unknown (NaN). Parquet tables are read out of core
  (:mod:`vslearn.sysid.feature_stream`) when each observer's rows are in order.
* **generic**: any Parquet or CSV time series with input/output column names and an
  optional episode column; one model. The files are read out of core, in chunks of
  rows on the executor (:mod:`vslearn.sysid.moments`; a CSV copied into a temporary
  Parquet file first, :mod:`vslearn.sysid.csv_stream`), with the in-memory path's model.

The series come from :mod:`vslearn.sysid.series`, the search is
:class:`~vslearn.sysid.search.CVASearch` with the config's settings.

Every fit (and every validation) is done before anything is written, so bad input leaves
the output folder untouched.
"""

from __future__ import annotations

import contextlib
import dataclasses
import re
import tempfile
from pathlib import Path
from typing import Any

from vslearn.errors import BadInput, VslearnError
from vslearn.logs import outputs
from vslearn.progress import log
from vslearn.sysid.config import IdentifyConfig, IdentifyExtract
from vslearn.sysid.moments import CHUNK_ROWS, stream_generic
from vslearn.sysid.search import CVASearch
from vslearn.sysid.series import (
    Series,
    default_inputs,
    feature_series,
    load_generic,
    targets_of,
)

TABLE_SUFFIXES = (".parquet", ".csv")
#: the most rows of a chunk of a table read out of core (a module constant: tests make it small)
STREAM_CHUNK_ROWS = CHUNK_ROWS


# --------------------------------------------------------------------------- fitting


def fit_series(series: Series, search: CVASearch) -> CVASearch:
    """A fitted copy of ``search`` on one series (raises VslearnError)."""
    return dataclasses.replace(search).fit(
        series.u, series.y, series.episodes, input_names=series.inputs, output_names=series.outputs
    )


def _fit_task(task: tuple[Series, CVASearch]) -> dict[str, Any]:
    """Executor task (top-level, picklable): a model dict or an error message, never a raise."""
    series, search = task
    try:
        search = fit_series(series, search)
    except VslearnError as exc:
        return {"error": str(exc)}
    return _result(series, search)


def _fit_streamed(series, search: CVASearch) -> dict[str, Any]:
    """:func:`_fit_task` for a table read out of core (the chunks go to its executor)."""
    try:
        search = dataclasses.replace(search).fit_data(series)
    except BadInput:
        raise
    except VslearnError as exc:
        return {"error": str(exc)}
    return _result(series, search)


def _result(series, search: CVASearch) -> dict[str, Any]:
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


@outputs.locks_output("identify", "out")
def identify(
    config: IdentifyConfig,
    inputs: list[str | Path],
    out: str | Path,
    *,
    validate: list[str | Path] | None = None,
    executor: str = "local",
    scheduler: str | None = None,
    workers: int | None = None,
) -> dict[str, Any]:
    """Identify models from ``inputs`` into the folder ``out``; returns a JSON-able summary.

    ``validate``: held-out data on which every model's fit is measured and plotted.
    """
    from vslearn.logs.artifacts import write_json_atomic
    from vslearn.parallel import check_executor, get_executor

    check_executor(executor, scheduler, workers)  # before any log is read
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise BadInput(out, "--out must be a folder")
    from vslearn.logs.leftovers import remove_leftovers

    remove_leftovers(out)  # the temporary files of a killed run
    paths = [Path(p) for p in inputs]
    if not paths:
        raise VslearnError("give at least one INPUT")
    generic = config.generic
    search = config.search
    out_of_core = generic and all(p.suffix in TABLE_SUFFIXES for p in paths)
    if out_of_core:
        # out of core: chunks of rows on the executor, summed (vslearn.sysid.moments)
        with streamable(paths, config) as parquet:
            out_of_core = parquet is not None
            if out_of_core:
                series_list, results = _fit_generic(parquet, config, executor, scheduler, workers)
    if generic and not out_of_core:
        series_list = [
            load_generic(
                paths,
                config.input_columns,
                config.output_columns,
                config.episode_column,
                config.name,
            )
        ]
    elif not generic:
        with feature_tables(paths, config.extract) as named:
            series_list, results = _fit_features(named, config, executor, scheduler, workers)
        out_of_core = results is not None

    if not out_of_core:
        tasks = [(s, search) for s in series_list]
        log(
            f"identify: {len(tasks)} model(s) to fit, the CVA search over l <= {search.lmax}, "
            f"n <= {search.nmax}"
        )
        with get_executor(executor, scheduler, workers if len(tasks) > 1 else 1) as pool:
            results = pool.map(_fit_task, tasks, "identify", unit="models")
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
        validation = run_validation(models, [Path(p) for p in validate], config)

    model_set = ("*.json", "*_validation.png", "*_search.png")  # replaced as a whole
    with outputs.staged_folder(out, model_set, "a model set") as stage:
        files = [
            str(write_json_atomic(stage / model_file_name(m["observer"], m["target"]), m))
            for m in models
        ]
        if validation:
            files += write_validation(stage, models, validation)
    files = [outputs.final_name(f, stage, out) for f in files]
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
        "options": config.search.get_params(),
    }


# --------------------------------------------------------------------------- features mode


def streams_features(named: list[tuple[Path, str]]) -> bool:
    """Whether feature tables are read out of core: Parquet files (not stdin) of more than
    one chunk in all (smaller ones fit a model per worker, faster)."""
    from vslearn.sysid.feature_stream import total_rows

    if not named or any(path.suffix != ".parquet" for path, _ in named):
        return False
    return total_rows([path for path, _ in named]) > STREAM_CHUNK_ROWS


def _fit_features(named, config: IdentifyConfig, executor, scheduler, workers):
    """(series, results) of the feature tables ``named``: Parquet files of more than one
    chunk read out of core, each model's chunks on the executor (one model after the
    other; vslearn.sysid.feature_stream); (series, None) for tables read into memory, to
    be fitted a model per worker: smaller ones, stdin, an observer's rows out of order."""
    from vslearn.parallel import get_executor
    from vslearn.sysid.feature_stream import search_carry, stream_features

    search = config.search
    if streams_features(named):
        with get_executor(executor, scheduler, workers) as pool:
            streamed = stream_features(
                named,
                config.targets,
                config.model_inputs,
                search_carry(search),
                executor=pool,
                chunk_rows=STREAM_CHUNK_ROWS,
            )
            if streamed is not None:
                log(
                    f"identify: {len(streamed)} model(s) to fit, the CVA search over "
                    f"l <= {search.lmax}, n <= {search.nmax}, "
                    f"{sum(s.n_rows for s in streamed)} rows read in chunks"
                )
                return streamed, [_fit_streamed(s, search) for s in streamed]
    loaded = read_tables(named)
    model_inputs = config.model_inputs or default_inputs(loaded)
    return feature_series(loaded, config.targets, True, tuple(model_inputs), strict=True), None


def _expand(paths: list[Path]) -> tuple[list[Path], list[Path]]:
    """Split INPUTs into feature tables and logs (for extraction)."""
    tables, logs = [], []
    for path in paths:
        if str(path) == "-":  # a feature table piped on stdin
            tables.append(path)
            continue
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


def _log_source(path: Path) -> str:
    """``--source auto`` for one log: features where it has vslearn's camera feature topics,
    images otherwise (and features for a log that cannot be opened: extract names it)."""
    from vslearn.logs.readers import open_log
    from vslearn.stages.extract import FEATURE_SUFFIX

    try:
        names = [t.name for t in open_log(path).topics()]
    except BadInput:
        return "features"
    return "features" if any(n.endswith(FEATURE_SUFFIX) for n in names) else "images"


def _extract_command(path: Path, cameras: list[str], commands: list[str]) -> str:
    camera = " ".join(f"--camera-topic {t}=NAME" for t in cameras) or "--camera-topic TOPIC=NAME"
    command = commands[0] if len(commands) == 1 else "TOPIC"
    return (
        f"`vslearn extract {path} {camera} --command-topic {command}=NAME --out "
        "features.parquet`, then `vslearn identify features.parquet`"
    )


def _check_image_log(path: Path, settings: IdentifyExtract) -> None:
    """What extract cannot guess for a log read from its images: which camera, whose
    commands (BadInput saying which `vslearn extract` command to run)."""
    from vslearn.logs.readers import open_log
    from vslearn.logs.ros_msgs import COMMAND_FIELDS, JSON_TYPE
    from vslearn.logs.tables import ROLES
    from vslearn.stages.extract import _is_image, default_observer

    try:
        topics = open_log(path).topics()
    except BadInput:
        return  # extract names the problem
    cameras = sorted(t.name for t in topics if _is_image(t.msgtype))
    commands = sorted(
        t.name for t in topics if t.msgtype in COMMAND_FIELDS and t.msgtype != JSON_TYPE
    )
    own = all(default_observer(t) in ROLES for t in cameras)  # vslearn's /ROBOT/camera/image
    if settings.camera_topics is None and len(cameras) > 1 and not own:
        raise BadInput(
            path,
            f"{len(cameras)} cameras ({', '.join(cameras)}) and no --camera-topic: name the "
            "ones to read with --camera-topic TOPIC=NAME, or run "
            + _extract_command(path, cameras, commands),
        )
    has_own = any(t.name.endswith("/cmd") for t in topics)
    if settings.command_topics is None and not has_own and cameras:
        found = f" (command topics: {', '.join(commands)})" if commands else ""
        raise BadInput(
            path,
            f"no commands: the log has no vslearn /ROBOT/cmd topic; name the robot's command "
            f"topic with --command-topic TOPIC{found}, or run "
            + _extract_command(path, cameras[:1] if len(cameras) == 1 else cameras, commands),
        )


def _extract_only_flags() -> list[str]:
    """extract's options that identify does not have (to be used with extract first)."""
    from vslearn.config import config_options
    from vslearn.stages.configs import ExtractConfig

    own = {o.cli.flag for o in config_options(IdentifyConfig)}
    return [o.cli.flag for o in config_options(ExtractConfig) if o.cli.flag not in own]


def _extract(
    logs: list[Path], tmpdir: Path, settings: IdentifyExtract | None = None
) -> list[tuple[Path, str]]:
    """The feature tables of ``logs``, each with the name its errors go by (the user's log,
    not the temporary table): one extraction per source (``--source auto`` decides per
    log)."""
    from vslearn.logs.readers import LOG_SUFFIXES, find_inputs
    from vslearn.stages import extract as extract_stage

    settings = settings or IdentifyExtract()
    groups: dict[str, list[Path]] = {"features": [], "images": []}
    for path in find_inputs(logs, LOG_SUFFIXES):
        source = settings.source if settings.source != "auto" else _log_source(path)
        groups[source].append(path)
    for path in groups["images"]:
        _check_image_log(path, settings)
    out = []
    for source, group in groups.items():
        if not group:
            continue
        table = tmpdir / f"{source}.parquet"
        log(f"identify: extracting features from {len(group)} log(s) (--source {source})")
        try:
            extract_stage.extract(settings.config(source), group, table)
        except BadInput as exc:
            flags = [f for f in _extract_only_flags() if f in exc.problem]
            if flags and "vslearn extract" not in exc.problem:
                problem = exc.problem
                for flag in flags:  # an option identify does not have: extract's
                    problem = re.sub(
                        rf"(?<![\w-]){flag}(?![\w-])", f"`vslearn extract {flag}`", problem
                    )
                raise BadInput(
                    exc.path, f"{problem} (extract first, then identify the .parquet)"
                ) from None
            if source == "features" and "camera feature topics" in exc.problem:
                raise BadInput(
                    exc.path, f"{exc.problem}; --source images reads the frames"
                ) from None
            raise
        out.append((table, _logs_name(logs, group)))
    return out


def _logs_name(given: list[Path], group: list[Path]) -> str:
    """What a table extracted from ``group`` is called in messages: the log, the one folder
    given, or the first log and a count."""
    if len(group) == 1:
        return str(group[0])
    if len(given) == 1:
        return str(given[0])
    return f"{group[0]} (and {len(group) - 1} more logs)"


@contextlib.contextmanager
def feature_tables(paths: list[Path], extract: IdentifyExtract | None = None, strict=True):
    """(file, name) of every feature table among ``paths``, logs extracted first into
    temporary tables that last as long as the context (``name``: the user's log for one);
    ``strict``: extract options without logs are a usage error."""
    from vslearn.logs.tables import is_stdio

    tables, logs = _expand(paths)
    given = extract.given() if extract is not None and strict else []
    if given and not logs:
        raise VslearnError(
            f"{', '.join(given)}: options for logs, and the INPUTs are feature tables"
        )
    from vslearn.logs.leftovers import remove_leftovers, temp_prefix

    scratch = "vslearn-identify"  # the logs' tables, in the system's temporary folder
    remove_leftovers(tempfile.gettempdir(), names=(scratch,))
    with tempfile.TemporaryDirectory(prefix=temp_prefix(scratch, folder=True)) as tmp:
        for path in tables:
            if path.suffix != ".parquet" and not is_stdio(path):
                raise BadInput(path, "a CSV needs generic mode: give --inputs and --outputs")
        named = [(path, str(path)) for path in tables]
        if logs:
            named += _extract(logs, Path(tmp), extract)
        yield named


def read_tables(named: list[tuple[Path, str]]) -> list[tuple[Path, Any]]:
    """(name, table) of every (file, name) of :func:`feature_tables`, read into memory."""
    from vslearn.logs.tables import read_feature_table_arg

    loaded = []
    for path, name in named:
        try:
            table = read_feature_table_arg(path)
        except BadInput as exc:
            raise BadInput(name, exc.problem) from None
        loaded.append((Path(name), table))
    return loaded


@contextlib.contextmanager
def loaded_tables(paths: list[Path], extract: IdentifyExtract | None = None, strict=True):
    """(path, table) of every feature table among ``paths``, logs extracted first
    (``strict``: extract options without logs are a usage error)."""
    with feature_tables(paths, extract, strict) as named:
        yield read_tables(named)


def load_features(
    paths: list[Path],
    targets: dict[str, list[str]] | None = None,
    screen_columns: bool = True,
    model_inputs: tuple[str, ...] | None = None,
    extract: IdentifyExtract | None = None,
) -> list[Series]:
    """Every (observer, target) series of the feature tables (or of logs, via extract);
    ``model_inputs`` None: every input there is (for validation, which picks the model's own
    by name)."""
    with loaded_tables(paths, extract, strict=False) as loaded:
        return feature_series(loaded, targets, screen_columns, model_inputs)


# --------------------------------------------------------------------------- generic mode


@contextlib.contextmanager
def streamable(paths: list[Path], config: IdentifyConfig):
    """{Parquet file: the user's file} to read out of core: the Parquet files as they
    are, each CSV copied into a temporary Parquet file (vslearn.sysid.csv_stream); None
    when a CSV cannot be streamed (it is read into memory, with the in-memory messages)."""
    from vslearn.logs.leftovers import remove_leftovers, temp_prefix
    from vslearn.sysid.csv_stream import csv_as_parquet

    if all(p.suffix == ".parquet" for p in paths):
        yield {p: p for p in paths}
        return
    scratch = "vslearn-identify"
    remove_leftovers(tempfile.gettempdir(), names=(scratch,))
    with tempfile.TemporaryDirectory(prefix=temp_prefix(scratch, folder=True)) as tmp:
        c, out = config, {}
        for i, path in enumerate(paths):
            if path.suffix == ".csv":
                log(f"identify: {path}: copied into a Parquet file, block by block")
                copy = Path(tmp) / f"{i}.parquet"
                if (
                    csv_as_parquet(path, c.input_columns, c.output_columns, c.episode_column, copy)
                    is None
                ):
                    log(f"identify: {path}: read into memory (the CSV cannot be streamed)")
                    yield None
                    return
                out[copy] = path
            else:
                out[path] = path
        try:
            yield out
        except BadInput as exc:  # about a copy: name the user's CSV
            given = given_name(out, exc.path)
            if given != str(exc.path):
                raise BadInput(given, exc.problem) from None
            raise


def given_name(parquet: dict[Path, Path], path) -> str:
    """The user's file of a file that :func:`streamable` gives (a CSV's temporary copy)."""
    return str({str(k): v for k, v in parquet.items()}.get(str(path), path))


def _fit_generic(parquet: dict[Path, Path], config, executor, scheduler, workers):
    """([series], [result]) of the one generic model, the files read out of core; errors
    name the user's files (not a CSV's temporary copy)."""
    from vslearn.parallel import get_executor

    search, c = config.search, config
    with get_executor(executor, scheduler, workers) as pool:
        streamed = stream_generic(
            list(parquet),
            c.input_columns,
            c.output_columns,
            c.episode_column,
            c.name,
            executor=pool,
            chunk_rows=STREAM_CHUNK_ROWS,
        )
        streamed.source = given_name(parquet, streamed.source)
        log(
            f"identify: 1 model to fit, the CVA search over l <= {search.lmax}, "
            f"n <= {search.nmax}, {streamed.n_rows} rows in {len(streamed.chunks)} chunk(s)"
        )
        return [streamed], [_fit_streamed(streamed, search)]


# --------------------------------------------------------------------------- validation


def run_validation(models: list[dict], paths: list[Path], config: IdentifyConfig) -> list[dict]:
    """One-step and free-run fit of every model on held-out data (nothing written yet):
    read out of core where identify would read the tables so (vslearn.sysid.validate_tables),
    else into memory."""
    from vslearn.sysid.model_file import model_from_dict
    from vslearn.sysid.validate_tables import validate_features

    cvas = [model_from_dict(m) for m in models]
    if config.generic:
        return _validate_generic(models, cvas, paths, config)
    inputs = []
    for model in models:
        inputs += [c for c in model["inputs"] if c not in inputs]
    with feature_tables(paths, config.extract, strict=False) as named:
        if streams_features(named):
            runs = validate_features(models, cvas, named, inputs, STREAM_CHUNK_ROWS)
            if runs is not None:
                return _streamed_reports(models, runs, paths)
        loaded = read_tables(named)
        series = feature_series(loaded, targets_of(models), False, tuple(inputs))
    held = {(s.observer, s.target): s for s in series}
    return _in_memory_reports(models, cvas, held, paths)


def _validate_generic(models, cvas, paths: list[Path], config: IdentifyConfig) -> list[dict]:
    """The generic model's validation: tables read out of core as identify reads them
    (errors naming the user's files, not a CSV's temporary copy), else into memory."""
    from vslearn.sysid.validate_tables import validate_generic

    c = config
    if all(p.suffix in TABLE_SUFFIXES for p in paths):
        with streamable(paths, config) as parquet:
            if parquet is not None:
                run, source = validate_generic(
                    models[0],
                    cvas[0],
                    list(parquet),
                    c.input_columns,
                    c.output_columns,
                    c.episode_column,
                    c.name,
                    STREAM_CHUNK_ROWS,
                )
                return _streamed_reports(models, [(run, given_name(parquet, source))], paths)
    held = {
        (None, c.name): load_generic(
            paths, c.input_columns, c.output_columns, c.episode_column, c.name
        )
    }
    return _in_memory_reports(models, cvas, held, paths)


def _streamed_reports(models: list[dict], runs: list, paths: list[Path]) -> list[dict]:
    results = []
    for model, (run, source) in zip(models, runs, strict=True):
        key = (model["observer"], model["target"])
        if run.n_rows == 0:
            raise BadInput(paths[0], f"no {key[0]}/{key[1]} data to validate on")
        report = run.report()
        report.update({"observer": key[0], "target": key[1], "source": source})
        report["_arrays"] = run.plot_arrays()
        results.append(report)
    return results


def _in_memory_reports(models: list[dict], cvas, held: dict, paths: list[Path]) -> list[dict]:
    from vslearn.sysid.validate import validate as validate_model

    results = []
    for model, cva in zip(models, cvas, strict=True):
        key = (model["observer"], model["target"])
        series = held.get(key)
        if series is None:
            raise BadInput(paths[0], f"no {key[0]}/{key[1]} data to validate on")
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
