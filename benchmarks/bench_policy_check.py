"""What the one check of a policy folder costs, and what it saves on a zip bomb.

    python benchmarks/bench_policy_check.py [--bomb-mib 2048] [--loads 20]

Builds a small shooter policy with ``vslearn train --env log`` (the test helpers' synthetic
models and table), then a copy whose policy.npz also holds an unused member of ``--bomb-mib``
MiB of zeros (a few MiB on disk). Prints, each in a fresh child process: the peak resident
memory of ``load_policy`` on both folders, beside the unchecked read every member of the npz
had before (``unchecked-npz``: ``np.load`` of all members) and the checked read of the arrays
alone (``checked-npz``: ``load_npz`` with the arrays policy.json declares); and the time of
each (the median of ``--loads`` reads; ``checked`` is the whole ``load_policy``: policy.json,
the model files, the arrays, the controller).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

os.environ.setdefault("VSLEARN_QUIET", "1")
ROOT = Path(__file__).resolve().parents[1]

CHILD = """
import resource, statistics, sys, time
import numpy as np
from vslearn.errors import BadInput
from vslearn.rl.policy import load_policy
mode, folder, loads = sys.argv[1], sys.argv[2], int(sys.argv[3])
def unchecked():
    with np.load(folder + "/policy.npz", allow_pickle=False) as data:
        return {k: data[k] for k in data.files}
def checked_npz():
    import json
    from pathlib import Path
    from vslearn.logs.artifacts import load_npz
    from vslearn.rl.policy_check import expected_arrays
    doc = Path(folder) / "policy.json"
    specs = expected_arrays(json.loads(doc.read_text()), doc)[0]
    return load_npz(Path(folder) / "policy.npz", specs, declared_by="policy.json")
read = {
    "checked": load_policy,
    "checked-npz": lambda f: checked_npz(),
    "unchecked-npz": lambda f: unchecked(),
}[mode]
times, outcome = [], "read"
for _ in range(loads):
    t = time.perf_counter()
    try:
        read(folder)
    except BadInput as exc:
        outcome = "refused: " + exc.problem
    times.append(time.perf_counter() - t)
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(f"{peak:.0f}\\t{statistics.median(times) * 1e3:.2f}\\t{outcome}")
"""


def _train(root: Path) -> Path:
    sys.path.insert(0, str(ROOT))
    from tests.helpers.rl import write_feature_table, write_role_models
    from vslearn.cli import run

    table = write_feature_table(root / "f.parquet", "shooter")
    models = write_role_models(root / "models", "shooter")
    policy = root / "policy"
    args = ["train", "--models", str(models), "--role", "shooter", "--env", "log"]
    with contextlib.redirect_stdout(io.StringIO()):
        code = run([*args, "--data", str(table), "--episodes", "5", "--out", str(policy)])
    assert code == 0
    return policy


def _bomb(policy: Path, mib: int) -> Path:
    import numpy as np

    folder = policy.parent / "bomb"
    shutil.copytree(policy, folder)
    with zipfile.ZipFile(folder / "policy.npz", "a", zipfile.ZIP_DEFLATED) as zf:
        with zf.open("bomb.npy", "w", force_zip64=True) as fh:
            header = {"descr": "<f8", "fortran_order": False, "shape": (mib * 2**20 // 8,)}
            np.lib.format.write_array_header_1_0(fh, header)
            chunk = bytes(2**20)
            for _ in range(mib):
                fh.write(chunk)
    return folder


def _child(mode: str, folder: Path, loads: int) -> list[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run(
        [sys.executable, "-c", CHILD, mode, str(folder), str(loads)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    return out.stdout.strip().split("\t")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bomb-mib", type=int, default=2048)
    parser.add_argument("--loads", type=int, default=20)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        policy = _train(Path(tmp))
        bomb = _bomb(policy, args.bomb_mib)
        size = (bomb / "policy.npz").stat().st_size / 2**20
        print(f"bomb policy.npz: {size:.1f} MiB on disk, {args.bomb_mib} MiB inflated")
        print("folder\tread\tpeak RSS MiB\tms per read\toutcome")
        for name, folder, loads in (("valid", policy, args.loads), ("bomb", bomb, 1)):
            for mode in ("unchecked-npz", "checked-npz", "checked"):
                peak, ms, outcome = _child(mode, folder, loads)
                print(f"{name}\t{mode}\t{peak}\t{ms}\t{outcome}")


if __name__ == "__main__":
    main()
