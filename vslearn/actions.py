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
