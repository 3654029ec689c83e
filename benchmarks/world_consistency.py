"""How well the rendered camera frames agree with the analytic features (sim profile):
a plain colour mask per target against the logged geometry.

    python benchmarks/world_consistency.py [--episodes 30] [--world sim]
"""

from __future__ import annotations

import argparse

import numpy as np


def main() -> None:
    from vslearn.world import SoccerWorld
    from vslearn.world.render import COLOURS

    parser = argparse.ArgumentParser()
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--world", default="sim")
    args = parser.parse_args()
    world = SoccerWorld(args.world, seed=3, images=True)
    rng = np.random.default_rng(0)
    centre = {t: [] for t in ("ball", "goal", "robot")}
    area = {t: [] for t in centre}
    agree = []
    frames = 0
    for ep in range(args.episodes):
        obs = world.reset(("pass", "shoot", "pass_shoot")[ep % 3])
        while True:
            for role, o in obs.items():
                frames += 1
                img = o.image.astype(int)
                other = "passer" if role == "shooter" else "shooter"
                for t, colour in (
                    ("ball", COLOURS["ball"]),
                    ("goal", COLOURS["goal"]),
                    ("robot", COLOURS[other]),
                ):
                    mask = np.abs(img - np.array(colour)).sum(axis=-1) < 60
                    n = int(mask.sum())
                    f = o.features[t]
                    agree.append((n > 0) == f["visible"])
                    if f["visible"] and n > 0:
                        ys, xs = np.nonzero(mask)
                        centre[t].append(np.hypot(xs.mean() - f["cx"], ys.mean() - f["cy"]))
                        area[t].append(abs(n - f["area"]) / f["area"])
            if world.done:
                break
            step = world.step({r: int(rng.integers(7)) for r in obs})
            obs = step.observations
    print(f"{frames} frames ({args.world}), visibility agreement {np.mean(agree):.4f}")
    print(
        f"{'target':<8}{'n':>7}{'centre err median px':>22}{'p95':>8}{'area err median':>17}{'p95':>8}"
    )
    for t in centre:
        c, a = np.array(centre[t]), np.array(area[t])
        print(
            f"{t:<8}{len(c):>7}{np.median(c):>22.3f}{np.percentile(c, 95):>8.3f}"
            f"{np.median(a):>17.3f}{np.percentile(a, 95):>8.3f}"
        )


if __name__ == "__main__":
    main()
