"""Memory and time of ``identify --validate`` out of core against in memory.

    python benchmarks/bench_validate_scale.py --rows 1e6

The held-out table: benchmarks/bench_identify_scale.py's (m = 2 ternary inputs, q = 4
outputs, four episodes, a few missing rows, one row group per chunk); the model: identify
on a 1e5-row table of the same system (another seed). Each validation runs in a fresh
process, its peak memory the child's ``ru_maxrss``: out of core,
``vslearn.stages.identify.run_validation`` as ``--validate`` calls it; in memory, the
table read whole and ``vslearn.sysid.validate.validate`` (what --validate did before).
The two reports are compared (fit and NRMSE per output, rows, rows predicted).
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from bench_identify_scale import INPUTS, OUTPUTS, write_table  # noqa: E402

REPORT = ("one_step_fit", "one_step_nrmse", "free_run_fit", "free_run_nrmse")


def child(mode: str, model_path: str, table: str) -> None:
    from vslearn.stages.identify import run_validation
    from vslearn.sysid.config import IdentifyConfig
    from vslearn.sysid.cva import CVA
    from vslearn.sysid.search import CVASearch
    from vslearn.sysid.series import load_generic
    from vslearn.sysid.validate import validate

    model = json.loads(Path(model_path).read_text())
    t0 = time.perf_counter()
    if mode == "streamed":
        config = IdentifyConfig(
            search=CVASearch(),
            input_columns=INPUTS,
            output_columns=OUTPUTS,
            episode_column="episode",
        )
        (report,) = run_validation([model], [Path(table)], config)
        report.pop("_arrays")
    else:
        s = load_generic([Path(table)], INPUTS, OUTPUTS, "episode", "model")
        report, _, _ = validate(CVA.from_dict(model), s.u, s.y, s.episodes)
    seconds = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(json.dumps({"seconds": seconds, "peak_mb": peak, "report": report}))


def run_child(*args: str) -> dict:
    env = {"VSLEARN_QUIET": "1", "PYTHONPATH": str(Path(__file__).parents[1])}
    done = subprocess.run(
        [sys.executable, __file__, "--child", *args],
        capture_output=True,
        text=True,
        env={**__import__("os").environ, **env},
    )
    if done.returncode:
        raise SystemExit(f"child failed: {done.stderr}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", default="1e6", help="held-out table sizes, comma-separated")
    parser.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(*args.child)
        return
    from vslearn.cli import run

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        train = write_table(tmp / "train.parquet", 100_000, seed=7)
        cols = ["--inputs", ",".join(INPUTS), "--outputs", ",".join(OUTPUTS)]
        code = run(
            ["identify", str(train), *cols, "--episode-column", "episode"]
            + ["--out", str(tmp / "model"), "--workers", "1"]
        )
        if code:
            raise SystemExit("identify failed")
        model = str(tmp / "model" / "model.json")
        print("| rows | out of core: time, peak | in memory: time, peak | reports |")
        print("|---|---|---|---|")
        for rows in [int(float(r)) for r in args.rows.split(",")]:
            held = write_table(tmp / f"held{rows}.parquet", rows, seed=3)
            streamed = run_child("streamed", model, str(held))
            memory = run_child("in-memory", model, str(held))
            a, b = streamed["report"], memory["report"]
            worst = max(
                float(np.max(np.abs(np.subtract(a[k], b[k])) / np.maximum(np.abs(b[k]), 1e-300)))
                for k in REPORT
            )
            same = (a["n_rows"], a["n_predicted"]) == (b["n_rows"], b["n_predicted"])
            print(
                f"| {rows:,} | {streamed['seconds']:.1f} s, {streamed['peak_mb']:.0f} MB "
                f"| {memory['seconds']:.1f} s, {memory['peak_mb']:.0f} MB "
                f"| {'equal' if same and worst < 1e-9 else 'DIFFERENT'} "
                f"(max relative delta {worst:.1e}) |"
            )


if __name__ == "__main__":
    main()
