"""The world figures of docs/world.md (like the paper's Fig. 7): a top view of one scripted
pass-then-shoot episode with the paths, and a strip of each robot's camera frames.

    python benchmarks/make_figures.py [--out docs/img] [--seed 0]

Runs scripted pass_shoot episodes from --seed on until one has both a pass and a goal.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from vslearn.report.figures import camera_strip as strip


def find_episode(profile: str, seed: int, tries: int = 200):
    from vslearn.world import SoccerWorld, make_behaviour

    for s in range(seed, seed + tries):
        world = SoccerWorld(profile, seed=s, images=True)
        behaviours = {r: make_behaviour("scripted", r) for r in ("shooter", "passer")}
        rng = np.random.default_rng(s)
        obs = world.reset("pass_shoot")
        frames = {"shooter": [obs["shooter"].image], "passer": [obs["passer"].image]}
        trails = {"ball": [], "shooter": [], "passer": []}
        events = []
        while True:
            for k in trails:
                trails[k].append((world.truth[k]["x"], world.truth[k]["y"]))
            if world.done:
                break
            step = world.step({r: behaviours[r].act(obs[r], rng) for r in behaviours})
            obs = step.observations
            events.append(step.events)
            for r in frames:
                frames[r].append(obs[r].image)
        if world.passed and world.scored:
            return s, world, frames, {k: np.array(v) for k, v in trails.items()}, events
    raise SystemExit("no episode with a pass and a goal found")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", default="docs/img")
    parser.add_argument("--seed", type=int, default=11)
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    seed, world, frames, trails, events = find_episode("sim", args.seed)
    n = len(frames["shooter"])
    picks = np.linspace(0, n - 1, 6).round().astype(int).tolist()
    top = world.render_top_view(scale=120, trails=trails)
    cv2.imwrite(str(out / "world_top_view.png"), top[:, :, ::-1])
    for role in ("shooter", "passer"):
        cv2.imwrite(str(out / f"world_camera_{role}.png"), strip(frames[role], picks)[:, :, ::-1])
    # the same first frame in the real profile: noise, blur, colour shift, other tilt
    from vslearn.world import SoccerWorld

    real = SoccerWorld("real", seed=seed, images=True)
    obs = real.reset("pass_shoot")
    sim0 = frames["shooter"][0], frames["passer"][0]
    pair = [sim0[0], obs["shooter"].image, sim0[1], obs["passer"].image]
    cv2.imwrite(
        str(out / "world_sim_vs_real.png"),
        strip(
            pair, [0, 1, 2, 3], labels=["shooter sim", "shooter real", "passer sim", "passer real"]
        )[:, :, ::-1],
    )
    timeline = [(i + 1, e) for i, e in enumerate(events) if e]
    print(f"seed {seed}: {n - 1} steps, events {timeline}; frames at steps {picks}")
    print(
        f"wrote {out}/world_top_view.png, world_camera_shooter.png, world_camera_passer.png, world_sim_vs_real.png"
    )


if __name__ == "__main__":
    main()
