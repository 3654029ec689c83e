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
visible, or a feature not finite); the discretiser maps it to the target's one extra "lost"
code. With ``fill=True`` (the default) a target that has just (re)appeared has a state at
once: the lag slots older than the current run of visible frames (a gap, or before the
episode start) hold the oldest frame of the run (zero-order hold backwards), and inputs
before the episode start are the data mean (u~ = 0). With ``fill=False`` the state is
defined only after l consecutive visible frames (strict: no made-up history). The default
is measured in docs/learning.md: with l = 4 the strict rule leaves the passer's ball
"lost" in most steps of random play.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vslearn.errors import BadInput
from vslearn.features import features_to_row
from vslearn.logs.artifacts import read_versioned_json


@dataclass(frozen=True)
class CvaModel:
    """The numeric content of one model file (scaled units, as in the contract)."""

    observer: str
    target: str
    inputs: list[str]
    outputs: list[str]
    l: int  # noqa: E741 - the paper's name
    n: int
    input_mean: np.ndarray
    input_scale: np.ndarray
    output_mean: np.ndarray
    output_scale: np.ndarray
    past_mean: np.ndarray
    state_projection: np.ndarray
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    path: str = ""
    raw: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def key(self) -> str:
        return f"{self.observer}/{self.target}"

    @property
    def m(self) -> int:
        return len(self.inputs)

    @property
    def q(self) -> int:
        return len(self.outputs)


def _array(data: dict, name: str, shape: tuple[int, ...], path: Path) -> np.ndarray:
    if name not in data:
        raise BadInput(path, f"model file has no {name!r}")
    try:
        arr = np.asarray(data[name], dtype=np.float64)
    except (TypeError, ValueError):
        raise BadInput(path, f"{name!r} is not numeric") from None
    if shape and arr.size == 0 and 0 in shape:
        arr = arr.reshape(shape)
    if arr.shape != shape:
        raise BadInput(path, f"{name!r} has shape {arr.shape}, expected {shape}")
    if not np.all(np.isfinite(arr)):
        raise BadInput(path, f"{name!r} has non-finite values")
    return arr


def load_model(path: str | Path) -> CvaModel:
    """Read and check one model file (shapes against l, n, inputs, outputs)."""
    path = Path(path)
    data = read_versioned_json(path, "vslearn.cva", (1,))
    try:
        inputs = [str(c) for c in data["inputs"]]
        outputs = [str(c) for c in data["outputs"]]
        lag, n = int(data["l"]), int(data["n"])
        observer, target = str(data["observer"]), str(data["target"])
    except (KeyError, TypeError, ValueError) as exc:
        raise BadInput(path, f"model file lacks or mistypes field {exc}") from None
    if lag < 1 or n < 0 or not outputs:
        raise BadInput(path, f"model file has l={lag}, n={n}, {len(outputs)} outputs")
    m, q = len(inputs), len(outputs)
    width = lag * (m + q)
    scale_in = _array(data, "input_scale", (m,), path)
    scale_out = _array(data, "output_scale", (q,), path)
    if np.any(scale_in <= 0) or np.any(scale_out <= 0):
        raise BadInput(path, "input_scale and output_scale must be positive")
    return CvaModel(
        observer=observer,
        target=target,
        inputs=inputs,
        outputs=outputs,
        l=lag,
        n=n,
        input_mean=_array(data, "input_mean", (m,), path),
        input_scale=scale_in,
        output_mean=_array(data, "output_mean", (q,), path),
        output_scale=scale_out,
        past_mean=_array(data, "past_mean", (width,), path),
        state_projection=_array(data, "state_projection", (n, width), path),
        A=_array(data, "A", (n, n), path),
        B=_array(data, "B", (n, m), path),
        C=_array(data, "C", (q, n), path),
        D=_array(data, "D", (q, m), path),
        path=str(path),
        raw=data,
    )


def load_models(folder: str | Path) -> dict[str, CvaModel]:
    """Every model file in a folder, keyed "observer/target"."""
    folder = Path(folder)
    if not folder.is_dir():
        raise BadInput(folder, "no such folder (expected the model folder written by identify)")
    models: dict[str, CvaModel] = {}
    for path in sorted(folder.glob("*.json")):
        if not _is_model(path):
            continue
        model = load_model(path)
        if model.key in models:
            raise BadInput(
                path, f"a second model for {model.key} (first: {models[model.key].path})"
            )
        models[model.key] = model
    if not models:
        raise BadInput(folder, "no vslearn.cva/1 model files in this folder")
    return models


def _is_model(path: Path) -> bool:
    import json

    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and str(data.get("format", "")).startswith("vslearn.cva/")


class StateEstimator:
    """Ring buffers of the last l scaled inputs and outputs of one (observer, target)."""

    def __init__(self, model: CvaModel, fill: bool = True):
        self.model = model
        self.fill = bool(fill)
        lag, m, q = model.l, model.m, model.q
        P = model.state_projection
        self._Pu = P[:, : lag * m].reshape(model.n, lag, m)  # block j multiplies u~(t-1-j)
        self._Py = P[:, lag * m :].reshape(model.n, lag, q)  # block j multiplies y~(t-1-j)
        self._offset = P @ model.past_mean
        self.reset()

    def reset(self) -> None:
        lag = self.model.l
        self._u = np.zeros((lag, self.model.m))  # row j: u~(t-1-j)
        self._y = np.zeros((lag + 1, self.model.q))  # row j: y~(t-j)
        self._ok = np.zeros(lag + 1, dtype=bool)  # row j present
        self._steps = 0

    def scale_input(self, u) -> np.ndarray:
        return (np.asarray(u, dtype=np.float64) - self.model.input_mean) / self.model.input_scale

    def update(self, u_prev, y) -> np.ndarray | None:
        """Push u(t-1) (ignored at the first step) and y(t) (None/NaN = missing); return s(t)."""
        if self._steps > 0:
            self._u = np.roll(self._u, 1, axis=0)
            self._u[0] = self.scale_input(u_prev if u_prev is not None else self.model.input_mean)
        self._steps += 1
        y_arr = None if y is None else np.asarray(y, dtype=np.float64)
        self._y = np.roll(self._y, 1, axis=0)
        self._ok = np.roll(self._ok, 1)
        present = y_arr is not None and bool(np.all(np.isfinite(y_arr)))
        self._ok[0] = present
        self._y[0] = (y_arr - self.model.output_mean) / self.model.output_scale if present else 0.0
        return self.state()

    @property
    def lost(self) -> bool:
        if self.fill:
            return not bool(self._ok[0])
        return not bool(np.all(self._ok[: self.model.l]))

    def state(self) -> np.ndarray | None:
        """s(t): the decision state (module docstring); None when the target is lost."""
        if self.lost:
            return None
        lag = self.model.l
        y = self._y[:lag]
        if self.fill and not np.all(self._ok[:lag]):
            run = int(np.argmin(self._ok[:lag]))  # frames 0..run-1 are the visible run
            y = y.copy()
            y[run:] = y[run - 1]
        s = np.einsum("nlq,lq->n", self._Py, y) - self._offset
        if lag > 1:  # p(t+1) with u~(t) = 0: u blocks 1..l-1 hold u~(t-1)..u~(t-l+1)
            s = s + np.einsum("nlm,lm->n", self._Pu[:, 1:], self._u[:-1])
        return s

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
        """y^(t) = output_mean + output_scale * (C mu(t) + D u~(t)) (u(t) defaults to the mean)."""
        mu = self.mu()
        if mu is None:
            return None
        u_s = np.zeros(self.model.m) if u_now is None else self.scale_input(u_now)
        return self.model.output_mean + self.model.output_scale * (
            self.model.C @ mu + self.model.D @ u_s
        )


def observation_outputs(model: CvaModel, observation) -> np.ndarray | None:
    """The model's output vector from an observation (features JSON dict, Observation or row)."""
    features = getattr(observation, "features", observation)
    row = features if any(k in features for k in model.outputs) else features_to_row(features)
    try:
        y = np.array([float(row[c]) for c in model.outputs], dtype=np.float64)
    except KeyError as exc:
        raise BadInput(model.path, f"model output {exc} is not a feature column") from None
    return y if np.all(np.isfinite(y)) else None


def batch_states(
    model: CvaModel,
    U: np.ndarray,
    Y: np.ndarray,
    episode: np.ndarray,
    step: np.ndarray,
    fill: bool = True,
) -> np.ndarray:
    """Decision states s(t) of every row of a table at once; NaN rows where the target is lost.

    Rows must be sorted by episode then step; a lag is usable only if the row j back is in the
    same episode with step exactly j less (gaps and episode starts break the window). Matches
    :class:`StateEstimator` fed the same rows one by one.
    """
    N = len(Y)
    lag = model.l
    Us = (np.asarray(U, dtype=np.float64) - model.input_mean) / model.input_scale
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
    return out
