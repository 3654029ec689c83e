"""``vslearn info``: what a log, bag, image folder, Parquet table, model or policy holds."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from vslearn.errors import BadInput
from vslearn.logs.readers import image_size, is_image_folder, is_ros2_bag, open_log


def describe(path: str | Path) -> dict[str, Any]:
    """A JSON-able description of one path; raises BadInput for anything unreadable."""
    path = Path(path)
    if str(path) == "-":  # a table piped on stdin
        return describe_table(path)
    if not path.exists():
        raise BadInput(path, "no such file or folder")
    if path.is_file() and path.suffix == ".parquet":
        return describe_table(path)
    if path.is_file() and path.suffix == ".json":
        return describe_json(path)
    if path.is_dir() and (path / "policy.json").is_file():
        return describe_json(path / "policy.json")
    if path.is_dir() and any(path.glob("*.json")) and not any(path.glob("*.mcap")):
        models = sorted(path.glob("*.json"))
        return {
            "path": str(path),
            "kind": "folder of JSON artifacts",
            "files": [describe_json(m) for m in models],
        }
    if path.is_dir() and not is_ros2_bag(path):
        from vslearn.logs.readers import find_inputs

        try:
            found = find_inputs([path])
        except BadInput:
            found = []
        if found and found != [path]:  # a folder of logs (an image folder is one input)
            return describe_folder(path, found)
        if not found and not is_image_folder(path):
            raise BadInput(path, "folder holds no logs, bags or image files")
    return describe_log(path)


def describe_folder(path: Path, logs: list[Path]) -> dict[str, Any]:
    """One summary per log of a folder (kind, messages, duration, topics), then the totals; an
    unreadable log is listed with its problem."""
    files: list[dict[str, Any]] = []
    for item in logs:
        try:
            log = open_log(item)
        except BadInput as exc:
            files.append({"path": str(item), "kind": "unreadable", "problem": exc.problem})
            continue
        span = log.time_range_ns()
        topics = log.topics()
        files.append(
            {
                "path": str(item),
                "kind": log.kind,
                "messages": sum(t.count for t in topics),
                "duration_s": round((span[1] - span[0]) / 1e9, 3) if span else 0.0,
                "topics": len(topics),
                "image_topics": sorted(
                    t.name
                    for t in topics
                    if t.msgtype.endswith("Image") or t.msgtype == "image_file"
                ),
            }
        )
    good = [f for f in files if f["kind"] != "unreadable"]
    kinds: dict[str, int] = {}
    for f in good:
        kinds[f["kind"]] = kinds.get(f["kind"], 0) + 1
    return {
        "path": str(path),
        "kind": "folder of logs",
        "logs": len(good),
        "unreadable": len(files) - len(good),
        "kinds": kinds,
        "messages": sum(f["messages"] for f in good),
        "duration_s": round(sum(f["duration_s"] for f in good), 3),
        "files": files,
    }


def describe_log(path: Path) -> dict[str, Any]:
    log = open_log(path)
    span = log.time_range_ns()
    topics = []
    image_topics = {
        t.name for t in log.topics() if t.msgtype.endswith("Image") or t.msgtype == "image_file"
    }
    sizes: dict[str, tuple[int, int]] = {}
    if image_topics:
        for msg in log.messages(topics=image_topics):
            if msg.topic not in sizes:
                sizes[msg.topic] = image_size(msg.data)
            if len(sizes) == len(image_topics):
                break
    for t in log.topics():
        entry: dict[str, Any] = {"topic": t.name, "type": t.msgtype, "count": t.count}
        if t.name in sizes:
            entry["image_size"] = f"{sizes[t.name][0]}x{sizes[t.name][1]}"
        topics.append(entry)
    meta = log.metadata()
    out: dict[str, Any] = {
        "path": str(path),
        "kind": log.kind,
        "messages": sum(t.count for t in log.topics()),
        "duration_s": round((span[1] - span[0]) / 1e9, 3) if span else 0.0,
        "topics": topics,
    }
    if meta:
        out["metadata"] = {
            name: {k: _maybe_json(v) for k, v in values.items()} for name, values in meta.items()
        }
    return out


def _maybe_json(text: str) -> Any:
    try:
        return json.loads(text)
    except (ValueError, TypeError):
        return text


def describe_table(path: Path) -> dict[str, Any]:
    import pyarrow.compute as pc

    from vslearn.logs.tables import (
        FEATURE_COLUMNS,
        is_stdio,
        read_parquet,
        read_stdin_table,
        table_inputs,
        table_targets,
    )

    table = read_stdin_table() if is_stdio(path) else read_parquet(path)
    out: dict[str, Any] = {
        "path": str(path),
        "kind": "parquet table",
        "rows": table.num_rows,
        "columns": [{"name": f.name, "type": str(f.type)} for f in table.schema],
    }
    if all(c in table.column_names for c in FEATURE_COLUMNS):
        out["kind"] = "feature table"
        out["observers"] = sorted(pc.unique(table.column("observer")).to_pylist())
        out["logs"] = len(pc.unique(table.column("log")))
        out["episodes"] = len(pc.unique(table.column("episode")))
        out["visible"] = {
            t: round(float(pc.mean(table.column(f"{t}_visible").cast("float64")).as_py() or 0.0), 4)
            for t in ("ball", "goal", "robot", *table_targets(table))
            if f"{t}_visible" in table.column_names
        }
        if list(table_inputs(table)) != ["u_v", "u_phi"]:
            out["commands"] = list(table_inputs(table))
    return out


def describe_json(path: Path) -> dict[str, Any]:
    from vslearn.logs.artifacts import read_json

    data = read_json(path)
    if not isinstance(data, dict) or "format" not in data:
        raise BadInput(path, "not a vslearn model or policy file (no 'format' field)")
    fmt = data["format"]
    if not isinstance(fmt, str):
        raise BadInput(path, f"format is {fmt!r}, not a string such as vslearn.cva/1")
    _check_contents(path, fmt.split("/")[0])
    out: dict[str, Any] = {"path": str(path), "kind": fmt}
    keys = {
        "vslearn.cva": [
            "observer",
            "target",
            "inputs",
            "outputs",
            "l",
            "k",
            "n",
            "log_det_R",
            "aic",
            "n_samples",
            "n_windows",
            "basis",  # a model rebased onto a simulation model (vslearn.rl.rebase)
        ],
        "vslearn.policy": ["role", "models", "modules", "seed"],
    }.get(fmt.split("/")[0], [])
    for key in keys:
        if key in data:
            out[key] = data[key]
    return out


def _check_contents(path: Path, family: str) -> None:
    """A model or policy file is read by the same reader ``train`` uses, so ``info`` rejects
    (exit 2) what the other commands would reject."""
    if family == "vslearn.cva":
        from vslearn.sysid.model_file import load_model

        load_model(path)
    elif family == "vslearn.policy":
        from vslearn.rl.policy import load_policy

        if path.name != "policy.json":
            raise BadInput(path, "a policy document is its folder's policy.json")
        load_policy(path.parent)
    elif family.startswith("vslearn."):  # another artifact of ours: its digest
        from vslearn.logs.artifacts import read_json
        from vslearn.logs.digest import check_digest

        check_digest(read_json(path), path)
    else:
        raise BadInput(path, f"format family {family!r} is not vslearn's (vslearn.cva, ...)")
