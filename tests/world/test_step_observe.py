"""A world step that computes only some cameras changes nothing else."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from vslearn.world import SoccerWorld, load_world_profile


@pytest.mark.parametrize("noise", [False, True])
def test_observing_one_camera_keeps_its_frames_and_the_worlds_stream(noise):
    profile = load_world_profile("sim")
    if noise:
        profile = dataclasses.replace(
            profile, noise=dataclasses.replace(profile.noise, drop_prob=0.2, feature_sigma=1.5)
        )
    both, one = SoccerWorld(profile, seed=4), SoccerWorld(profile, seed=4)
    rng = np.random.default_rng(0)
    for episode in range(3):
        both.reset("pass_shoot", seed=episode)
        one.reset("pass_shoot", seed=episode)
        done = False
        while not done:
            actions = {"passer": int(rng.integers(7)), "shooter": int(rng.integers(7))}
            a, b = both.step(actions), one.step(actions, observe=("passer",))
            assert list(b.observations) == ["passer"]
            pa, pb = a.observations["passer"], b.observations["passer"]
            assert (pa.features, pa.dropped) == (pb.features, pb.dropped)
            assert (a.truth, a.rewards, a.events, a.done) == (b.truth, b.rewards, b.events, b.done)
            done = a.done
    assert both.rng.random() == one.rng.random()
