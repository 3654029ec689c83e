"""Run-time CVA state estimation from one "vslearn.cva/1" model file, with numpy alone.

The model-file contract gives, with the scaled past p(t) = [u~(t-1); ...; u~(t-l); y~(t-1); ...;
y~(t-l)], the state mu(t) = state_projection . (p(t) - past_mean).

The learner decides at step t *after* seeing y(t) and *before* choosing u(t). Its state is
therefore the one-step-ahead CVA state with everything known at decision time:

    s(t) = state_projection . (p(t+1) - past_mean)  with  u~(t) := 0,

i.e. mu(t+1) minus the (not yet chosen) action's own term. It uses the newest image, so a
rolling ball is seen where it is now, not 0.1 s ago; the action's effect is what Q learns.
:meth:`StateEstimator.mu` gives the contract's mu(t) itself.

"Target lost": the state is ``None`` when the target is not in the current frame (not
visible, or a feature not finite); the discretiser maps it to the target's "lost" codes
(with the side it was last seen on, below). With ``fill=True`` (the default) a target that
has just (re)appeared has a state at once: the lag slots older than the current run of
visible frames (a gap, or before the episode start) hold the oldest frame of the run
(zero-order hold backwards), and inputs before the episode start are the data mean
(u~ = 0). With ``fill=False`` the state is defined only after l consecutive visible frames
(strict: no made-up history), which with l = 4 leaves the passer's ball "lost" in most
steps of random play.

Occlusion carry-over (``carry=K``, ``train --carry``): when the target leaves the frame, the
state is carried by the model itself for at most K steps before it is lost,

    s(t) = A (s(t-1) + P_u0 u~(t-1))

i.e. mu(t) = s(t-1) plus the term of the command then carried out (P_u0 the projection's
columns of u~ at lag 0), then one step of the state equation with u~(t) = 0, as s(t) itself
omits the action about to be chosen. A ball that rolls out of a corner of the image keeps a
state that moves on for K frames, instead of dropping to a lost code at once. K = 0 (the
paper) loses it at the first missing frame.

Each estimator also remembers on which side of the image column the target was last seen
(0 not yet this episode, 1 cx below its data mean, 2 above); :func:`observe` puts it in the
states dict beside the state, under ``side_key(key)``, for the discretiser's lost codes.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from operator import attrgetter
from pathlib import Path

import numpy as np

from vslearn.actions import ROBOT_ACTIONS, ActionSet
from vslearn.errors import BadInput
from vslearn.feature_rows import TARGET_KEYS, features_to_row
from vslearn.rl.discretise import side_key
from vslearn.sysid import model_file
from vslearn.sysid.cva import CVA

UNSEEN, LOW, HIGH = 0, 1, 2
#: the longest occlusion carry-over (steps; at the soccer robots' 10 Hz, 10 s)
MAX_CARRY = 100
_STALE = object()  # StateEstimator._state before it is computed


#: the view's names of the CVA's fitted attributes (the model file's field names)
_FIELDS = {
    "l": "l",
    "n": "n_",
    "inputs": "inputs_",
    "outputs": "outputs_",
    "input_mean": "input_mean_",
    "input_scale": "input_scale_",
    "output_mean": "output_mean_",
    "output_scale": "output_scale_",
    "past_mean": "past_mean_",
    "state_projection": "state_projection_",
    "A": "A_",
    "B": "B_",
    "C": "C_",
    "D": "D_",
    "path": "path_",
    "raw": "raw_",
}


def _field(name: str) -> property:
    return property(attrgetter(f"cva.{_FIELDS[name]}"), doc=f"``cva.{_FIELDS[name]}``")


@dataclass(frozen=True, init=False, eq=False)
class CvaModel:
    """A read-only view of one model file's :class:`~vslearn.sysid.cva.CVA` under the
    contract's names (scaled units): nothing is copied out of it.

    ``CvaModel(cva, A=..., path=...)`` (and so :func:`dataclasses.replace`) views a copy of
    ``cva`` with those fields changed, the CVA itself is never changed.
    """

    cva: CVA

    def __init__(self, cva: CVA, **changes):
        if changes:
            cva = copy.copy(cva)
            for name, value in changes.items():
                if name in ("observer", "target"):
                    cva.info_ = {**cva.info_, name: value}
                elif name in _FIELDS:
                    setattr(cva, _FIELDS[name], value)
                else:
                    raise TypeError(f"CvaModel has no field {name!r}")
            if "n" in changes:
                cva.n = cva.n_
        object.__setattr__(self, "cva", cva)

    l = _field("l")  # noqa: E741 - the paper's name
    n = _field("n")
    inputs = _field("inputs")
    outputs = _field("outputs")
    input_mean = _field("input_mean")
    input_scale = _field("input_scale")
    output_mean = _field("output_mean")
    output_scale = _field("output_scale")
    past_mean = _field("past_mean")
    state_projection = _field("state_projection")
    A = _field("A")
    B = _field("B")
    C = _field("C")
    D = _field("D")
    path = _field("path")
    raw = _field("raw")

    @property
    def observer(self) -> str:
        return str(self.cva.info_.get("observer"))

    @property
    def target(self) -> str:
        return str(self.cva.info_.get("target"))

    @property
    def key(self) -> str:
        return f"{self.observer}/{self.target}"

    @property
    def m(self) -> int:
        return len(self.inputs)

    @property
    def q(self) -> int:
        return len(self.outputs)


def load_model(path: str | Path) -> CvaModel:
    """One model file as the run-time estimator reads it: the view of
    :func:`vslearn.sysid.model_file.load_model` (which checks the format, the fields, every
    shape, finite values and positive scales)."""
    return CvaModel(model_file.load_model(path))


def load_models(folder: str | Path) -> dict[str, CvaModel]:
    """Every model file in a folder, keyed "observer/target"."""
    folder = Path(folder)
    if not folder.is_dir():
        raise BadInput(folder, "no such folder (expected the model folder written by identify)")
    models: dict[str, CvaModel] = {}
    for path in model_file.model_paths(folder):
        model = load_model(path)
        if model.key in models:
            raise BadInput(
                path, f"a second model for {model.key} (first: {models[model.key].path})"
            )
        models[model.key] = model
    if not models:
        raise BadInput(folder, "no vslearn.cva/1 model files in this folder")
    return models


class StateEstimator:
    """Ring buffers of the last l scaled inputs and outputs of one (observer, target)."""

    def __init__(
        self,
        model: CvaModel,
        fill: bool = True,
        actions: ActionSet = ROBOT_ACTIONS,
        carry: int = 0,
    ):
        self.model = model
        self.fill = bool(fill)
        self.carry = int(carry)
        self.actions = actions
        lag, m, q = model.l, model.m, model.q
        P = model.state_projection
        self._Pu = P[:, : lag * m].reshape(model.n, lag, m)  # block j multiplies u~(t-1-j)
        self._Py = P[:, lag * m :].reshape(model.n, lag, q)  # block j multiplies y~(t-1-j)
        self._offset = P @ model.past_mean
        self._column = column_output(model)
        self._side_at = None if self._column is None else model.output_mean[self._column]
        check_command_inputs(model, actions)
        # the per-step path reads these plain attributes, not the model's properties
        self._lag = lag
        self._Pu1 = self._Pu[:, 1:]  # u blocks 1..l-1 of p(t+1)
        self._output_mean, self._output_scale = model.output_mean, model.output_scale
        self._Pu0, self._A = P[:, :m], model.A
        self._scaled: dict[tuple, np.ndarray] = {}  # u~ per command tuple (scale_input)
        self.reset()

    def reset(self) -> None:
        lag = self.model.l
        self._u = np.zeros((lag, self.model.m))  # row j: u~(t-1-j)
        self._u_head = self._u[:-1]  # u~(t-1)..u~(t-l+1)
        self._y = np.zeros((lag + 1, self.model.q))  # row j: y~(t-j)
        self._ok = np.zeros(lag + 1, dtype=bool)  # row j present
        self._run = 0  # frames 0..run-1 present (the current run of visible frames)
        self._steps = 0
        self._state = _STALE  # s(t), computed on the first state() after an update
        self._last = None  # s(t-1), seen or carried (occlusion carry-over)
        self._age = 0  # steps the state has been carried since the target was last seen
        self.side = UNSEEN  # where in the image column the target was last seen

    def scale_input(self, command) -> np.ndarray:
        """u~ of the robot's command (its action set's command vector, for the soccer robots
        (v, phi)): the model's inputs from it, scaled. A soccer robot's command is one of
        seven tuples, so its u~ is worked out once per command (read-only: callers copy)."""
        if type(command) is tuple:
            scaled = self._scaled.get(command)
            if scaled is None:
                scaled = self._scaled[command] = self._scale(command)
                scaled.flags.writeable = False
            return scaled
        return self._scale(command)

    def _scale(self, command) -> np.ndarray:
        u = self.actions.model_inputs(command, self.model.inputs)
        u = (u - self.model.input_mean) / self.model.input_scale
        return np.where(np.isfinite(u), u, 0.0)  # an unknown (NaN) command: the data mean

    def update(self, u_prev, y) -> np.ndarray | None:
        """Push the command u(t-1) (ignored at the first step; None: the data mean) and y(t)
        (None/NaN = missing); return s(t)."""
        self._push_input(u_prev)
        y_arr = None if y is None else np.asarray(y, dtype=np.float64)
        present = y_arr is not None and bool(np.isfinite(y_arr).all())
        return self._push(y_arr, present)

    def _push_input(self, u_prev) -> None:
        """The u(t-1) part of :meth:`update`."""
        # the buffers shift in place by one row (row j -> j + 1); row 0 is then written
        if self._steps > 0:
            u = self._u
            u[1:] = u[:-1]
            u[0] = 0.0 if u_prev is None else self.scale_input(u_prev)
        self._steps += 1

    def _push(self, y_arr: np.ndarray | None, present: bool) -> np.ndarray | None:
        """The y(t) part of :meth:`update` (``present``: y_arr is a finite float64 vector)."""
        ys, ok = self._y, self._ok
        ys[1:] = ys[:-1]
        ok[1:] = ok[:-1]
        ok[0] = present
        if present:
            ys[0] = (y_arr - self._output_mean) / self._output_scale
            self._run += 1
            if self._column is not None:
                self.side = LOW if y_arr[self._column] < self._side_at else HIGH
        else:
            ys[0] = 0.0
            self._run = 0
        self._state = _STALE
        return self.state()

    @property
    def lost(self) -> bool:
        if self.fill:
            return not self._run
        return self._run < self._lag

    @property
    def in_view(self) -> bool:
        """Whether the target is in the current frame (``output()`` is not None), without
        computing the outputs: the learners ask it every step."""
        return bool(self._run)

    def output(self) -> np.ndarray | None:
        """y(t), the newest outputs in their own units; None when not in the frame."""
        if not self._run:
            return None
        return self._output_mean + self._output_scale * self._y[0]

    def state(self) -> np.ndarray | None:
        """s(t): the decision state (module docstring); None when the target is lost.

        Computed once per update (the same array until the next update or reset)."""
        s = self._state
        if s is _STALE:
            s = self._state = self._compute_state()
        return s

    def _compute_state(self) -> np.ndarray | None:
        if self.lost:
            s = self._carried()
        else:
            s = self._seen_state()
            self._age = 0
        self._last = s
        return s

    def _carried(self) -> np.ndarray | None:
        """s(t) carried by the model from s(t-1) (module docstring), or None: no carry, no
        state to carry, or carried ``carry`` steps already."""
        last = self._last
        if last is None or self._age >= self.carry:
            return None
        self._age += 1
        return self._A @ (last + self._Pu0 @ self._u[0])

    def _seen_state(self) -> np.ndarray:
        lag = self._lag
        y = self._y[:lag]
        run = self._run  # frames 0..run-1 are the visible run
        if self.fill and run < lag:
            y = y.copy()
            y[run:] = y[run - 1]
        s = np.einsum("nlq,lq->n", self._Py, y) - self._offset
        if lag > 1:  # p(t+1) with u~(t) = 0: u blocks 1..l-1 hold u~(t-1)..u~(t-l+1)
            s = s + np.einsum("nlm,lm->n", self._Pu1, self._u_head)
        return s

    def predict_next(self, command) -> np.ndarray | None:
        """y^(t+1) for the command u(t) about to be carried out: C mu(t+1) with mu(t+1) = s(t)
        plus the term of u~(t), in output units (None: the target is lost). One step of the
        Dyna-style rollouts (``--env model``)."""
        s = self.state()
        if s is None:
            return None
        m = self.model
        mu_next = s + m.state_projection[:, : m.m] @ self.scale_input(command)
        return m.output_mean + m.output_scale * (m.C @ mu_next)

    def mu(self) -> np.ndarray | None:
        """The contract's mu(t) from u(t-1..t-l) and y(t-1..t-l); None until those are present."""
        if self._steps <= self.model.l or not bool(np.all(self._ok[1:])):
            return None
        return (
            np.einsum("nlm,lm->n", self._Pu, self._u)
            + np.einsum("nlq,lq->n", self._Py, self._y[1:])
            - self._offset
        )

    def predict_output(self, u_now=None) -> np.ndarray | None:
        """y^(t) = output_mean + output_scale * (C mu(t) + D u~(t)) for the command u(t)
        (default: the data mean)."""
        mu = self.mu()
        if mu is None:
            return None
        u_s = np.zeros(self.model.m) if u_now is None else self.scale_input(u_now)
        return self.model.output_mean + self.model.output_scale * (
            self.model.C @ mu + self.model.D @ u_s
        )


def check_command_inputs(model: CvaModel, actions: ActionSet = ROBOT_ACTIONS) -> None:
    """A robot's model must take inputs that follow from its command (bad input otherwise)."""
    try:
        actions.model_inputs(np.zeros(len(actions.columns)), model.inputs)
    except KeyError as e:
        if actions.robot:
            why = "the robot's command (u_v, u_phi): a generic-mode model cannot drive a robot"
        else:
            why = f"the logged commands ({', '.join(actions.columns)})"
        raise BadInput(
            model.path or model.key, f"model input {e.args[0]!r} does not follow from {why}"
        ) from None


def column_component(model: CvaModel, dims: int) -> int | None:
    """Which of the first ``dims`` state components carries the target's image column: the
    one with the largest |C[cx, j]|. CVA states have unit variance, so that is the share of
    the scaled cx it explains. None: the model has no cx output."""
    column = column_output(model)
    dims = min(int(dims), model.n)
    if column is None or dims < 1:
        return None
    return int(np.argmax(np.abs(model.C[column, :dims])))


def column_output(model: CvaModel) -> int | None:
    """Index of the model output that is the target's image column (``*_cx``), if any."""
    return next((i for i, c in enumerate(model.outputs) if c.endswith("_cx")), None)


def current_states(estimators: dict[str, StateEstimator]) -> dict:
    """The states dict of a set of estimators: key -> s(t) or None, side_key(key) -> side."""
    out: dict = {}
    for k, est in estimators.items():
        out[k] = est.state()
        out[side_key(k)] = est.side
    return out


def observe(estimators: dict[str, StateEstimator], u_prev, observation) -> dict:
    """Feed every estimator u(t-1) and its outputs from ``observation``; the states dict."""
    out: dict = {}
    for k, est in estimators.items():
        y = observation_outputs(est.model, observation)  # None or finite float64
        est._push_input(u_prev)
        out[k] = est._push(y, y is not None)
        out[side_key(k)] = est.side
    return out


def batch_sides(
    model: CvaModel, Y: np.ndarray, episode: np.ndarray, step: np.ndarray
) -> np.ndarray:
    """(N,) last-seen sides of every row, as :class:`StateEstimator` fed the rows one by one.

    Rows sorted by episode then step; an episode start or a gap in the steps starts afresh
    (UNSEEN), as an estimator that is reset there.
    """
    col = column_output(model)
    N = len(Y)
    if col is None or N == 0:
        return np.zeros(N, dtype=np.int64)
    Y = np.asarray(Y, dtype=np.float64)
    present = np.all(np.isfinite(Y), axis=1)
    rows = np.arange(N)
    new_run = np.ones(N, dtype=bool)
    new_run[1:] = (episode[1:] != episode[:-1]) | (step[1:] != step[:-1] + 1)
    run = np.cumsum(new_run)
    last = np.maximum.accumulate(np.where(present, rows, -1))
    src = np.maximum(last, 0)
    seen = (last >= 0) & (run[src] == run)
    # LOW when the image column is below its data mean, as in StateEstimator.update
    side = np.where(np.where(present[src], Y[src, col], 0.0) < model.output_mean[col], LOW, HIGH)
    return np.where(seen, side, UNSEEN).astype(np.int64)


def observation_outputs(model: CvaModel, observation) -> np.ndarray | None:
    """The model's output vector from an observation (features JSON dict, Observation or row)."""
    features = getattr(observation, "features", observation)
    outputs = model.outputs
    if not any(k in features for k in outputs):  # the JSON form: read the columns' entries
        plan = _json_plan(tuple(outputs))
        if plan is not None:
            values = []
            for target, key in plan:
                entry = features.get(target) or {}
                value = entry.get(key) if entry.get("visible", False) else None
                if value is None:
                    return None  # NaN in the row form: not finite
                values.append(float(value))
            y = np.array(values, dtype=np.float64)
            return y if np.isfinite(y).all() else None
        features = features_to_row(features)
    try:
        y = np.array([float(features[c]) for c in outputs], dtype=np.float64)
    except KeyError as exc:
        raise BadInput(model.path, f"model output {exc} is not a feature column") from None
    return y if np.all(np.isfinite(y)) else None


_JSON_PLANS: dict[tuple[str, ...], tuple[tuple[str, str], ...] | None] = {}


def _json_plan(outputs: tuple[str, ...]) -> tuple[tuple[str, str], ...] | None:
    """(target, JSON key) of each output column (what :func:`features_to_row` reads for it);
    None when some output is not such a column (``*_visible``, or not a feature at all)."""
    if outputs not in _JSON_PLANS:
        columns = {f"{t}_{k}": (t, k) for t, keys in TARGET_KEYS.items() for k in keys}
        plan = tuple(columns.get(c) for c in outputs)
        _JSON_PLANS[outputs] = None if None in plan else plan
    return _JSON_PLANS[outputs]


def batch_states(
    model: CvaModel,
    U: np.ndarray,
    Y: np.ndarray,
    episode: np.ndarray,
    step: np.ndarray,
    fill: bool = True,
    actions: ActionSet = ROBOT_ACTIONS,
    carry: int = 0,
) -> np.ndarray:
    """Decision states s(t) of every row of a table at once; NaN rows where the target is lost
    (after ``carry`` rows of occlusion carry-over, as :class:`StateEstimator` does).

    ``U`` holds the rows' commands (the action set's command vectors, for the soccer robots
    (u_v, u_phi)); the model's inputs are computed from them.
    Rows must be sorted by episode then step; a lag is usable only if the row j back is in the
    same episode with step exactly j less (gaps and episode starts break the window). Matches
    :class:`StateEstimator` fed the same rows one by one.
    """
    N = len(Y)
    lag = model.l
    Us = (actions.model_inputs(U, model.inputs) - model.input_mean) / model.input_scale
    Us = np.where(np.isfinite(Us), Us, 0.0)  # an unknown (NaN) command: the data mean
    Ys = (np.asarray(Y, dtype=np.float64) - model.output_mean) / model.output_scale
    present = np.all(np.isfinite(Ys), axis=1)
    Ys = np.where(present[:, None], Ys, 0.0)
    P = model.state_projection
    Pu = P[:, : lag * model.m].reshape(model.n, lag, model.m)
    Py = P[:, lag * model.m :].reshape(model.n, lag, model.q)
    out = np.tile(-(P @ model.past_mean), (N, 1))
    rows = np.arange(N)
    chain = present.copy()  # frames t..t-j all present and contiguous
    src = rows.copy()  # the row whose y fills lag j (hold backwards past a gap)
    strict_ok = present.copy()
    for j in range(lag):
        back = rows - j
        inside = back >= 0
        b = np.where(inside, back, 0)
        same = inside & (episode[b] == episode) & (step[b] == step - j)
        chain = chain & same & present[b]
        strict_ok &= chain
        src = np.where(chain, b, src)
        out += Ys[src if fill else b] @ Py[:, j].T
        if j >= 1:  # u~(t-j) sits in block j of p(t+1); 0 (the mean) before the episode
            out += np.where(same[:, None], Us[b], 0.0) @ Pu[:, j].T
    out[~(present if fill else strict_ok)] = np.nan
    if carry > 0:
        _carry_over(out, Us, episode, step, model, int(carry))
    return out


def _carry_over(out, Us, episode, step, model: CvaModel, carry: int) -> None:
    """Fill the first ``carry`` lost rows after a state in place: each from the row before,
    s(t) = A (s(t-1) + P_u0 u~(t-1)), one depth of carry per pass (vectorised over rows)."""
    follows = np.zeros(len(out), dtype=bool)  # row t-1 is the same episode's previous step
    follows[1:] = (episode[1:] == episode[:-1]) & (step[1:] == step[:-1] + 1)
    Pu0 = model.state_projection[:, : model.m]
    frontier = np.isfinite(out).all(axis=1)  # rows with a state at the last depth
    for _ in range(carry):
        lost = ~np.isfinite(out).all(axis=1)
        take = np.zeros(len(out), dtype=bool)
        take[1:] = lost[1:] & follows[1:] & frontier[:-1]
        rows = np.flatnonzero(take)
        if not len(rows):
            return
        out[rows] = (out[rows - 1] + Us[rows - 1] @ Pu0.T) @ model.A.T
        frontier = take
