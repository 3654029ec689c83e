"""The 7 discrete actions of each robot, u = [v, phi] with v, phi in {-1, 0, 1} (paper section 6.1).

phi = +1 steers left, -1 right. The index order is the Q-table's action axis everywhere.
"""

from __future__ import annotations

import numpy as np

ACTION_NAMES = (
    "stop",
    "forward",
    "forward-left",
    "forward-right",
    "backward",
    "backward-left",
    "backward-right",
)
#: (v, phi) per action index.
ACTIONS = np.array([(0, 0), (1, 0), (1, 1), (1, -1), (-1, 0), (-1, 1), (-1, -1)], dtype=np.int8)
N_ACTIONS = len(ACTIONS)
_INDEX = {(int(v), int(p)): i for i, (v, p) in enumerate(ACTIONS)}


def action_index(v: int, phi: int) -> int:
    """Index of (v, phi); (0, ±1) is no action of the robot and maps to stop."""
    return _INDEX.get((int(v), int(phi)), 0 if int(v) == 0 else _INDEX[(int(v), 0)])


def action_command(index: int) -> tuple[int, int]:
    v, phi = ACTIONS[int(index)]
    return int(v), int(phi)


#: The command as logged (feature-table columns), and the default inputs of the
#: features-mode models (``vslearn identify --model-inputs``).
COMMAND_COLUMNS = ("u_v", "u_phi")
MODEL_INPUTS = ("u_v", "u_phi")
#: Every model input that follows from the command (v, phi). ``u_turn`` = v * phi: the robot
#: steers its wheels, so it turns at 2 v tan(delta) / wheelbase, and tan is odd, so for phi in
#: {-1, 0, 1} the yaw rate is proportional to v * phi. A model linear in (v, phi) cannot
#: express that forward-left and backward-left turn opposite ways.
COMMAND_INPUTS = ("u_v", "u_phi", "u_turn")
_POSITION = {name: i for i, name in enumerate(COMMAND_INPUTS)}


def command_inputs(commands, names=MODEL_INPUTS) -> np.ndarray:
    """The model inputs ``names`` from commands (N, 2) or (2,) of (u_v, u_phi), as floats.

    Raises KeyError naming an input that does not follow from the command (a model of the
    generic mode, not of a robot)."""
    c = np.asarray(commands, dtype=np.float64)
    names = tuple(names)
    if names == COMMAND_COLUMNS:  # the command itself (the estimators call this every step)
        return c
    for name in names:
        if name not in _POSITION:
            raise KeyError(name)
    positions = [_POSITION[name] for name in names]
    if c.ndim == 1:
        v, phi = float(c[0]), float(c[1])
        return np.array((v, phi, v * phi))[positions]
    v, phi = c[:, 0], c[:, 1]
    return np.stack([v, phi, v * phi], axis=1)[:, positions]
