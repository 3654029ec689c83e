"""Speed of `vslearn extract`: frames/s per core from decoded frames, and MB/s end to end from MCAP.

    python benchmarks/bench_extract.py [--frames 2000] [--episodes 6]

1. Decoded frames: camera frames of the soccer world (random play, ``sim`` world) at 160x120 and
   640x480 are rendered first, then only ``FeatureExtractor.vector`` is timed, in this one
   process (= one core), for the ``sim`` and ``real`` colour profiles. Target (issue 4):
   >= 2,000 frames/s at 160x120.
2. End to end: ``vslearn collect`` writes a few episodes with images; ``extract()`` with one
   worker reads them (MCAP, zstd, CDR decoding, vision, Parquet); MB of MCAP per second and
   frames per second.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def world_frames(n: int, width: int, height: int, seed: int = 0) -> list[tuple[str, np.ndarray]]:
    from vslearn.world.world import SoccerWorld

    spec = "sim"
    tmp = None
    if (width, height) != (160, 120):
        tmp = tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False)
        tmp.write(
            f'name = "sim-{width}"\nbase = "sim"\n[camera]\nimage_width = {width}\nimage_height = {height}\n'
        )
        tmp.close()
        spec = tmp.name
    world = SoccerWorld(spec, seed=seed, images=True)
    rng = np.random.default_rng(seed)
    frames: list[tuple[str, np.ndarray]] = []
    obs = world.reset(scenario="pass_shoot")
    while len(frames) < n:
        frames.extend((role, o.image) for role, o in obs.items())
        step = world.step({r: int(rng.integers(7)) for r in ("shooter", "passer")})
        obs = world.reset(scenario="pass_shoot") if step.done else step.observations
    if tmp is not None:
        Path(tmp.name).unlink()
    return frames[:n]


def bench_decoded(n: int) -> None:
    from vslearn.vision.features import FeatureExtractor

    print("== decoded frames, one core (FeatureExtractor.vector)")
    for width, height in ((160, 120), (640, 480)):
        frames = world_frames(n if width == 160 else max(200, n // 8), width, height)
        for colours in ("sim", "real"):
            fx = {r: FeatureExtractor(colours, r) for r in ("shooter", "passer")}
            for role, img in frames[:50]:  # warm-up
                fx[role].vector(img)
            start = time.perf_counter()
            for role, img in frames:
                fx[role].vector(img)
            dt = time.perf_counter() - start
            print(
                f"{width}x{height} colours {colours:<5} {len(frames):>6} frames  {len(frames) / dt:>9.0f} frames/s"
                f"  ({1e6 * dt / len(frames):.0f} us/frame)"
            )


def bench_end_to_end(episodes: int) -> None:
    from vslearn.parallel import get_executor
    from vslearn.stages.extract import ExtractConfig, extract

    print("== end to end from MCAP (one worker)")
    with tempfile.TemporaryDirectory() as tmp:
        logs = Path(tmp) / "logs"
        subprocess.run(
            [
                sys.executable,
                "-m",
                "vslearn",
                "collect",
                "--out",
                str(logs),
                "--episodes",
                str(episodes),
                "--seed",
                "5",
                "--images",
                "--workers",
                "1",
            ],
            check=True,
            stdout=subprocess.DEVNULL,
        )
        size = sum(p.stat().st_size for p in logs.glob("*.mcap")) / 1e6
        for source in ("images", "features"):
            with get_executor("local", workers=1) as ex:
                start = time.perf_counter()
                s = extract(
                    ExtractConfig(source=source),
                    [logs],
                    Path(tmp) / f"{source}.parquet",
                    executor=ex,
                )
                dt = time.perf_counter() - start
            raw = s["rows"] * 160 * 120 * 3 / 1e6  # the rgb8 frames the file holds, decoded
            frames = (
                f"  {raw:6.1f} MB of rgb8 frames ({raw / dt:6.1f} MB/s)"
                if source == "images"
                else ""
            )
            print(
                f"source {source:<8} {s['rows']:>6} rows  {size:6.1f} MB file ({size / dt:6.1f} MB/s)"
                f"{frames}  {s['rows'] / dt:7.0f} frames/s"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=2000)
    parser.add_argument("--episodes", type=int, default=6)
    args = parser.parse_args()
    bench_decoded(args.frames)
    bench_end_to_end(args.episodes)


if __name__ == "__main__":
    main()
