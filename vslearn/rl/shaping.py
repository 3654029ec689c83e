"""Potential-based reward shaping from the robot's own image features.

The task rewards are sparse (+1 at the pass or the goal), and on the coarse, aliased states
of tabular Q most decisions far from the success see nearly equal Q values for every
action. Shaping adds F = gamma**k Phi(o') - Phi(o) to the reward of a held transition of k
steps (Ng, Harada and Russell 1999: on an MDP this leaves the optimal policy unchanged; the
terminal potential is 0), with a potential Phi from the current camera frame only, so the
robot still learns from what it sees:

    Phi(o) = weight * aligned(a, b) * (1 + near(a)) / 2

- ``aligned(a, b)``: a and b (the ball and the goal for ``shoot``; the ball and the shooter
  for ``pass``) are both in view and in the same image column, exp(-((cx_a - cx_b) / s)**2)
  with s the model's scale of a's column; 0 otherwise. Ball and goal in one column means
  the robot stands behind the ball on its line to the goal.
- ``near(a)``: how large target a (the ball) is in the image, (1 + tanh(z_r)) / 2 with z_r
  its image radius standardised by the model's output scale: on the line, nearer is better.

The product matters: a sum of the two terms would also pay for coming near a ball that is
off the line, and a robot that drives at such a ball pushes it wide.

A module without a shaping pair (``avoid``) is not shaped (docs/learning.md: the figures).
"""

from __future__ import annotations

import math

import numpy as np

from vslearn.errors import BadInput
from vslearn.rl.estimator import CvaModel

#: module -> (the target to come near, the target to line it up with)
SHAPING_TARGETS: dict[str, tuple[str, str]] = {
    "pass": ("ball", "shooter"),
    "shoot": ("ball", "goal"),
}


def _column(model: CvaModel, *suffixes: str) -> int:
    """The first output ending in one of ``suffixes`` (tried in order)."""
    for suffix in suffixes:
        for i, c in enumerate(model.outputs):
            if c.endswith(suffix):
                return i
    wanted = " or ".join(f"*{s}" for s in suffixes)
    raise BadInput(model.path, f"shaping needs a {wanted} output (or train with --shaping 0)")


class Potential:
    """Phi of one module over the outputs of its robot's models (keys "role/target")."""

    def __init__(self, role: str, module: str, models: dict[str, CvaModel], weight: float):
        near, align = SHAPING_TARGETS[module]
        self.weight = float(weight)
        self.near_key, self.align_key = f"{role}/{near}", f"{role}/{align}"
        a, b = models[self.near_key], models[self.align_key]
        self._r = _column(a, "_r", "_area")  # its size in the image: radius, else area
        self._r_mean, self._r_scale = float(a.output_mean[self._r]), float(a.output_scale[self._r])
        self._cx_a, self._cx_b = _column(a, "_cx"), _column(b, "_cx")
        self._cx_scale = float(a.output_scale[self._cx_a])

    def batch(self, outputs: dict[str, np.ndarray]) -> np.ndarray:
        """Phi per row of (N, q) model outputs (a row with a non-finite value: not in view)."""
        ya = np.atleast_2d(np.asarray(outputs[self.near_key], dtype=np.float64))
        yb = np.atleast_2d(np.asarray(outputs[self.align_key], dtype=np.float64))
        seen_a = np.all(np.isfinite(ya), axis=1)
        seen_b = np.all(np.isfinite(yb), axis=1)
        with np.errstate(invalid="ignore"):
            near = 0.5 * (1.0 + np.tanh((ya[:, self._r] - self._r_mean) / self._r_scale))
            gap = (ya[:, self._cx_a] - yb[:, self._cx_b]) / self._cx_scale
            aligned = np.exp(-(gap**2))
        near = np.where(seen_a, near, 0.0)
        aligned = np.where(seen_a & seen_b, aligned, 0.0)
        return self.weight * aligned * 0.5 * (1.0 + near)

    def __call__(self, outputs: dict[str, np.ndarray | None]) -> float:
        """Phi of one frame (outputs None: the target is not in view); ``batch`` in scalars,
        as the learner calls it every step."""
        ya, yb = outputs.get(self.near_key), outputs.get(self.align_key)
        if ya is None or yb is None or not (np.isfinite(ya).all() and np.isfinite(yb).all()):
            return 0.0
        near = 0.5 * (1.0 + math.tanh((float(ya[self._r]) - self._r_mean) / self._r_scale))
        gap = (float(ya[self._cx_a]) - float(yb[self._cx_b])) / self._cx_scale
        return self.weight * math.exp(-gap * gap) * 0.5 * (1.0 + near)


def module_potential(
    role: str, module: str, models: dict[str, CvaModel], weight: float
) -> Potential | None:
    """The shaping potential of a module, or None (no shaping pair, or weight 0)."""
    if weight <= 0 or module not in SHAPING_TARGETS:
        return None
    return Potential(role, module, models, weight)
