"""Fuzz the readers with many damaged files: the counts of each outcome per file kind.

    python benchmarks/fuzz_readers.py --cases 2000 [--targets mcap,parquet,...] [--seed 0]

Every case must be ``same`` (read as the original) or ``refused`` (exit 2, one line naming the
file); ``changed``, ``crashed``, ``hung`` and ``bad-message`` are findings, listed at the end.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
os.environ.setdefault("VSLEARN_QUIET", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

from tests.helpers.mutations import TARGETS, run_cases  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=2000, help="cases per file kind")
    parser.add_argument("--targets", default=",".join(TARGETS))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timeout", type=float, default=20.0, help="seconds before a hang")
    args = parser.parse_args()
    findings = []
    print(f"{'file kind':<12} {'cases':>6} {'same':>6} {'refused':>8} {'findings':>9} {'s':>7}")
    for name in args.targets.split(","):
        start = time.perf_counter()
        with tempfile.TemporaryDirectory() as tmp:
            found, counts = run_cases(name, Path(tmp), args.cases, args.seed, args.timeout)
        findings += found
        print(
            f"{name:<12} {sum(counts.values()):>6} {counts['same']:>6} {counts['refused']:>8} "
            f"{len(found):>9} {time.perf_counter() - start:>7.1f}"
        )
    for c in findings:
        print(f"{c.target} {c.kind} #{c.index}: {c.outcome}: {c.detail}")
    sys.exit(1 if findings else 0)


if __name__ == "__main__":
    main()
