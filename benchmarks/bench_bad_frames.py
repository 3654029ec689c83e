"""What bounding the frame size costs and saves: the header read per frame, and the peak memory
of `vslearn info` on a 14 KB log whose JPEG frame claims 16000x16000 pixels.

    python benchmarks/bench_bad_frames.py [--frames 500]

1. Per frame: ``image_dimensions`` (the header read before decoding) beside ``cv2.imdecode``
   of the same 640x480 PNG and JPEG, in this one process.
2. Peak memory: ``vslearn info`` in a child process on the corpus case ``huge_jpeg``
   (tests/helpers/bad_data.py) and on the valid log it was made from; the maximum resident set
   size of each child (refused before decoding: about the size of the valid run).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def per_frame(frames: int) -> None:
    import cv2

    from vslearn.logs.image_header import image_dimensions

    rng = np.random.default_rng(0)
    img = np.repeat(rng.integers(0, 256, (480, 640, 1), dtype=np.uint8), 3, axis=2)
    for ext in (".png", ".jpg"):
        buf = cv2.imencode(ext, img)[1]
        t0 = time.perf_counter()
        for _ in range(frames):
            image_dimensions(buf)
        header = (time.perf_counter() - t0) / frames
        t0 = time.perf_counter()
        for _ in range(frames):
            cv2.imdecode(buf, cv2.IMREAD_COLOR)
        decode = (time.perf_counter() - t0) / frames
        print(
            f"{ext[1:]:>4} 640x480: header {header * 1e6:8.1f} us, imdecode {decode * 1e6:8.1f} us"
            f" per frame ({header / decode:.2%} of the decode)"
        )


def child_peak_mb(args: list[str]) -> tuple[int, float]:
    """Exit code and peak RSS (MB) of ``python -m vslearn ARGS`` (one child at a time)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    done = subprocess.run(
        [sys.executable, "-m", "vslearn", *args],
        capture_output=True,
        env={"PYTHONPATH": str(ROOT), "VSLEARN_QUIET": "1", "PATH": "/usr/bin:/bin"},
    )
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return done.returncode, max(peak, before) / 1024


def peak_memory() -> None:
    sys.path.insert(0, str(ROOT))
    from tests.helpers.bad_data import bad_log, collected_log

    with tempfile.TemporaryDirectory() as tmp:
        with contextlib.redirect_stdout(io.StringIO()):  # collect's summary table
            log = collected_log(Path(tmp) / "valid", steps=3)
        bad = bad_log(log, Path(tmp) / "huge_jpeg.mcap", "huge_jpeg", index=0)
        # the valid run first: ru_maxrss of the children is a running maximum
        for name, path in (("valid log", log), ("huge_jpeg", bad)):
            code, mb = child_peak_mb(["info", str(path)])
            print(
                f"vslearn info {name:<9} ({path.stat().st_size / 1e3:.0f} KB): exit {code}, "
                f"peak RSS of the children so far {mb:.0f} MB"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=500)
    args = parser.parse_args()
    per_frame(args.frames)
    peak_memory()


if __name__ == "__main__":
    main()
