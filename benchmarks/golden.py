"""The whole chain at fixed seeds, and a file-by-file comparison of two such runs.

A refactoring must not change a result. Run this before and after it and compare:

    python benchmarks/golden.py run before/      # at the old commit
    python benchmarks/golden.py run after/       # at the new one
    python benchmarks/golden.py compare before/ after/

``run`` drives the public CLI (collect with images, extract from images and from the logged
geometry, identify, a short train of each role in the world, from the log and on the models,
evaluate, a short transfer). ``compare`` prints one row per file: ``identical`` (the bytes),
``same`` (equal after removing what holds a time or the run's own folder), or ``DIFFERENT``
with the first difference; it exits 1 if any file differs or is missing on one side.
"""

from __future__ import annotations

import io
import json
import re
import sys
import time
from pathlib import Path

import numpy as np

#: JSON keys whose values are clocks or machine facts, not results
VOLATILE_KEYS = re.compile(r"(wall_time|_time_s$|^time_s$|^seconds$|elapsed|created|timestamp)")


#: the chain, one command a line ({r}: the run's folder); online runs are one run each, with
#: no split guard, so that the whole chain takes minutes
STEPS = """
collect --out {r}/logs --episodes 6 --seed 1 --steps 60 --workers 1
extract {r}/logs --out {r}/features_img.parquet --workers 1
extract {r}/logs --out {r}/features.parquet --source features --workers 1
identify {r}/features.parquet --out {r}/models --lmax 2 --nmax 3 --workers 1
identify {r}/features.parquet --out {r}/generic --inputs u_v,u_phi --outputs ball_cx,ball_cy --lmax 2 --nmax 3 --workers 1
train --models {r}/models --role passer --out {r}/passer --episodes 12 --seed 1 --restarts 1 --split-episodes 0
train --models {r}/models --role shooter --out {r}/shooter --passer {r}/passer --episodes 12 --seed 2 --restarts 1 --split-episodes 0
train --models {r}/models --role passer --out {r}/passer_log --env log --data {r}/features.parquet --episodes 3 --seed 1
train --models {r}/models --role shooter --out {r}/shooter_model --env model --data {r}/features.parquet --episodes 12 --seed 3 --restarts 1 --split-episodes 0
evaluate --passer {r}/passer --shooter {r}/shooter --out {r}/eval --trials 6 --seed 5 --workers 1
transfer --models {r}/models --passer {r}/passer --shooter {r}/shooter --out {r}/transfer --world real --trials 8 --eval-trials 4 --relearn-episodes 2 --seed 4 --workers 1
"""


def steps(root: Path) -> list[list[str]]:
    return [line.format(r=root).split() for line in STEPS.strip().splitlines()]


def run(root: Path) -> int:
    from vslearn.cli import run as cli

    root = root.resolve()
    if root.exists() and any(root.iterdir()):
        print(f"{root}: not empty", file=sys.stderr)
        return 2
    root.mkdir(parents=True, exist_ok=True)
    for argv in steps(root):
        t0 = time.perf_counter()
        code = cli(argv)
        name = " ".join(argv[:2])[:40]
        print(f"{name:<40} exit {code}  {time.perf_counter() - t0:6.1f} s", file=sys.stderr)
        if code != 0:
            return code
    (root / ".golden_root").write_text(str(root))
    # where the code ran from: a shipped world profile's path names the checkout
    (root / ".golden_code").write_text(str(Path(__file__).resolve().parents[1]))
    return 0


def _clean_json(obj, root: list):
    if isinstance(obj, dict):
        return {k: _clean_json(v, root) for k, v in obj.items() if not VOLATILE_KEYS.search(str(k))}
    if isinstance(obj, list):
        return [_clean_json(v, root) for v in obj]
    if isinstance(obj, str):
        for path, name in root:
            obj = obj.replace(path, name)
        return obj
    return obj


def _clean_text(text: str, root) -> str:
    text = _clean_json(text, root)
    # wall times in reports ("12.3 s", "took 4 min")
    return re.sub(r"\d+(\.\d+)? ?(s|min)\b", "<T>", text)


def _first_diff(a, b, path="") -> str:
    if type(a) is not type(b):
        return f"{path}: {type(a).__name__} vs {type(b).__name__}"
    if isinstance(a, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                return f"{path}.{k}: only on one side"
            d = _first_diff(a[k], b[k], f"{path}.{k}")
            if d:
                return d
        return ""
    if isinstance(a, list):
        if len(a) != len(b):
            return f"{path}: length {len(a)} vs {len(b)}"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            d = _first_diff(x, y, f"{path}[{i}]")
            if d:
                return d
        return ""
    return "" if a == b else f"{path}: {a!r} vs {b!r}"


def _same_column(x, y) -> bool:
    """Equal values, NaN equal to NaN (a feature not seen is NaN in both)."""
    if x.type != y.type:
        return False
    if str(x.type) in ("float", "double", "halffloat"):
        return np.array_equal(
            x.to_numpy(zero_copy_only=False), y.to_numpy(zero_copy_only=False), equal_nan=True
        )
    return x.equals(y)


def _parquet_metadata(table, root: list) -> dict:
    """A table's schema metadata, JSON values parsed, paths cleaned."""
    out = {}
    for k, v in (table.schema.metadata or {}).items():
        text = v.decode()
        out[k.decode()] = _clean_json(json.loads(text) if text[:1] in "[{" else text, root)
    return out


def _mcap_records(path: Path, root: list) -> list:
    """An MCAP file's metadata and messages (topic, times, payload), paths cleaned."""
    from mcap.reader import make_reader

    def clean(data: bytes) -> bytes:
        text = data.decode("utf-8", "surrogateescape")
        return _clean_json(text, root).encode("utf-8", "surrogateescape")

    with open(path, "rb") as f:
        reader = make_reader(f)
        out: list = []
        for m in reader.iter_metadata():
            meta = {k: clean(v.encode()) for k, v in m.metadata.items()}
            if b"policy" in meta.get("behaviours", b""):
                # the fingerprint hashes the policy folders, whose policy.json holds wall times
                meta.pop("fingerprint", None)
            out.append(("metadata", m.name, meta))
        for schema, channel, message in reader.iter_messages():
            out.append(
                (
                    channel.topic,
                    schema.name if schema else None,
                    message.log_time,
                    message.publish_time,
                    clean(message.data),
                )
            )
    return out


def compare_file(a: Path, b: Path, root_a: list, root_b: list) -> tuple[str, str]:
    raw_a, raw_b = a.read_bytes(), b.read_bytes()
    if raw_a == raw_b:
        return "identical", ""
    suffix = a.suffix
    if suffix == ".json":
        ja = _clean_json(json.loads(raw_a), root_a)
        jb = _clean_json(json.loads(raw_b), root_b)
        d = _first_diff(ja, jb)
        return ("same", "") if not d else ("DIFFERENT", d)
    if suffix == ".npz":
        za, zb = np.load(io.BytesIO(raw_a)), np.load(io.BytesIO(raw_b))
        if sorted(za.files) != sorted(zb.files):
            return "DIFFERENT", f"members {sorted(za.files)} vs {sorted(zb.files)}"
        for k in za.files:
            if not np.array_equal(za[k], zb[k], equal_nan=za[k].dtype.kind == "f"):
                return "DIFFERENT", f"array {k}"
        return "same", ""
    if suffix == ".parquet":
        import pyarrow.parquet as pq

        ta, tb = pq.read_table(a), pq.read_table(b)
        ja = _parquet_metadata(ta, root_a)
        jb = _parquet_metadata(tb, root_b)
        d = _first_diff(ja, jb, "metadata")
        if d:
            return "DIFFERENT", d
        if ta.column_names != tb.column_names or ta.num_rows != tb.num_rows:
            return "DIFFERENT", "columns or rows"
        for c in ta.column_names:
            if ta.column(c).type == "string":
                va = [_clean_json(v, root_a) for v in ta.column(c).to_pylist()]
                vb = [_clean_json(v, root_b) for v in tb.column(c).to_pylist()]
                if va != vb:
                    return "DIFFERENT", f"column {c}"
            elif not _same_column(ta.column(c), tb.column(c)):
                return "DIFFERENT", f"column {c}"
        return "same", ""
    if suffix == ".mcap":
        ra, rb = _mcap_records(a, root_a), _mcap_records(b, root_b)
        if ra == rb:
            return "same", ""
        for i, (x, y) in enumerate(zip(ra, rb, strict=False)):
            if x != y:
                return "DIFFERENT", f"record {i}: {str(x)[:80]} vs {str(y)[:80]}"
        return "DIFFERENT", f"{len(ra)} vs {len(rb)} records"
    if suffix in (".md", ".txt", ".csv", ".toml"):
        ta, tb = _clean_text(raw_a.decode(), root_a), _clean_text(raw_b.decode(), root_b)
        if ta == tb:
            return "same", ""
        la, lb = ta.splitlines(), tb.splitlines()
        for i, (x, y) in enumerate(zip(la, lb, strict=False)):
            if x != y:
                return "DIFFERENT", f"line {i + 1}: {x[:60]!r} vs {y[:60]!r}"
        return "DIFFERENT", f"{len(la)} vs {len(lb)} lines"
    return "DIFFERENT", f"{len(raw_a)} vs {len(raw_b)} bytes"


def _roots(run: Path) -> list[tuple[str, str]]:
    """The run's own folder and its code checkout, and what they are replaced by."""
    out = [((run / ".golden_root").read_text(), "<ROOT>")]
    if (run / ".golden_code").is_file():
        out.append(((run / ".golden_code").read_text(), "<CODE>"))
    return out


def compare(a: Path, b: Path) -> int:
    root_a, root_b = _roots(a), _roots(b)
    hidden = {Path(".golden_root"), Path(".golden_code")}
    files_a = {p.relative_to(a) for p in a.rglob("*") if p.is_file()} - hidden
    files_b = {p.relative_to(b) for p in b.rglob("*") if p.is_file()} - hidden
    counts: dict[str, int] = {}
    bad = 0
    for rel in sorted(files_a | files_b):
        if rel not in files_a or rel not in files_b:
            status, why = "MISSING", "only in " + ("before" if rel in files_a else "after")
        else:
            status, why = compare_file(a / rel, b / rel, root_a, root_b)
        counts[status] = counts.get(status, 0) + 1
        bad += status in ("DIFFERENT", "MISSING")
        print(f"{status:<10} {rel}" + (f"  ({why})" if why else ""))
    print("; ".join(f"{k}: {v}" for k, v in sorted(counts.items())), f"of {len(files_a | files_b)}")
    return 1 if bad else 0


def main(argv: list[str]) -> int:
    if len(argv) == 2 and argv[0] == "run":
        return run(Path(argv[1]))
    if len(argv) == 3 and argv[0] == "compare":
        return compare(Path(argv[1]), Path(argv[2]))
    print(__doc__, file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
