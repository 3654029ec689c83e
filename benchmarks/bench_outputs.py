"""What the output-folder safety costs: taking and releasing an output's lock, and writing a
folder of files in a staging folder swapped in whole, against writing them in place.

    python benchmarks/bench_outputs.py [--files 50] [--size 2000] [--repeat 100]

Both folder writes use vslearn's atomic file writes (temporary name, rename); the staged one
adds the staging folder, the swap and the removal of the previous version.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from vslearn.logs import outputs
from vslearn.logs.artifacts import write_bytes_atomic


def per_run(fn, repeat: int) -> float:
    t0 = time.perf_counter()
    for _ in range(repeat):
        fn()
    return (time.perf_counter() - t0) / repeat


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--files", type=int, default=50)
    parser.add_argument("--size", type=int, default=2000)
    parser.add_argument("--repeat", type=int, default=100)
    args = parser.parse_args()
    data = b"x" * args.size
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out"
        out.mkdir()

        def write(folder: Path) -> None:
            for i in range(args.files):
                write_bytes_atomic(folder / f"m{i}.json", data)

        def lock() -> None:
            with outputs.locked_output(out, "bench"):
                pass

        def staged() -> None:
            with outputs.locked_output(out, "bench"), outputs.staged_folder(out, ("*",), "x") as s:
                write(s)

        lock_s = per_run(lock, args.repeat)
        in_place_s = per_run(lambda: write(out), args.repeat)
        staged_s = per_run(staged, args.repeat)
    print(f"lock taken and released: {lock_s * 1e3:.2f} ms")
    print(f"{args.files} files of {args.size} B written in place: {in_place_s * 1e3:.2f} ms")
    print(
        f"{args.files} files of {args.size} B staged and swapped in (lock included): "
        f"{staged_s * 1e3:.2f} ms ({staged_s / in_place_s:.2f} x in place)"
    )


if __name__ == "__main__":
    main()
