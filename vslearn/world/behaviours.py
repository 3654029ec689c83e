"""Behaviours that drive a robot while collecting: ``act(observation, rng) -> action index``.

- ``random``: uniform random actions, each held for a geometric number of steps (mean
  1/(1-hold) = 3.3 steps at the default hold 0.7), so the logs excite the dynamics rather
  than jitter in place (the identification data of the paper's section 6).
- ``stationary``: always stop.
- ``chaser``: drive at the ball.
- ``kicker``: get behind the ball on the line to a target and push it there. The passer's
  target is the shooter; the shooter's is the goal, and the shooter waits until the ball
  comes within ``wait_distance``.
- ``scripted``: the kicker with the role's target (the baseline of train/evaluate).
- ``policy``: a learned policy folder, with semi-uniform exploration (``epsilon``); the RL
  side registers it (:class:`vslearn.rl.policy.PolicyBehaviour`, on importing that module):
  the world knows nothing of learning.

Scripted behaviours read ``observation.truth`` (the world state): they are baselines, not
learners. A learner's behaviour (``policy``) reads ``observation.features``; more can be
added with :func:`register_behaviour`.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

STOP, FORWARD, FORWARD_LEFT, FORWARD_RIGHT, BACKWARD, BACKWARD_LEFT, BACKWARD_RIGHT = range(7)


class Behaviour:
    """The interface: ``reset()`` at the start of each episode, ``act(observation, rng)``
    each step (``rng`` is the behaviour's own numpy Generator, for reproducibility)."""

    name = "behaviour"

    def __init__(self, role: str):
        self.role = role

    def reset(self) -> None:
        """Forget per-episode state."""

    def act(self, observation, rng: np.random.Generator) -> int:  # pragma: no cover - interface
        raise NotImplementedError

    def describe(self) -> dict:
        return {"name": self.name, "role": self.role}


class Stationary(Behaviour):
    name = "stationary"

    def act(self, observation, rng: np.random.Generator) -> int:
        return STOP


class RandomBehaviour(Behaviour):
    name = "random"

    def __init__(self, role: str, hold: float = 0.7):
        super().__init__(role)
        if not 0 <= hold < 1:
            raise ValueError("hold must be in [0, 1)")
        self.hold = hold
        self._last: int | None = None

    def reset(self) -> None:
        self._last = None

    def act(self, observation, rng: np.random.Generator) -> int:
        if self._last is None or rng.random() >= self.hold:
            self._last = int(rng.integers(7))
        return self._last

    def describe(self) -> dict:
        return {**super().describe(), "hold": self.hold}


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def steer_to(
    x: float, y: float, theta: float, tx: float, ty: float, tolerance: float = 0.12
) -> int:
    """The action that brings a car-like robot toward (tx, ty): forward when the target is
    ahead, forward-left/right when aside, reverse-turning when it is behind."""
    a = _wrap(math.atan2(ty - y, tx - x) - theta)
    if abs(a) < tolerance:
        return FORWARD
    if abs(a) < 1.9:
        return FORWARD_LEFT if a > 0 else FORWARD_RIGHT
    # backing with the wheels turned right swings the nose left (and vice versa)
    return BACKWARD_RIGHT if a > 0 else BACKWARD_LEFT


def _predicted_ball(truth: dict, x: float, y: float, lead: float = 0.6) -> tuple[float, float]:
    b = truth["ball"]
    dist = math.hypot(b["x"] - x, b["y"] - y)
    t = min(lead, dist / 0.8)
    return b["x"] + b["vx"] * t, b["y"] + b["vy"] * t


class Chaser(Behaviour):
    name = "chaser"

    def act(self, observation, rng: np.random.Generator) -> int:
        me = observation.truth[self.role]
        bx, by = _predicted_ball(observation.truth, me["x"], me["y"])
        return steer_to(me["x"], me["y"], me["theta"], bx, by)


class Kicker(Behaviour):
    """Get behind the ball on the line ball -> target, then push through it."""

    name = "kicker"

    def __init__(
        self,
        role: str,
        target: str | None = None,
        wait_distance: float | None = None,
        standoff: float = 0.32,
        heading_tol: float = 0.4,
        lateral_tol: float = 0.09,
    ):
        super().__init__(role)
        self.target = target or ("goal" if role == "shooter" else "shooter")
        if self.target not in ("goal", "shooter", "passer"):
            raise ValueError(f"kicker target must be goal, shooter or passer, not {self.target!r}")
        self.wait_distance = (
            wait_distance if wait_distance is not None else (1.5 if role == "shooter" else None)
        )
        self.standoff = standoff
        self.heading_tol = heading_tol
        self.round_back, self.round_side = 0.3, 0.5
        self.avoid = role == "shooter"  # the shooter keeps off the passer; the passer must reach it
        self.lateral_tol = lateral_tol

    def _target(self, truth: dict) -> tuple[float, float]:
        if self.target == "goal":
            g = truth["goal"]
            return g["x"] + 0.1, g["y"]
        other = truth[self.target]
        return other["x"], other["y"]

    def act(self, observation, rng: np.random.Generator) -> int:
        action = self._act(observation.truth)
        # never drive into the other robot (a collision costs both -0.3)
        me = observation.truth[self.role]
        other = observation.truth["passer" if self.role == "shooter" else "shooter"]
        dx, dy = other["x"] - me["x"], other["y"] - me["y"]
        ahead = _wrap(math.atan2(dy, dx) - me["theta"])
        if self.avoid and math.hypot(dx, dy) < 0.6:
            if action in (FORWARD, FORWARD_LEFT, FORWARD_RIGHT) and abs(ahead) < 1.0:
                return STOP
            if action in (BACKWARD, BACKWARD_LEFT, BACKWARD_RIGHT) and abs(ahead) > math.pi - 1.0:
                return STOP
        return action

    def _act(self, truth: dict) -> int:
        me = truth[self.role]
        x, y, th = me["x"], me["y"], me["theta"]
        b = truth["ball"]
        ball_dist = math.hypot(b["x"] - x, b["y"] - y)
        if self.wait_distance is not None and ball_dist > self.wait_distance:
            return STOP
        if self.role == "passer" and self.target == "shooter":
            s = truth["shooter"]
            sx, sy = s["x"] - b["x"], s["y"] - b["y"]
            to_shooter = math.hypot(sx, sy)
            speed = math.hypot(b["vx"], b["vy"])
            heading_ok = speed > 0.15 and (b["vx"] * sx + b["vy"] * sy) > 0.9 * speed * to_shooter
            if to_shooter < 0.8 or heading_ok:
                return STOP  # passed, or a pass on its way: keep out of the shooter's way
        bx, by = _predicted_ball(truth, x, y)
        tx, ty = self._target(truth)
        dx, dy = tx - bx, ty - by
        norm = math.hypot(dx, dy) or 1.0
        dx, dy = dx / norm, dy / norm
        rx, ry = x - bx, y - by
        along, lateral = rx * dx + ry * dy, -rx * dy + ry * dx
        heading_err = _wrap(th - math.atan2(dy, dx))
        if along < -0.1 and abs(lateral) < self.lateral_tol and abs(heading_err) < self.heading_tol:
            return steer_to(x, y, th, bx + 0.3 * dx, by + 0.3 * dy, tolerance=0.06)
        if along > -0.15:  # beside or in front of the ball: go round it, never through it
            to_ball = _wrap(math.atan2(by - y, bx - x) - th)
            if ball_dist < 0.4 and abs(to_ball) < 0.8:
                return BACKWARD  # the ball is in the way: back off first
            side = 1.0 if lateral >= 0 else -1.0
            wx = bx - self.round_back * dx - side * self.round_side * dy
            wy = by - self.round_back * dy + side * self.round_side * dx
            return steer_to(x, y, th, wx, wy)
        return steer_to(x, y, th, bx - self.standoff * dx, by - self.standoff * dy)

    def describe(self) -> dict:
        return {**super().describe(), "target": self.target, "wait_distance": self.wait_distance}


BehaviourFactory = Callable[..., Behaviour]
BEHAVIOURS: dict[str, BehaviourFactory] = {
    "random": RandomBehaviour,
    "stationary": Stationary,
    "chaser": Chaser,
    "kicker": Kicker,
    "scripted": Kicker,
}


def register_behaviour(name: str, factory: BehaviourFactory) -> None:
    """Add a behaviour (e.g. ``policy``): ``factory(role, **options) -> Behaviour``."""
    BEHAVIOURS[name] = factory


def make_behaviour(name: str, role: str, **options) -> Behaviour:
    from vslearn.errors import VslearnError

    if name not in BEHAVIOURS:
        raise VslearnError(f"unknown behaviour {name!r} (choose from {', '.join(BEHAVIOURS)})")
    behaviour = BEHAVIOURS[name](role, **options)
    behaviour.name = name
    return behaviour
