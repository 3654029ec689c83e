"""``--validate`` out of core: held-out rows fed to each model chunk by chunk, in order.

:func:`~vslearn.sysid.validate.validate` needs the whole table: a model's one-step
prediction at row t reads the l rows before it, its free run carries a state from the
start of an episode to its end, and fit/NRMSE are a mean and a standard deviation over
all rows. None of them needs more than a little state per model, so a
:class:`StreamedValidation` carries across chunk boundaries the last l rows (the
predictor's past), the free run's state, whether it still runs and how far into its
episode it is, and per output the count, mean and co-moment of y and the sum of squared
errors (merged with Chan's parallel rule, stable whatever the sizes); the same report
as in memory, to rounding, with the first rows kept for the plot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: rows of (measured, one step, free run) kept for the plot (what plot_predictions shows)
PLOT_ROWS = 2000


@dataclass
class ErrorMoments:
    """Per output, over the rows where y and its prediction are both finite: their count,
    the mean and sum of squared deviations of y, and the sum of squared errors."""

    n: np.ndarray
    mean: np.ndarray
    m2: np.ndarray
    sse: np.ndarray

    @classmethod
    def empty(cls, q: int) -> ErrorMoments:
        return cls(np.zeros(q), np.zeros(q), np.zeros(q), np.zeros(q))

    @classmethod
    def of(cls, y: np.ndarray, y_hat: np.ndarray) -> ErrorMoments:
        ok = np.isfinite(y) & np.isfinite(y_hat)
        n = ok.sum(axis=0).astype(float)
        yy = np.where(ok, y, 0.0)
        mean = np.divide(yy.sum(axis=0), n, out=np.zeros_like(n), where=n > 0)
        m2 = (np.where(ok, y - mean, 0.0) ** 2).sum(axis=0)
        sse = (np.where(ok, y - y_hat, 0.0) ** 2).sum(axis=0)
        return cls(n, mean, m2, sse)

    def merge(self, other: ErrorMoments) -> ErrorMoments:
        """Chan et al.'s pairwise update: exact in exact arithmetic, and stable (no large
        sums of squares are subtracted) in floating point."""
        n = self.n + other.n
        delta = other.mean - self.mean
        w = np.divide(other.n, n, out=np.zeros_like(n), where=n > 0)
        mean = self.mean + delta * w
        m2 = self.m2 + other.m2 + delta**2 * self.n * w
        return ErrorMoments(n, mean, m2, self.sse + other.sse)

    def nrmse(self) -> np.ndarray:
        """:func:`~vslearn.sysid.validate.nrmse`: RMS error / std of y (NaN below 2 rows)."""
        out = np.full(self.n.shape, np.nan)
        for j in range(self.n.size):
            if self.n[j] < 2:
                continue
            err = np.sqrt(self.sse[j] / self.n[j])
            sd = np.sqrt(self.m2[j] / self.n[j])
            out[j] = err / sd if sd > 0 else np.inf
        return out


class StreamedValidation:
    """One model's validation fed rows in order (:meth:`feed`), chunk after chunk."""

    def __init__(self, model, plot_rows: int = PLOT_ROWS):
        self.model = model
        self.l = model.state_projection_.shape[1] // (model.m_ + model.q_)
        m, q, n = model.m_, model.q_, model.n_
        self.tail_u, self.tail_y = np.zeros((0, m)), np.zeros((0, q))
        self.tail_breaks = np.zeros(0, dtype=bool)
        self.mu, self.live, self.pos = np.zeros(n), False, 0  # the free run's episode
        self.one, self.free = ErrorMoments.empty(q), ErrorMoments.empty(q)
        self.n_rows = self.n_predicted = 0
        self.plot_rows = plot_rows
        self.plot: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self.plotted = 0

    def feed(self, u: np.ndarray, y: np.ndarray, breaks: np.ndarray) -> None:
        """The next rows: inputs, outputs (the model's columns, raw units) and True where a
        row starts an episode or run (the first row fed must)."""
        rows = u.shape[0]
        if rows == 0:
            return
        if self.n_rows == 0 and not breaks[0]:
            raise ValueError("the first row fed must start an episode")
        states = self._states(u, y, breaks)
        model = self.model
        us, _ = model._scaled(u, None, rows)
        one = model.outputs_of(states, us)
        free = self._free_run(us, breaks, states)
        self.one = self.one.merge(ErrorMoments.of(y, one))
        self.free = self.free.merge(ErrorMoments.of(y, free))
        self.n_rows += rows
        self.n_predicted += int(np.isfinite(one).all(axis=1).sum())
        keep = min(self.plot_rows - self.plotted, rows)
        if keep > 0:
            self.plot.append((y[:keep], one[:keep], free[:keep]))
            self.plotted += keep

    def _states(self, u, y, breaks) -> np.ndarray:
        """The states mu(t) of these rows, from their l rows before (the last l carried)."""
        k = self.tail_u.shape[0]
        cu = np.concatenate([self.tail_u, u])
        cy = np.concatenate([self.tail_y, y])
        cb = np.concatenate([self.tail_breaks, breaks])
        cb[0] = True  # nothing before the carried rows counts
        self.tail_u, self.tail_y = cu[-self.l :], cy[-self.l :]
        self.tail_breaks = cb[-self.l :]
        return self.model.transform(cu, cy, np.cumsum(cb))[k:]

    def _free_run(self, us: np.ndarray, breaks: np.ndarray, states: np.ndarray) -> np.ndarray:
        """:meth:`~vslearn.sysid.cva.CVA.simulate` (started from each episode's first l
        samples) over these rows, the episode running at the first row carried on."""
        model, lag, rows = self.model, self.l, us.shape[0]
        starts = np.flatnonzero(breaks)
        if starts.size == 0 or starts[0] != 0:
            starts = np.r_[0, starts]
        ends = np.append(starts[1:], rows)
        pos0 = np.zeros(starts.size, dtype=np.int64)
        carried = not breaks[0]
        if carried:
            pos0[0] = self.pos
        first = starts + np.maximum(lag - pos0, 0)
        ok = first < ends
        mu = np.where(ok[:, None], states[np.minimum(first, rows - 1)], np.nan)
        live = np.isfinite(mu).all(axis=1)
        if carried and pos0[0] > lag:  # the run started in a chunk before
            mu[0], live[0] = self.mu, self.live
        known = np.isfinite(us).all(axis=1)
        drive = np.where(known[:, None], us, 0.0) @ model.B_.T
        run = np.full((rows, model.n_), np.nan)  # the free run's states, NaN where it stops
        A = model.A_
        for i in range(starts.size):
            f, e, state = int(first[i]), int(ends[i]), mu[i]
            if not live[i] or f >= e:
                continue
            unknown = np.flatnonzero(~known[f:e])
            stop = f + int(unknown[0]) if unknown.size else e  # an unknown input ends the run
            for t in range(f, stop):
                run[t] = state
                state = A @ state + drive[t]
            mu[i], live[i] = state, stop == e
        self.mu, self.live = mu[-1], bool(live[-1])
        self.pos = int(pos0[-1] + rows - starts[-1])
        return model.outputs_of(run, us)

    def report(self) -> dict:
        """:func:`~vslearn.sysid.validate.validate`'s report of the rows fed."""
        one, free = self.one.nrmse(), self.free.nrmse()
        return {
            "outputs": list(self.model.outputs_),
            "one_step_fit": (100.0 * (1.0 - one)).tolist(),
            "one_step_nrmse": one.tolist(),
            "free_run_fit": (100.0 * (1.0 - free)).tolist(),
            "free_run_nrmse": free.tolist(),
            "n_rows": self.n_rows,
            "n_predicted": self.n_predicted,
        }

    def plot_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(y, one step, free run) of the first rows fed (at most ``plot_rows``)."""
        q = self.model.q_
        if not self.plot:
            return np.zeros((0, q)), np.zeros((0, q)), np.zeros((0, q))
        return tuple(np.concatenate(p) for p in zip(*self.plot, strict=True))
