"""``vslearn identify``: CVA local predictive models with the paper's l/AIC search.

Two modes:

* **features** (default): INPUT is a feature table (Parquet, docs/formats.md) or logs, which are
  first turned into one by the extract stage. One model per (observer, target), as in the
  paper's Table 1 (shooter: ball, goal, passer; passer: ball, shooter), fitted in parallel;
  inputs ``u_v, u_phi`` (``model_inputs`` adds ``u_turn`` = ``u_v * u_phi``, the yaw-rate
  command, computed from the logged command), outputs the target's feature columns. Windows
  break at file, log, episode and observer boundaries, at step gaps and where the target is
  not visible.
* **generic**: any Parquet or CSV time series with input/output column names and an
  optional episode column; one model.

The series come from :mod:`vslearn.sysid.series`, the search is
:class:`~vslearn.sysid.search.CVASearch` with the config's settings.

Every fit (and every validation) is done before anything is written, so bad input leaves
the output folder untouched.
"""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path
from typing import Any

from vslearn.errors import BadInput, VslearnError
from vslearn.progress import log
from vslearn.sysid.config import IdentifyConfig
from vslearn.sysid.search import CVASearch
from vslearn.sysid.series import Series, feature_series, load_generic, targets_of

TABLE_SUFFIXES = (".parquet", ".csv")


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
    from vslearn.parallel import get_executor

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise BadInput(out, "--out must be a folder")
    paths = [Path(p) for p in inputs]
    if not paths:
        raise VslearnError("give at least one INPUT")
    generic = config.generic
    if generic:
        series_list = [
            load_generic(
                paths,
                config.input_columns,
                config.output_columns,
                config.episode_column,
                config.name,
            )
        ]
    else:
        series_list = load_features(paths, config.targets, model_inputs=config.model_inputs)

    tasks = [(s, config.search) for s in series_list]
    search = config.search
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
        "options": config.search.get_params(),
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
    from vslearn.stages import extract as extract_stage

    out = tmpdir / "features.parquet"
    log(f"identify: extracting features from {len(logs)} input(s)")
    extract_stage.extract(extract_stage.ExtractConfig(source="features"), logs, out)
    return out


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


# --------------------------------------------------------------------------- generic mode


# --------------------------------------------------------------------------- validation


def run_validation(models: list[dict], paths: list[Path], config: IdentifyConfig) -> list[dict]:
    """One-step and free-run fit of every model on held-out data (nothing written yet)."""
    from vslearn.sysid.model_file import model_from_dict
    from vslearn.sysid.validate import validate as validate_model

    if config.generic:
        c = config
        held = {
            (None, c.name): load_generic(
                paths, c.input_columns, c.output_columns, c.episode_column, c.name
            )
        }
    else:
        held = {
            (s.observer, s.target): s
            for s in load_features(paths, targets_of(models), screen_columns=False)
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
