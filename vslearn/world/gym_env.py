"""A Gymnasium environment on the soccer world, for trying other RL libraries on it.

Registered ids (importing :mod:`vslearn.world` registers them; or use
``gymnasium.make("vslearn.world:vslearn/Pass-v0")``):

- ``vslearn/Pass-v0``: the learner is the passer, scenario ``pass``, the shooter stationary.
- ``vslearn/Shoot-v0``: the learner is the shooter, scenario ``shoot``, the passer stationary.
- ``vslearn/PassShoot-v0``: the learner is the shooter, the passer plays the scripted kicker.

Observation: the learner's camera features as a float32 vector: ball (4), goal (11),
other robot (5) in the feature-table order, ``-1`` where a target is not visible (the
sentinel; image features are never below -0.5), then the three visibility flags (0/1).
Action: ``Discrete(7)`` (vslearn.actions). Reward: the learner's reward. ``terminated`` on
a goal, a completed pass (``pass``) or a ball out; ``truncated`` on the timeout.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from vslearn.feature_rows import TARGET_KEYS
from vslearn.world.behaviours import make_behaviour
from vslearn.world.profiles import WorldProfile, load_world_profile
from vslearn.world.world import SoccerWorld

SENTINEL = -1.0
_TARGETS = ("ball", "goal", "robot")
OBS_KEYS = [(t, k) for t in _TARGETS for k in TARGET_KEYS[t]]


def observation_vector(features: dict) -> np.ndarray:
    """The JSON features of one camera -> the env's observation vector (float32)."""
    out = np.full(len(OBS_KEYS) + len(_TARGETS), SENTINEL, dtype=np.float32)
    i = 0
    for j, t in enumerate(_TARGETS):
        entry = features.get(t) or {}
        visible = bool(entry.get("visible"))
        for k in TARGET_KEYS[t]:
            if visible:
                out[i] = entry[k]
            i += 1
        out[len(OBS_KEYS) + j] = 1.0 if visible else 0.0
    return out


class SoccerEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        role: str = "passer",
        scenario: str = "pass",
        world: str | WorldProfile = "sim",
        other: str = "stationary",
        max_steps: int | None = None,
        render_mode: str | None = None,
    ):
        if role not in ("passer", "shooter"):
            raise ValueError("role must be passer or shooter")
        self.role, self.other_role = role, ("shooter" if role == "passer" else "passer")
        self.scenario = scenario
        self.profile = world if isinstance(world, WorldProfile) else load_world_profile(world)
        self.render_mode = render_mode
        self._world = SoccerWorld(self.profile, seed=0, images=False, max_steps=max_steps)
        self._other = make_behaviour(other, self.other_role)
        cam = self.profile.cameras[role]
        w, h = cam.image_width, cam.image_height
        high = []
        for _t, k in OBS_KEYS:
            if k == "area":
                high.append(float(w * h))
            elif k.startswith("x") or k == "cx" or k == "w":
                high.append(float(w))
            elif k == "r":
                high.append(float(4 * max(w, h)))
            else:
                high.append(float(h))
        high += [1.0] * len(_TARGETS)
        low = [SENTINEL] * len(OBS_KEYS) + [0.0] * len(_TARGETS)
        self.observation_space = spaces.Box(
            np.array(low, np.float32), np.array(high, np.float32), dtype=np.float32
        )
        self.action_space = spaces.Discrete(7)
        self._obs = None

    def _vector(self) -> np.ndarray:
        v = observation_vector(self._obs[self.role].features)
        return np.clip(v, self.observation_space.low, self.observation_space.high)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        world_seed = int(self.np_random.integers(2**63 - 1))
        self._obs = self._world.reset(self.scenario, seed=world_seed)
        self._other.reset()
        return self._vector(), {"events": []}

    def step(self, action):
        other = self._other.act(self._obs[self.other_role], self.np_random)
        result = self._world.step({self.role: int(action), self.other_role: int(other)})
        self._obs = result.observations
        truncated = "timeout" in result.events
        terminated = result.done and not truncated
        info = {
            "events": list(result.events),
            "passed": self._world.passed,
            "scored": self._world.scored,
        }
        return self._vector(), float(result.rewards[self.role]), terminated, truncated, info

    def render(self):
        if self.render_mode == "rgb_array":
            return self._world.render_top_view(scale=60.0)
        return None


_ENVS = {
    "vslearn/Pass-v0": {"role": "passer", "scenario": "pass", "other": "stationary"},
    "vslearn/Shoot-v0": {"role": "shooter", "scenario": "shoot", "other": "stationary"},
    "vslearn/PassShoot-v0": {"role": "shooter", "scenario": "pass_shoot", "other": "scripted"},
}


def register_envs() -> None:
    for env_id, kwargs in _ENVS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="vslearn.world.gym_env:SoccerEnv", kwargs=kwargs)


register_envs()
