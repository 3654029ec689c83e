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
    return 0


def _clean_json(obj, root: str):
    if isinstance(obj, dict):
        return {k: _clean_json(v, root) for k, v in obj.items() if not VOLATILE_KEYS.search(str(k))}
    if isinstance(obj, list):
        return [_clean_json(v, root) for v in obj]
    if isinstance(obj, str):
        return obj.replace(root, "<ROOT>")
    return obj


def _clean_text(text: str, root: str) -> str:
    text = text.replace(root, "<ROOT>")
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


def compare_file(a: Path, b: Path, root_a: str, root_b: str) -> tuple[str, str]:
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
        ma = {
            k: v.decode().replace(root_a, "<ROOT>") for k, v in (ta.schema.metadata or {}).items()
        }
        mb = {
            k: v.decode().replace(root_b, "<ROOT>") for k, v in (tb.schema.metadata or {}).items()
        }
        ja = {
            k: _clean_json(json.loads(v), "<ROOT>") if v[:1] in "[{" else v for k, v in ma.items()
        }
        jb = {
            k: _clean_json(json.loads(v), "<ROOT>") if v[:1] in "[{" else v for k, v in mb.items()
        }
        d = _first_diff(ja, jb, "metadata")
        if d:
            return "DIFFERENT", d
        cols = [c for c in ta.column_names if c not in ("source", "file", "path")]
        if ta.column_names != tb.column_names or not ta.select(cols).equals(tb.select(cols)):
            return "DIFFERENT", "table values"
        for c in set(ta.column_names) - set(cols):
            va = [str(v).replace(root_a, "<ROOT>") for v in ta.column(c).to_pylist()]
            vb = [str(v).replace(root_b, "<ROOT>") for v in tb.column(c).to_pylist()]
            if va != vb:
                return "DIFFERENT", f"column {c}"
        return "same", ""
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


def compare(a: Path, b: Path) -> int:
    root_a = (a / ".golden_root").read_text()
    root_b = (b / ".golden_root").read_text()
    files_a = {p.relative_to(a) for p in a.rglob("*") if p.is_file()} - {Path(".golden_root")}
    files_b = {p.relative_to(b) for p in b.rglob("*") if p.is_file()} - {Path(".golden_root")}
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
