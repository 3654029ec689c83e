"""Start configurations of the three scenarios, drawn from the world's random generator.

- ``pass``: the ball lies just in front of the passer in the back half; the shooter stands
  in front of the goal, turned between the goal and the ball. The passer has to pass.
- ``shoot``: the ball rolls toward the shooter (as if just passed) from the back half, with
  a speed that brings it to the shooter under the profile's rolling friction; the passer
  stands behind the ball's start, facing along its path (as if it had kicked).
- ``pass_shoot``: the ``pass`` start, with the time for the whole play.
"""

from __future__ import annotations

import math

import numpy as np

from vslearn.world.profiles import WorldProfile

SCENARIOS = ("pass", "shoot", "pass_shoot")


def _angle(dx: float, dy: float) -> float:
    return math.atan2(dy, dx)


def _bisector(a: float, b: float) -> float:
    return math.atan2(math.sin(a) + math.sin(b), math.cos(a) + math.cos(b))


def start_configuration(profile: WorldProfile, scenario: str, rng: np.random.Generator) -> dict:
    """{"shooter": (x, y, theta), "passer": (x, y, theta), "ball": (x, y, vx, vy)}."""
    if scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r} (choose from {', '.join(SCENARIOS)})")
    f = profile.field
    hl, hw = f.length / 2, f.width / 2
    goal = (hl, 0.0)
    for _ in range(1000):
        if scenario == "shoot":
            cfg = _shoot(profile, rng, hl, hw, goal)
        else:
            cfg = _pass(rng, hl, hw, goal)
        if _valid(cfg, hl, hw):
            return cfg
    raise RuntimeError("could not draw a valid start configuration")  # pragma: no cover


def _pass(rng, hl, hw, goal) -> dict:
    sx, sy = rng.uniform(0.2 * hl, 0.65 * hl), rng.uniform(-0.6 * hw, 0.6 * hw)
    px, py = rng.uniform(-0.7 * hl, -0.15 * hl), rng.uniform(-0.73 * hw, 0.73 * hw)
    ptheta = _angle(sx - px, sy - py) + rng.uniform(-0.5, 0.5)
    dist, off = rng.uniform(0.3, 0.5), rng.uniform(-0.4, 0.4)
    bx, by = px + dist * math.cos(ptheta + off), py + dist * math.sin(ptheta + off)
    stheta = _bisector(_angle(goal[0] - sx, goal[1] - sy), _angle(bx - sx, by - sy)) + rng.uniform(
        -0.3, 0.3
    )
    return {"shooter": (sx, sy, stheta), "passer": (px, py, ptheta), "ball": (bx, by, 0.0, 0.0)}


def _shoot(profile, rng, hl, hw, goal) -> dict:
    sx, sy = rng.uniform(0.1 * hl, 0.6 * hl), rng.uniform(-0.66 * hw, 0.66 * hw)
    psi = math.pi + rng.uniform(-1.0, 1.0)
    dist = rng.uniform(1.0, 1.6)
    bx, by = sx + dist * math.cos(psi), sy + dist * math.sin(psi)
    aim_x, aim_y = sx + rng.uniform(-0.15, 0.15), sy + rng.uniform(-0.15, 0.15)
    heading = _angle(aim_x - bx, aim_y - by)
    reach = math.hypot(aim_x - bx, aim_y - by)
    speed = math.sqrt(2 * max(profile.ball.rolling_friction, 0.05) * reach) * rng.uniform(1.0, 1.3)
    vx, vy = speed * math.cos(heading), speed * math.sin(heading)
    px, py = bx - 0.35 * math.cos(heading), by - 0.35 * math.sin(heading)
    stheta = _bisector(_angle(goal[0] - sx, goal[1] - sy), _angle(bx - sx, by - sy)) + rng.uniform(
        -0.3, 0.3
    )
    return {"shooter": (sx, sy, stheta), "passer": (px, py, heading), "ball": (bx, by, vx, vy)}


def _valid(cfg: dict, hl: float, hw: float) -> bool:
    (sx, sy, _), (px, py, _), (bx, by, _, _) = cfg["shooter"], cfg["passer"], cfg["ball"]
    inside = all(abs(x) < hl - 0.3 and abs(y) < hw - 0.3 for x, y in ((sx, sy), (px, py)))
    ball_in = abs(bx) < hl - 0.15 and abs(by) < hw - 0.15
    apart = math.hypot(sx - px, sy - py) > 0.6
    clear = math.hypot(bx - px, by - py) > 0.28 and math.hypot(bx - sx, by - sy) > 0.8
    return inside and ball_in and apart and clear
