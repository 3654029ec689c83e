"""The README's first Quickstart command, timed: ``vslearn pipeline --budget B`` beside a bare
``collect`` of the same episodes in the same run (so that a loaded machine shows as a slow
collect, not as a slow pipeline).

    python benchmarks/bench_pipeline.py [--budget quick] [--keep DIR]

Prints each step's wall time (from the pipeline's own record), the total, the CPU time of
the process and its children, and the ratio of the total to the bare collect.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def timed(argv: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "vslearn", *argv], check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--budget", default="quick")
    parser.add_argument("--keep", type=Path, help="keep the pipeline's folder here")
    args = parser.parse_args()
    from vslearn.stages.pipeline import BUDGETS

    budget = BUDGETS[args.budget]
    root = Path(tempfile.mkdtemp(prefix="bench-pipeline-"))
    out = args.keep or root / "run"
    os.environ.setdefault("VSLEARN_QUIET", "1")
    collect = timed(
        ["collect", "--out", str(root / "bare"), "--episodes", str(budget.collect_episodes)]
        + ["--behaviour", "random", "--scenario", "pass", "--no-images"]
    )
    total = timed(["pipeline", "--out", str(out), "--budget", args.budget])
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    steps = json.loads((out / "pipeline.json").read_text())["steps"]
    print(f"{'step':<16}{'seconds':>9}")
    for name, step in steps.items():
        print(f"{name:<16}{step['seconds']:>9.1f}")
    print(f"{'total (wall)':<16}{total:>9.1f}")
    print(f"CPU time (user + sys, both runs): {usage.ru_utime + usage.ru_stime:.0f} s")
    print(f"bare collect of {budget.collect_episodes} pass episodes: {collect:.1f} s")
    print(f"pipeline / bare collect: {total / collect:.1f}x")
    shutil.rmtree(root, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
