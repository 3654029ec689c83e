"""``vslearn merge PARTS... --out OUT``: the outputs of a job array's ``--shard I/N`` tasks
joined into the whole run's.

Each shard says what it is: collect and evaluate write ``shard.json`` in their folder,
extract writes ``vslearn.shard`` in its table's metadata (shard I of N, the whole run's item
count, its block of items, and a key of the run's settings). The merge checks that the
parts are the N shards of one run, each once, then writes what one run would have:

- collect: the episode files (copied, byte for byte) and the run's summary;
- extract: one feature table, the parts' rows in shard order (= input order);
- evaluate: results.parquet, comparison.parquet, summary.json and report.md, computed from
  every trial's row as one evaluate does; the filmed trials (``--samples``, the first ones)
  are played again for the report's figures, which the rows do not hold, so their policy
  folders must be readable where merge runs (a replay that differs from the shard's row is
  an error: the policy changed).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

from vslearn.errors import BadInput, VslearnError
from vslearn.logs.outputs import locks_output
from vslearn.progress import log
from vslearn.shards import MANIFEST

STAGES = ("collect", "extract", "evaluate")


def read_part(path: Path) -> dict[str, Any]:
    """A shard's manifest (with ``path``): shard.json of a folder, or a table's metadata."""
    from vslearn.logs.artifacts import read_json
    from vslearn.stages.extract import SHARD_KEY

    if path.is_dir():
        if not (path / MANIFEST).is_file():
            raise BadInput(
                path,
                f"not a shard's output (no {MANIFEST}): make the parts with `vslearn collect --shard I/N` (or extract, evaluate)",
            )
        doc = read_json(path / MANIFEST)
    elif path.is_file() and path.suffix == ".parquet":
        import pyarrow.parquet as pq

        try:
            metadata = pq.read_schema(path).metadata or {}
        except (OSError, ValueError) as exc:
            raise BadInput(path, f"not a readable Parquet file ({exc})") from None
        if SHARD_KEY not in metadata:
            raise BadInput(
                path,
                "not a shard's table (no vslearn.shard): make it with `vslearn extract --shard I/N`",
            )
        doc = json.loads(metadata[SHARD_KEY])
    elif not path.exists():
        raise BadInput(path, "no such file or folder")
    else:
        raise BadInput(
            path, "not a shard's output (a folder, or a .parquet of `vslearn extract --shard I/N`)"
        )
    needed = ("stage", "shard", "items", "span", "key")
    if not isinstance(doc, dict) or any(k not in doc for k in needed):
        raise BadInput(path, "malformed shard manifest")
    return {**doc, "path": path}


def check_complete(parts: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The parts in shard order, once checked to be every shard of one run."""
    first = parts[0]
    for p in parts[1:]:
        if p["stage"] != first["stage"]:
            raise BadInput(
                p["path"], f"is a {p['stage']} shard, {first['path']} a {first['stage']} one"
            )
        if p["key"] != first["key"] or p["items"] != first["items"]:
            raise BadInput(
                p["path"], f"is a shard of another run than {first['path']} (other settings)"
            )
        if p["shard"][1] != first["shard"][1]:
            raise BadInput(
                p["path"], f"is shard {p['shard'][0]}/{p['shard'][1]}, not of {first['shard'][1]}"
            )
    count = first["shard"][1]
    seen: dict[int, Path] = {}
    for p in parts:
        index = p["shard"][0]
        if index in seen:
            raise BadInput(p["path"], f"is shard {index}/{count} again (also {seen[index]})")
        seen[index] = p["path"]
    missing = [f"{i}/{count}" for i in range(count) if i not in seen]
    if missing:
        raise VslearnError(
            f"merge: missing shard(s) {', '.join(missing)} of {count}; give every shard's output"
        )
    return sorted(parts, key=lambda p: p["shard"][0])


@locks_output("merge", "out")
def merge(parts: list[str | Path], out: str | Path) -> dict[str, Any]:
    """Join the shards ``parts`` into ``out``; returns the whole run's summary."""
    if not parts:
        raise VslearnError("give the shards' outputs to merge")
    shards = check_complete([read_part(Path(p)) for p in parts])
    stage = shards[0]["stage"]
    if stage not in STAGES:
        raise BadInput(shards[0]["path"], f"unknown stage {stage!r} in the shard manifest")
    log(f"merge: {len(shards)} {stage} shard(s) -> {out}")
    return {"collect": merge_collect, "extract": merge_extract, "evaluate": merge_evaluate}[stage](
        shards, out
    )


# --------------------------------------------------------------------------- collect
def merge_collect(shards: list[dict], out: str | Path) -> dict[str, Any]:
    """The shards' episode files into a new folder ``out``, and one collect's summary."""
    from vslearn.stages.collect import CollectConfig, _existing, episode_path, summarise

    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise BadInput(out, "exists and is not an empty folder: merge writes a new folder")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.merge-", dir=out.parent))
    try:
        records = []
        for shard in shards:
            for index in range(*shard["span"]):
                src = episode_path(shard["path"], index)
                done = _existing(src, shard["key"])
                if done is None:
                    i, n = shard["shard"]
                    raise BadInput(src, f"missing or incomplete: rerun shard {i}/{n}")
                shutil.copyfile(src, episode_path(tmp, index))
                records.append(done | {"skipped": False, "path": str(episode_path(out, index))})
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    cfg = shards[0]["config"]
    config = CollectConfig(
        **{
            **cfg,
            "out": str(out),
            "shard": None,
            "policies": tuple(tuple(p) for p in cfg.get("policies", ())),
        }
    )
    return summarise(records, config, shards[0]["world"])


# --------------------------------------------------------------------------- extract
def merge_extract(shards: list[dict], out: str | Path) -> dict[str, Any]:
    """One feature table of the shards' rows in shard order, with the whole run's schema."""
    import pyarrow.parquet as pq

    from vslearn.logs.tables import (
        INPUT_SOURCES_KEY,
        INPUTS_KEY,
        FeatureTableWriter,
        check_stdout_free,
        copy_to_stdout,
        feature_schema,
        is_stdio,
        table_targets,
    )
    from vslearn.stages.extract import concatenate_parts

    to_stdout = is_stdio(out)
    if to_stdout:
        check_stdout_free()
    elif Path(out).suffix != ".parquet":
        raise VslearnError(
            f"--out {out}: extract shards merge into a .parquet file, or - for stdout"
        )
    inputs: list[str] = []
    sources: dict[str, str] = {}
    targets = None
    for shard in shards:
        meta = pq.read_schema(shard["path"]).metadata or {}
        own = json.loads(meta[INPUTS_KEY]) if INPUTS_KEY in meta else []
        own_sources = json.loads(meta[INPUT_SOURCES_KEY]) if INPUT_SOURCES_KEY in meta else {}
        for column in own:
            if column not in inputs:
                inputs.append(column)
                if column in own_sources:
                    sources[column] = own_sources[column]
        names = table_targets(pq.read_schema(shard["path"]))
        if targets is not None and names != targets:
            raise BadInput(shard["path"], f"custom targets {names}, the other shards' {targets}")
        targets = names
    schema = feature_schema(inputs, sources, tuple(targets or ()))
    workdir = Path(tempfile.mkdtemp(prefix="vslearn-merge-")) if to_stdout else None
    table_path = workdir / "stdout.parquet" if workdir is not None else Path(out)
    try:
        rows, visible = concatenate_parts(
            [str(s["path"]) for s in shards],
            table_path,
            FeatureTableWriter,
            schema,
            tuple(targets or ()),
        )
        if to_stdout:
            copy_to_stdout(table_path)
    finally:
        if workdir is not None:
            shutil.rmtree(workdir, ignore_errors=True)
    return {
        "out": str(out),
        "shards": len(shards),
        "logs": shards[0]["items"],
        "rows": rows,
        "command_columns": inputs,
        "visible": {t: (v / rows if rows else 0.0) for t, v in visible.items()},
    }


# --------------------------------------------------------------------------- evaluate
def merge_evaluate(shards: list[dict], out: str | Path) -> dict[str, Any]:
    """Every shard's trial rows, the filmed trials played again, written as one evaluate."""
    from vslearn.logs.tables import read_parquet
    from vslearn.stages.configs import EvaluateConfig
    from vslearn.stages.evaluate import TrialSpec, run_trial_chunk, write_outputs

    first = shards[0]
    config = EvaluateConfig(**{**first["config"], "shard": None})
    others = [(label, behaviour, agents) for label, behaviour, agents in first["others"]]
    rows: list[dict] = []
    other_rows: list[list[dict]] = [[] for _ in others]
    labels = [label for label, _, _ in others]
    for shard in shards:
        folder = Path(shard["path"])
        own = read_parquet(folder / "results.parquet").to_pylist()
        if [r["trial"] for r in own] != list(range(*shard["span"])):
            raise BadInput(folder / "results.parquet", "does not hold the shard's trials")
        rows += own
        if others:
            for row in read_parquet(folder / "comparison.parquet").to_pylist():
                label = row.pop("run")
                if label not in labels:
                    raise BadInput(folder / "comparison.parquet", f"unknown run {label!r}")
                other_rows[labels.index(label)].append(row)
    for t in range(min(config.samples, config.trials)):
        spec = TrialSpec(config.scenario, config.world, config.seed, [t], first["agents"], 0.0, [t])
        filmed = run_trial_chunk(spec)[0]
        film = filmed.pop("_film")
        if filmed != rows[t]:
            raise VslearnError(
                f"merge: trial {t} played again differs from its shard's row: were the "
                "policies changed since the shards ran?"
            )
        rows[t]["_film"] = film
    summary = write_outputs(
        Path(out),
        config,
        first["world"],
        first["agents"],
        others,
        rows,
        other_rows,
        first.get("training") or [],
    )
    return summary
