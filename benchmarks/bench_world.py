"""World speed: steps per second without and with images, beside a bare pymunk loop with the
same bodies and a whole ``vslearn collect --no-images`` process, and MCAP bytes per episode.
One core, all in the same run. Rates are per CPU-second (time.process_time; for collect,
getrusage of the child process: its start, imports and files included), so that other jobs
on a shared machine do not deflate them; "s/ep" of the MCAP rows is wall time.

    python benchmarks/bench_world.py [--steps 3000] [--collect-episodes 100]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def bare_pymunk(steps: int) -> float:
    """The same space (walls, goal, ball, robots with their joints), stepped with no sensing."""
    from vslearn.world import SoccerWorld

    world = SoccerWorld("sim", seed=0)
    world.reset("pass_shoot")
    space, substeps = world.field.space, world.profile.episode.substeps
    h = world.dt / substeps
    rng = np.random.default_rng(0)
    speeds = rng.uniform(-0.8, 0.8, size=(steps, 2))
    controls = [r.control for r in world.field.robots.values()]
    t0 = time.process_time()
    for i in range(steps):
        for j, c in enumerate(controls):
            c.velocity = (speeds[i, j], 0.0)
        for _ in range(substeps):
            space.step(h)
    return steps / (time.process_time() - t0)


def world_steps(profile: str, images: bool, steps: int) -> float:
    from vslearn.world import SoccerWorld

    world = SoccerWorld(profile, seed=0, images=images)
    rng = np.random.default_rng(0)
    actions = rng.integers(7, size=(steps, 2))
    world.reset("pass_shoot")
    t0 = time.process_time()
    for i in range(steps):
        world.step({"shooter": int(actions[i, 0]), "passer": int(actions[i, 1])})
        if world.done:
            world.reset("pass_shoot")
    return steps / (time.process_time() - t0)


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def collect_process(profile: str, episodes: int) -> float:
    """Steps per CPU-second of a whole ``vslearn collect --no-images --workers 1`` process
    (random behaviour, pass_shoot): the child's CPU time, and its children's, from getrusage."""
    repo = str(Path(__file__).resolve().parents[1])
    env = {**os.environ, "VSLEARN_QUIET": "1"}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [repo, env.get("PYTHONPATH")]))
    with tempfile.TemporaryDirectory() as tmp:
        argv = [sys.executable, "-m", "vslearn", "collect", "--out", str(Path(tmp) / "logs")]
        argv += ["--episodes", str(episodes), "--world", profile, "--no-images"]
        argv += ["--workers", "1", "--seed", "0", "--json"]
        before = _children_cpu()
        done = subprocess.run(argv, env=env, capture_output=True, text=True, check=True)
        cpu = _children_cpu() - before
    return json.loads(done.stdout)["steps"] / cpu


def mcap_bytes(profile: str, images: bool, episodes: int = 4) -> tuple[float, float, float]:
    """(bytes per episode, bytes per step, seconds per episode) for full 150-step episodes."""
    from vslearn.stages.collect import CollectConfig, collect

    with tempfile.TemporaryDirectory() as tmp:
        config = CollectConfig(
            out=str(Path(tmp) / "logs"),
            episodes=episodes,
            world=profile,
            behaviour="random",
            scenario="pass_shoot",
            images=images,
            seed=0,
            steps=150,
        )
        t0 = time.perf_counter()
        summary = collect(config, workers=1)
        dt = time.perf_counter() - t0
    return summary["bytes"] / episodes, summary["bytes"] / summary["steps"], dt / episodes


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--collect-episodes", type=int, default=100)
    args = parser.parse_args()
    rows = [("bare pymunk loop (same bodies, 5 substeps)", bare_pymunk(args.steps))]
    for profile in ("sim", "real"):
        rows.append(
            (f"SoccerWorld {profile}, features only", world_steps(profile, False, args.steps))
        )
        rows.append(
            (
                f"SoccerWorld {profile}, features + 2 images 160x120",
                world_steps(profile, True, args.steps // 2),
            )
        )
        rows.append(
            (
                f"collect {profile} --no-images, whole process ({args.collect_episodes} ep)",
                collect_process(profile, args.collect_episodes),
            )
        )
    print(f"{'world steps per CPU-second (one core)':<56}{'steps/s':>10}")
    for name, rate in rows:
        print(f"{name:<56}{rate:>10.0f}")
    print()
    print(
        f"{'MCAP per 150-step pass_shoot episode (random)':<56}{'kB/ep':>10}{'B/step':>10}{'s/ep':>8}"
    )
    for profile in ("sim", "real"):
        for images in (False, True):
            per_ep, per_step, sec = mcap_bytes(profile, images)
            name = f"{profile}, {'with' if images else 'without'} images"
            print(f"{name:<56}{per_ep / 1000:>10.1f}{per_step:>10.0f}{sec:>8.3f}")


if __name__ == "__main__":
    main()
