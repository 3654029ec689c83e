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


class ActionSet:
    """The discrete actions a learner chooses among: one abstraction for the soccer robots'
    7 (v, phi) actions and for the actions of any robot, made from its logged commands.

    ``names`` (one per action, the Q table's action axis in this order), ``vectors`` (K x m:
    each action's command, in the units of the command columns ``columns``), ``kind``
    ("robot": the soccer robots' (u_v, u_phi); "kmeans": the k-means centres of a table's
    logged commands). :meth:`index_of` maps a command to its action (the nearest centre, in
    the commands' standardised units ``scale``); :meth:`model_inputs` gives a model's inputs
    at commands.
    """

    def __init__(
        self,
        names,
        vectors,
        columns,
        kind: str = "kmeans",
        scale=None,
        source: dict | None = None,
    ):
        self.names = tuple(str(n) for n in names)
        self.vectors = np.asarray(vectors, dtype=np.float64).reshape(len(self.names), -1)
        self.columns = tuple(str(c) for c in columns)
        self.kind = str(kind)
        if self.vectors.shape[1] != len(self.columns):
            raise ValueError(
                f"actions of {self.vectors.shape[1]} components for {len(self.columns)} columns"
            )
        self.scale = (
            np.ones(len(self.columns))
            if scale is None
            else np.asarray(scale, dtype=np.float64).reshape(len(self.columns))
        )
        self.source = dict(source or {})

    def __len__(self) -> int:
        return len(self.names)

    @property
    def robot(self) -> bool:
        """The soccer robots' own 7 actions (their commands (u_v, u_phi))."""
        return self.kind == "robot"

    def command(self, index: int) -> np.ndarray:
        """The command vector of action ``index`` (in the units of ``columns``)."""
        return self.vectors[int(index)].copy()

    def index_of(self, command) -> int:
        """The action of one command vector: the robot's own mapping, or the nearest centre;
        -1 for a command with a missing (NaN) component."""
        return int(self.index_batch(np.asarray(command, dtype=np.float64)[None, :])[0])

    def index_batch(self, commands) -> np.ndarray:
        """(N,) actions of (N, m) commands (-1 where a component is NaN)."""
        c = np.asarray(commands, dtype=np.float64).reshape(-1, len(self.columns))
        ok = np.all(np.isfinite(c), axis=1)
        out = np.full(len(c), -1, dtype=np.int64)
        if self.robot:
            out[ok] = [action_index(int(v), int(p)) for v, p in c[ok]]
            return out
        if ok.any():
            d = ((c[ok, None, :] - self.vectors[None, :, :]) / self.scale) ** 2
            out[ok] = np.argmin(d.sum(axis=2), axis=1)
        return out

    def model_inputs(self, commands, names) -> np.ndarray:
        """The model inputs ``names`` at commands (N, m) or (m,). Raises KeyError naming an
        input that does not follow from the commands."""
        if self.robot:
            return command_inputs(commands, names)
        c = np.asarray(commands, dtype=np.float64)
        positions = []
        for name in names:
            if name not in self.columns:
                raise KeyError(name)
            positions.append(self.columns.index(name))
        return c[..., positions]

    def inputs(self, index: int, names) -> np.ndarray:
        """The model inputs ``names`` at action ``index``: its command's values."""
        return self.model_inputs(self.vectors[int(index)], names)

    def to_json(self) -> dict:
        return {
            "kind": self.kind,
            "columns": list(self.columns),
            "names": list(self.names),
            "vectors": self.vectors.tolist(),
            "scale": self.scale.tolist(),
            "source": self.source,
        }

    @classmethod
    def from_json(cls, data: dict) -> ActionSet:
        if data.get("kind") == "robot":
            return ROBOT_ACTIONS
        return cls(
            data["names"],
            data["vectors"],
            data["columns"],
            data.get("kind", "kmeans"),
            data.get("scale"),
            data.get("source"),
        )


#: the soccer robots' 7 actions as an :class:`ActionSet` (the default of their own tables)
ROBOT_ACTIONS = ActionSet(ACTION_NAMES, ACTIONS, COMMAND_COLUMNS, kind="robot")
#: the default count of actions made from a table's logged commands (``train --actions``)
DEFAULT_ACTIONS = 5


def kmeans_actions(
    commands, columns, k: int = DEFAULT_ACTIONS, seed: int = 0, iterations: int = 100
) -> ActionSet:
    """The actions of logged commands (N x m, NaN rows skipped): the centres of a k-means
    (k-means++ start from ``seed``, then Lloyd iterations until no row changes centre) on
    the commands standardised per column. Deterministic for the same rows and seed; the
    centres are ordered by their components, so the names a0, a1, ... do not depend on the
    start."""
    c = np.asarray(commands, dtype=np.float64).reshape(-1, len(columns))
    c = c[np.all(np.isfinite(c), axis=1)]
    k = int(k)
    if k < 1:
        raise ValueError(f"the number of actions must be >= 1, got {k}")
    distinct = np.unique(c, axis=0)
    if len(distinct) < k:
        raise ValueError(
            f"{len(distinct)} distinct logged command(s), fewer than the {k} actions asked for"
        )
    scale = c.std(axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    x = c / scale
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 7919]))
    centres = [x[int(rng.integers(len(x)))]]
    for _ in range(1, k):  # k-means++: the next centre far from the chosen ones
        d2 = np.min(((x[:, None, :] - np.array(centres)[None]) ** 2).sum(axis=2), axis=1)
        total = d2.sum()
        p = d2 / total if total > 0 else None
        centres.append(x[int(rng.choice(len(x), p=p))])
    centres = np.array(centres)
    label = None
    for _ in range(int(iterations)):
        new = np.argmin(((x[:, None, :] - centres[None]) ** 2).sum(axis=2), axis=1)
        if label is not None and np.array_equal(new, label):
            break
        label = new
        for j in range(k):
            if np.any(label == j):
                centres[j] = x[label == j].mean(axis=0)
    order = np.lexsort(centres.T[::-1])
    vectors = centres[order] * scale
    return ActionSet(
        [f"a{i}" for i in range(k)],
        vectors,
        columns,
        kind="kmeans",
        scale=scale,
        source={"method": "kmeans", "k": k, "seed": int(seed), "rows": int(len(c))},
    )
