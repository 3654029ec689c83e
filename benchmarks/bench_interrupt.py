"""How fast a run stops: Ctrl-C / SIGTERM to exit, and SIGKILL of the parent to its workers' end.

    python benchmarks/bench_interrupt.py [--repeats 3] [--workers 2]

Each repeat starts ``vslearn collect`` (long episodes, ``--workers``) in its own session, waits
until its workers write episodes, then sends the signal and times (Linux, /proc):
- SIGINT to the process group (a terminal's Ctrl-C) and SIGTERM to the parent: until the
  parent has exited (its one line said) and until no process of the run is left;
- SIGKILL to the parent alone: until no worker is left (the kernel's PR_SET_PDEATHSIG).
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.test_kill import session, start, wait_for  # noqa: E402


def one(signum: int, group: bool, workers: int) -> tuple[float, float]:
    """(seconds to the parent's exit, seconds until no process of the run is left)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "logs"
        args = ("collect", "--out", out, "--episodes", "40", "--steps", "300")
        proc = start(*args, "--workers", workers, cwd=Path(tmp))
        try:
            wait_for(lambda: list(out.glob(".*.part")), 120, "an episode being written")
            t0 = time.perf_counter()
            os.killpg(proc.pid, signum) if group else os.kill(proc.pid, signum)
            proc.wait()
            exited = time.perf_counter() - t0
            while session(proc.pid):
                time.sleep(0.005)
            return exited, time.perf_counter() - t0
        finally:
            for pid in session(proc.pid):
                os.kill(pid, signal.SIGKILL)
            proc.stderr.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    a = parser.parse_args()
    cases = [
        ("Ctrl-C (SIGINT to the group)", signal.SIGINT, True),
        ("SIGTERM to the parent", signal.SIGTERM, False),
        ("SIGKILL to the parent", signal.SIGKILL, False),
    ]
    print(f"vslearn collect, {a.workers} workers, median of {a.repeats}:")
    for label, signum, group in cases:
        times = [one(signum, group, a.workers) for _ in range(a.repeats)]
        exited = statistics.median(t[0] for t in times)
        gone = statistics.median(t[1] for t in times)
        print(f"  {label:<30} parent gone {exited * 1e3:6.0f} ms, all gone {gone * 1e3:6.0f} ms")


if __name__ == "__main__":
    main()
