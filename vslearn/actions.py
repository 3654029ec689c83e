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
#: How each model input follows from the command (v, phi).
_FROM_COMMAND = {
    "u_v": lambda c: c[:, 0],
    "u_phi": lambda c: c[:, 1],
    # The robot steers its wheels: it turns at 2 v tan(delta) / wheelbase, and tan is odd, so
    # for phi in {-1, 0, 1} the yaw rate is proportional to v * phi. A model linear in (v, phi)
    # cannot express that forward-left and backward-left turn opposite ways.
    "u_turn": lambda c: c[:, 0] * c[:, 1],
}
#: Every model input that follows from the command.
COMMAND_INPUTS = tuple(_FROM_COMMAND)


def command_inputs(commands, names=MODEL_INPUTS) -> np.ndarray:
    """The model inputs ``names`` from commands (N, 2) or (2,) of (u_v, u_phi), as floats.

    Raises KeyError naming an input that does not follow from the command (a model of the
    generic mode, not of a robot)."""
    c = np.asarray(commands, dtype=np.float64)
    if tuple(names) == COMMAND_COLUMNS:  # the command itself: every step of every estimator
        return c
    rows = np.atleast_2d(c)
    cols = []
    for name in names:
        if name not in _FROM_COMMAND:
            raise KeyError(name)
        cols.append(_FROM_COMMAND[name](rows))
    out = np.stack(cols, axis=1) if cols else np.zeros((len(rows), 0))
    return out[0] if c.ndim == 1 else out
