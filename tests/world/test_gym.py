"""The Gymnasium environments pass the env checker and are seeded per Gymnasium."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import vslearn.world  # noqa: F401  (registers the ids)
from vslearn.world.gym_env import SENTINEL, observation_vector


@pytest.mark.parametrize("env_id", ["vslearn/Pass-v0", "vslearn/Shoot-v0", "vslearn/PassShoot-v0"])
def test_env_checker_passes(env_id):
    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=False)
    assert env.action_space.n == 7 and env.observation_space.shape == (23,)


def test_same_seed_same_trajectory():
    runs = []
    for _ in range(2):
        env = gym.make("vslearn/Pass-v0")
        obs, _ = env.reset(seed=7)
        env.action_space.seed(7)
        trace = [obs]
        for _ in range(30):
            obs, reward, term, trunc, info = env.step(env.action_space.sample())
            trace.append(np.append(obs, reward))
            if term or trunc:
                break
        runs.append(np.concatenate(trace))
    assert np.array_equal(runs[0], runs[1])


def test_observation_vector_uses_the_sentinel_and_flags():
    v = observation_vector(
        {
            "ball": {"visible": True, "area": 10.0, "cx": 1.0, "cy": 2.0, "r": 1.8},
            "goal": {"visible": False},
            "robot": {"visible": False},
        }
    )
    assert v[:4].tolist() == pytest.approx([10.0, 1.0, 2.0, 1.8])
    assert (v[4:20] == SENTINEL).all() and v[20:].tolist() == [1.0, 0.0, 0.0]


def test_scripted_shooter_scores_sometimes_in_the_shoot_env():
    from vslearn.world import make_behaviour

    env = gym.make("vslearn/Shoot-v0").unwrapped
    kicker = make_behaviour("scripted", "shooter")
    goals = 0
    for seed in range(6):
        env.reset(seed=seed)
        done = False
        while not done:
            a = kicker.act(env._obs["shooter"], env.np_random)
            _, reward, term, trunc, info = env.step(a)
            done = term or trunc
        goals += info["scored"]
    assert goals >= 1
