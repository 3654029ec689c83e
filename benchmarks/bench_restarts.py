"""Wall time of ``vslearn train`` with its restarts one after another against at once.

    python benchmarks/bench_restarts.py --models DIR [--role passer] [--restarts 3]
        [--episodes 60] [--workers 2] [--reps 1]

Each repetition trains the same settings twice through the CLI, ``--workers 1`` (the
restarts in turn, in this process) and ``--workers N`` (a process pool), in that order, and
prints both wall times, their ratio, and whether the two policies are the same (policy.npz
byte for byte, policy.json apart from its timing fields and digest): the parallel run must
give the sequential one's result. Models: e.g. ``vslearn collect --out L/pass --episodes 60
--behaviour random --scenario pass --no-images`` (and ``L/shoot`` with ``--scenario shoot``),
then ``vslearn identify L --out M``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("VSLEARN_QUIET", "1")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

TIMING = {"wall_time_s", "digest"}


def _without_timing(doc):
    if isinstance(doc, dict):
        return {k: _without_timing(v) for k, v in doc.items() if k not in TIMING}
    if isinstance(doc, list):
        return [_without_timing(v) for v in doc]
    return doc


def _train(args, out: Path, workers: int) -> float:
    from vslearn.cli import run

    argv = ["train", "--models", str(args.models), "--role", args.role, "--out", str(out)]
    argv += ["--learner", "paper"]  # its restarts
    argv += ["--episodes", str(args.episodes), "--restarts", str(args.restarts)]
    argv += ["--seed", str(args.seed), "--workers", str(workers)]
    if args.config:
        argv += ["--config", str(args.config)]
    t0 = time.perf_counter()
    code = run(argv)
    seconds = time.perf_counter() - t0
    if code != 0:
        raise SystemExit(f"train --workers {workers} exited with {code}")
    return seconds


def _same(a: Path, b: Path) -> bool:
    if (a / "policy.npz").read_bytes() != (b / "policy.npz").read_bytes():
        return False
    ja = json.loads((a / "policy.json").read_text())
    jb = json.loads((b / "policy.json").read_text())
    return _without_timing(ja) == _without_timing(jb)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", type=Path, required=True)
    parser.add_argument("--role", default="passer")
    parser.add_argument("--episodes", type=int, default=60)
    parser.add_argument("--restarts", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--reps", type=int, default=1)
    parser.add_argument("--config", type=Path, help="a --config TOML (e.g. fewer greedy episodes)")
    args = parser.parse_args()
    print(
        f"train --role {args.role} --episodes {args.episodes} --restarts {args.restarts}: "
        f"--workers 1 against --workers {args.workers}, {os.cpu_count()} cores"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(args.reps):
            seq, par = Path(tmp) / f"seq{rep}", Path(tmp) / f"par{rep}"
            t_seq = _train(args, seq, 1)
            t_par = _train(args, par, args.workers)
            print(
                f"  rep {rep}: sequential {t_seq:.1f} s, parallel {t_par:.1f} s, "
                f"speed-up {t_seq / t_par:.2f}x, same policy: {_same(seq, par)}"
            )


if __name__ == "__main__":
    main()
