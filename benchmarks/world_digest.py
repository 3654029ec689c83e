"""Digests of everything the world and collect produce, to show that a speed-up changed
no float: run it before and after, the lines must be identical.

    python benchmarks/world_digest.py [--steps 2000] [--episodes 20]

One sha256 per (profile, scenario, observe) over the repr() of every step's observation
features, dropped flags, truth, events, rewards and done (repr() of a float round-trips,
so equal digests mean equal bits and equal types); one over a few steps' camera images;
one over the MCAP files of ``collect --no-images --episodes N --seed 0`` and one over two
episodes with images.
"""

from __future__ import annotations

import argparse
import hashlib
import tempfile
from pathlib import Path

import numpy as np

PROFILES = ("sim", "real", "harsh")
SCENARIOS = ("pass", "shoot", "pass_shoot")
OBSERVE = (None, ("shooter",), ("passer",))


def world_digest(profile: str, scenario: str, observe, steps: int) -> str:
    """Steps with random actions, a new episode whenever one ends."""
    from vslearn.world import SoccerWorld

    h = hashlib.sha256()
    world = SoccerWorld(profile, seed=7)
    rng = np.random.default_rng(1)
    obs = world.reset(scenario)
    h.update(repr({r: (o.features, o.dropped, o.truth) for r, o in obs.items()}).encode())
    for _ in range(steps):
        actions = {"shooter": int(rng.integers(7)), "passer": int(rng.integers(7))}
        result = world.step(actions, observe=observe)
        h.update(
            repr(
                (
                    {r: (o.features, o.dropped) for r, o in result.observations.items()},
                    result.truth,
                    result.events,
                    result.rewards,
                    result.done,
                )
            ).encode()
        )
        if result.done:
            obs = world.reset(scenario)
            h.update(repr({r: (o.features, o.truth) for r, o in obs.items()}).encode())
    return h.hexdigest()[:16]


def image_digest(profile: str, steps: int) -> str:
    from vslearn.world import SoccerWorld

    h = hashlib.sha256()
    world = SoccerWorld(profile, seed=3, images=True)
    rng = np.random.default_rng(2)
    world.reset("pass_shoot")
    for _ in range(steps):
        result = world.step({"shooter": int(rng.integers(7)), "passer": int(rng.integers(7))})
        for role, o in result.observations.items():
            h.update(role.encode() + o.image.tobytes() + repr(o.features).encode())
        if result.done:
            world.reset("pass_shoot")
    return h.hexdigest()[:16]


def mcap_digest(episodes: int, images: bool, world: str = "sim") -> str:
    from vslearn.stages.collect import CollectConfig, collect

    h = hashlib.sha256()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "logs"
        config = CollectConfig(out=str(out), episodes=episodes, world=world, images=images, seed=0)
        collect(config, workers=1)
        for path in sorted(out.glob("*.mcap")):
            h.update(path.name.encode() + path.read_bytes())
    return h.hexdigest()[:16]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--episodes", type=int, default=20)
    args = parser.parse_args()
    for profile in PROFILES:
        for scenario in SCENARIOS:
            for observe in OBSERVE:
                digest = world_digest(profile, scenario, observe, args.steps)
                print(
                    f"world {profile:<6}{scenario:<11}{','.join(observe or ('both',)):<9}{digest}"
                )
        print(f"images {profile:<25}{image_digest(profile, 60)}")
    print(f"mcap --no-images {args.episodes} ep sim        {mcap_digest(args.episodes, False)}")
    print(
        f"mcap --no-images {args.episodes} ep harsh      {mcap_digest(args.episodes, False, 'harsh')}"
    )
    print(f"mcap images 2 ep sim                {mcap_digest(2, True)}")


if __name__ == "__main__":
    main()
