"""The one-step paths of the learner give what their batch / plain forms give, bit for bit."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.helpers.rl import write_model
from vslearn.feature_rows import features_to_row
from vslearn.rl.discretise import Discretiser, TargetBins, fit_edges, side_key
from vslearn.rl.estimator import StateEstimator, load_model, observation_outputs

SPECIAL = [np.nan, np.inf, -np.inf, 0.0, -0.0]


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    dims=st.lists(st.integers(0, 3), min_size=1, max_size=3),
    bins=st.lists(st.integers(1, 6), min_size=1, max_size=3),
    lost_codes=st.sampled_from([1, 3]),
    on_edges=st.booleans(),
)
def test_index_one_is_the_batch_index_of_one_row(seed, dims, bins, lost_codes, on_edges):
    rng = np.random.default_rng(seed)
    targets = []
    for j, d in enumerate(dims):
        samples = rng.standard_normal((50, 4))
        targets.append(TargetBins(f"r/t{j}", fit_edges(samples, d, bins), lost_codes))
    disc = Discretiser(targets)
    N = 40
    states = {}
    for t in targets:
        X = rng.standard_normal((N, 4)) * 1.5
        if on_edges and t.dims:  # states exactly on an edge, and at +-inf, NaN, -0.0
            finite = t.edges[np.isfinite(t.edges)]
            if finite.size:
                X[: N // 2, 0] = rng.choice(finite, N // 2)
        special = rng.random((N, 4)) < 0.1
        X[special] = rng.choice(SPECIAL, special.sum())
        X[rng.random(N) < 0.2] = np.nan  # lost rows
        states[t.key] = X
        states[side_key(t.key)] = rng.integers(-1, 4, N)
    for i in range(N):
        one, expected = {}, 0
        for t in targets:
            row, side = states[t.key][i], int(states[side_key(t.key)][i])
            lost = bool(np.all(np.isnan(row)))  # the estimator's None; other NaN rows stay
            one[t.key] = None if lost else row.copy()
            one[side_key(t.key)] = side
            # the batch forms: a lost target's code for its side, else code() of one row
            code = t.lost_code_of(side) if lost else t.code(row[None, :])[0]
            expected = expected * t.codes + int(code)
        assert disc.index_one(one) == expected
    # rows lost in every target: the batch index of the whole table with its sides
    batch = disc.index(states)
    for i in range(N):
        if all(t.dims and np.all(np.isnan(states[t.key][i])) for t in targets):
            one = {t.key: None for t in targets}
            one.update({side_key(t.key): int(states[side_key(t.key)][i]) for t in targets})
            assert disc.index_one(one) == int(batch[i])


def test_index_one_with_nan_edges_falls_back_to_searchsorted():
    t = TargetBins("r/t", np.array([[0.0, np.nan]]), 1)
    disc = Discretiser([t])
    for v in (-1.0, 0.0, 0.5, 1e300):
        x = np.array([v])
        assert disc.index_one({"r/t": x}) == int(disc.index({"r/t": x[None, :]})[0])


class PlainEstimator:
    """The estimator as first written: np.roll buffers and a state recomputed on demand."""

    def __init__(self, model, fill):
        self.est = StateEstimator(model, fill=fill)  # for its projections and scale_input
        lag, m, q = model.l, model.m, model.q
        self.model, self.fill = model, fill
        self.u, self.y = np.zeros((lag, m)), np.zeros((lag + 1, q))
        self.ok = np.zeros(lag + 1, dtype=bool)
        self.steps = 0

    def update(self, u_prev, y):
        m = self.model
        if self.steps > 0:
            self.u = np.roll(self.u, 1, axis=0)
            self.u[0] = 0.0 if u_prev is None else self.est.scale_input(u_prev)
        self.steps += 1
        y_arr = None if y is None else np.asarray(y, dtype=np.float64)
        self.y = np.roll(self.y, 1, axis=0)
        self.ok = np.roll(self.ok, 1)
        present = y_arr is not None and bool(np.all(np.isfinite(y_arr)))
        self.ok[0] = present
        self.y[0] = (y_arr - m.output_mean) / m.output_scale if present else 0.0

    def state(self):
        lag = self.model.l
        lost = not self.ok[0] if self.fill else not np.all(self.ok[:lag])
        if lost:
            return None
        y = self.y[:lag]
        if self.fill and not np.all(self.ok[:lag]):
            run = int(np.argmin(self.ok[:lag]))
            y = y.copy()
            y[run:] = y[run - 1]
        s = np.einsum("nlq,lq->n", self.est._Py, y) - self.est._offset
        if lag > 1:
            s = s + np.einsum("nlm,lm->n", self.est._Pu[:, 1:], self.u[:-1])
        return s

    def output(self):
        if not self.ok[0]:
            return None
        return self.model.output_mean + self.model.output_scale * self.y[0]


@settings(max_examples=30, deadline=None)
@given(
    lag=st.integers(1, 4),
    seed=st.integers(0, 10_000),
    p_missing=st.floats(0.0, 0.6),
    fill=st.booleans(),
)
def test_estimator_state_equals_the_plain_recomputation(
    tmp_path_factory, lag, seed, p_missing, fill
):
    folder = tmp_path_factory.mktemp("m")
    model = load_model(write_model(folder, "shooter", "goal", l=lag, n=3, seed=seed))
    rng = np.random.default_rng(seed)
    est, plain = StateEstimator(model, fill=fill), PlainEstimator(model, fill)
    for t in range(60):
        if t == 30:  # a reset in the middle
            est.reset()
            plain = PlainEstimator(model, fill)
        u = None if t in (0, 30) or rng.random() < 0.1 else rng.integers(-1, 2, 2).astype(float)
        y = 5 + rng.standard_normal(11)
        if rng.random() < p_missing:
            y = None if rng.random() < 0.5 else np.where(rng.random(11) < 0.3, np.nan, y)
        s = est.update(u, y)
        plain.update(u, y)
        expected = plain.state()
        for got in (s, est.state()):
            if expected is None:
                assert got is None
            else:
                assert got.tobytes() == expected.tobytes()
        out, out_plain = est.output(), plain.output()
        assert (out is None) == (out_plain is None)
        if out is not None:
            assert out.tobytes() == out_plain.tobytes()


def test_outputs_from_the_json_features_are_those_of_the_row(tmp_path):
    model = load_model(write_model(tmp_path, "shooter", "goal", l=2))
    rng = np.random.default_rng(0)
    keys = ["area", "cx", "cy", "x1", "y1", "x2", "y2", "x3", "y3", "x4", "y4"]
    for _ in range(20):
        entry = {
            "visible": True,
            **{k: float(v) for k, v in zip(keys, rng.standard_normal(11), strict=True)},
        }
        cases = [
            {"goal": entry},
            {"goal": {"visible": False}},
            {"goal": {**entry, "cx": np.nan}},
            {"goal": {**entry, "visible": False}},
            {},
        ]
        for features in cases:
            y = observation_outputs(model, features)
            y_row = observation_outputs(model, features_to_row(features))
            assert (y is None) == (y_row is None)
            if y is not None:
                assert y.tobytes() == y_row.tobytes()
