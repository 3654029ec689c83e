"""Canonical Variate Analysis (the paper's eq. (1)-(5)) as a scikit-learn style estimator.

For a past horizon l and a future horizon k:

1. p(t) = [u(t-1); ...; u(t-l); y(t-1); ...; y(t-l)], f(t) = [y(t); ...; y(t+k-1)], over
   every window that lies inside one run of valid samples of one episode;
2. the covariances Sigma_pp, Sigma_pf, Sigma_ff from one Gram matrix of the stacked
   windows (optionally conditioned on the future inputs u(t..t+k-1), Larimore's CVA);
3. the SVD of Sigma_pp^-1/2 Sigma_pf Sigma_ff^-1/2 = U_aux S V^T (rank-revealing
   inverse square roots), J = U_aux^T Sigma_pp^-1/2;
4. mu(t) = J[:n] (p(t) - past_mean);
5. least squares for Theta = [[A, B], [C, D]] in [mu(t+1); y(t)] = Theta [mu(t); u(t)].

All the second moments that step 5 needs (of mu(t), mu(t+1), u(t), y(t)) are linear
images of the same Gram matrix, so one SVD per l gives the models of every order n
(:class:`OrderPath`) at the cost of a few small matrix products each.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vslearn.errors import BadInput, VslearnError
from vslearn.logs.artifacts import write_json_atomic
from vslearn.sysid import linalg, windows
from vslearn.sysid.channels import DegenerateChannelError, mean_scale, screen

#: the model file's format (:mod:`vslearn.sysid.model_file` reads it)
FORMAT = "vslearn.cva/1"
CRITERIA = ("aic", "bic")
FUTURE_INPUTS = ("remove", "ignore")
#: what keeps A stable: "reflect" eigenvalues outside the unit circle, or "off"
STABILISE = ("reflect", "off")
#: an eigenvalue of A on or outside the unit circle moves to modulus min(1/|lambda|, this)
STABLE_RADIUS = 0.999
#: what :meth:`OrderPath.stabilise` records (``info_`` and the model file's extra fields)
STABILITY_FIELDS = (
    "stabilise",
    "stabilised",
    "spectral_radius_fitted",
    "spectral_radius",
    "state_residual_increase",
)


class InsufficientData(VslearnError):
    """Too few windows for the (l, k) asked."""


def n_parameters(n: int, m: int, q: int) -> int:
    """lambda(n): free parameters of Theta = [[A, B], [C, D]] and of the symmetric R."""
    return (n + q) * (n + m) + q * (q + 1) // 2


def min_windows(l: int, k: int, m: int, q: int) -> int:  # noqa: E741
    """Fewest windows for a usable fit: twice the dimension of a stacked window."""
    d = (l + k) * (m + q)
    return max(2 * d, d + 20)


def criterion_value(
    log_det_r: float, n_windows: int, n: int, m: int, q: int, criterion: str
) -> float:
    lam = n_parameters(n, m, q)
    if criterion == "aic":
        return n_windows * log_det_r + 2.0 * lam
    return n_windows * log_det_r + lam * np.log(max(n_windows, 2))


def past_index(l: int, m: int, q: int, lead: int) -> np.ndarray:  # noqa: E741
    """Positions of p(t) = [u(t-1..t-l); y(t-1..t-l)] in a flattened window starting at t-lead."""
    w = m + q
    u_part = [(lead - j) * w + c for j in range(1, l + 1) for c in range(m)]
    y_part = [(lead - j) * w + m + c for j in range(1, l + 1) for c in range(q)]
    return np.array(u_part + y_part, dtype=np.int64)


def _block(start: int, rows: int, w: int, first: int, count: int) -> np.ndarray:
    """Positions of channels first..first+count-1 of window rows start..start+rows-1."""
    return np.array(
        [(start + i) * w + first + c for i in range(rows) for c in range(count)], dtype=np.int64
    )


def _matrix(data: dict, key: str, shape: tuple[int, ...], path) -> np.ndarray:
    """Field ``key`` of a model document as a finite float array of ``shape``."""
    try:
        value = np.array(data[key], dtype=np.float64)
    except KeyError:
        raise BadInput(path, f"model file has no {key!r}") from None
    except (TypeError, ValueError):
        raise BadInput(path, f"{key!r} is not a numeric array") from None
    if value.size == 0:
        value = value.reshape(shape)
    if value.shape != shape:
        raise BadInput(path, f"{key!r} has shape {value.shape}, expected {shape}")
    if not np.isfinite(value).all():
        raise BadInput(path, f"{key!r} holds non-finite values")
    return value


def _number(data: dict, key: str) -> float:
    """An optional number of a model document (NaN when absent or null)."""
    value = data.get(key)
    return float(value if value is not None else np.nan)


@dataclass
class Prepared:
    """Scaled data and run labels, computed once and shared by every l of a search."""

    x: np.ndarray  # (N, m+q) scaled [u, y]; invalid rows zeroed (never read by a window)
    ids: np.ndarray  # run id per row, -1 when invalid
    breaks: np.ndarray  # True where a row starts a new episode
    m: int
    q: int
    input_mean: np.ndarray
    input_scale: np.ndarray
    output_mean: np.ndarray
    output_scale: np.ndarray
    input_names: list[str]
    output_names: list[str]
    n_samples: int  # valid rows
    n_rows: int

    def plan(self, horizons: list[tuple[int, int]]) -> None:
        """The (l, k) a search will ask for (the data are in memory: nothing to prepare)."""

    def window_stats(self, l: int, k: int) -> windows.WindowStats:  # noqa: E741
        """The windows of l past and k future rows (the data are in memory: one call)."""
        return windows.window_stats(self.x, self.ids, self.breaks, l, k)


def as_2d(a, n_rows: int | None, what: str) -> np.ndarray:
    if a is None:
        if n_rows is None:
            raise ValueError(f"{what} is required")
        return np.zeros((n_rows, 0))
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise ValueError(f"{what} must be a 1-D or 2-D array, got shape {arr.shape}")
    if n_rows is not None and arr.shape[0] != n_rows:
        raise ValueError(f"{what} has {arr.shape[0]} rows, expected {n_rows}")
    return arr


def prepare(u, y, episodes=None, input_names=None, output_names=None) -> Prepared:
    """Validate, screen (constant/duplicated channels raise) and scale the data."""
    y = as_2d(y, None, "y")
    n_rows = y.shape[0]
    u = as_2d(u, n_rows, "u")
    m, q = u.shape[1], y.shape[1]
    if q == 0:
        raise ValueError("y must have at least one output channel")
    input_names = list(input_names) if input_names is not None else [f"u{j + 1}" for j in range(m)]
    output_names = (
        list(output_names) if output_names is not None else [f"y{j + 1}" for j in range(q)]
    )
    if len(input_names) != m or len(output_names) != q:
        raise ValueError("input_names/output_names do not match the number of columns")
    valid = np.isfinite(u).all(axis=1) & np.isfinite(y).all(axis=1)
    problems = screen(u[valid], input_names, "input") + screen(y[valid], output_names, "output")
    if problems:
        raise DegenerateChannelError(problems)
    imean, iscale = mean_scale(u[valid])
    omean, oscale = mean_scale(y[valid])
    x = np.empty((n_rows, m + q))
    x[:, :m] = (u - imean) / iscale
    x[:, m:] = (y - omean) / oscale
    x[~valid] = 0.0
    breaks = windows.episode_breaks(n_rows, episodes)
    return Prepared(
        x=x,
        ids=windows.run_ids(valid, breaks),
        breaks=breaks,
        m=m,
        q=q,
        input_mean=imean,
        input_scale=iscale,
        output_mean=omean,
        output_scale=oscale,
        input_names=input_names,
        output_names=output_names,
        n_samples=int(valid.sum()),
        n_rows=n_rows,
    )


@dataclass
class OrderFit:
    """One (l, n) model in scaled units."""

    n: int
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    R: np.ndarray  # one-step output prediction error covariance (scaled units)
    log_det_R: float  # log|R| in the outputs' own units
    aic: float
    bic: float


@dataclass
class OrderPath:
    """The CVA of one (l, k): one Gram matrix, one SVD, models of every order on demand."""

    l: int  # noqa: E741
    k: int
    m: int
    q: int
    future_inputs: str
    n_windows: int
    n_windows_dropped: int
    past_mean: np.ndarray
    projection: np.ndarray  # J: (rank, l(m+q)), rows = canonical directions, best first
    canonical_correlations: np.ndarray
    log_scale: float  # 2 * sum(log(output_scale)): log|R| raw = log|R| scaled + log_scale
    _moments: np.ndarray = field(repr=False)  # second moments of [mu; mu+; u; y], full rank
    _fits: dict[int, OrderFit] = field(default_factory=dict, repr=False)

    @property
    def rank(self) -> int:
        return self.projection.shape[0]

    @classmethod
    def compute(cls, data: Prepared, l: int, k: int, future_inputs: str = "remove") -> OrderPath:  # noqa: E741
        """``data``: a :class:`Prepared` (in memory) or anything with its fields and a
        ``window_stats(l, k)`` (:class:`vslearn.sysid.moments.StreamedSeries`: summed over
        the chunks of a table); nothing but those moments is read."""
        if l < 1 or k < 1:
            raise ValueError("l and k must be >= 1")
        if future_inputs not in FUTURE_INPUTS:
            raise ValueError(f"future_inputs must be one of {FUTURE_INPUTS}")
        m, q = data.m, data.q
        w = m + q
        stats = data.window_stats(l, k)
        count = stats.count
        need = min_windows(l, k, m, q)
        if stats.used < need:
            raise InsufficientData(
                f"only {stats.used} complete windows of {l} past + {k} future samples "
                f"({count.dropped} dropped for missing values); l={l} needs at least {need}"
            )
        nw = stats.used
        mean = stats.total / nw
        second = stats.gram / nw

        P = past_index(l, m, q, lead=l)
        Pn = past_index(l, m, q, lead=l + 1)
        Uf = _block(l, k, w, 0, m)
        F = _block(l, k, w, m, q)

        def cov(a, b):
            return second[np.ix_(a, b)] - np.outer(mean[a], mean[b])

        spp, spf, sff = cov(P, P), cov(P, F), cov(F, F)
        if future_inputs == "remove" and m > 0:
            kuu = linalg.pinv_psd(cov(Uf, Uf))
            sup, suf = cov(Uf, P), cov(Uf, F)
            spp = spp - sup.T @ kuu @ sup
            spf = spf - sup.T @ kuu @ suf
            sff = sff - suf.T @ kuu @ suf
        wp, rank_p = linalg.inv_sqrt_psd(spp)
        wf, rank_f = linalg.inv_sqrt_psd(sff)
        u_aux, s_aux, _ = np.linalg.svd(wp @ spf @ wf)
        rank = min(rank_p, rank_f, s_aux.size)
        J = u_aux[:, :rank].T @ wp
        past_mean = mean[P]

        # second moments of v = [p - pm; p+ - pm; u(t); y(t)], then of [mu; mu+; u; y]
        U0 = _block(l, 1, w, 0, m)
        Y0 = _block(l, 1, w, m, q)
        V = np.concatenate([P, Pn, U0, Y0])
        offset = np.concatenate([past_mean, past_mean, np.zeros(m + q)])
        mv = mean[V]
        ev = (
            second[np.ix_(V, V)]
            - np.outer(mv, offset)
            - np.outer(offset, mv)
            + np.outer(offset, offset)
        )
        dp = P.size
        T = np.zeros((2 * rank + m + q, 2 * dp + m + q))
        T[:rank, :dp] = J
        T[rank : 2 * rank, dp : 2 * dp] = J
        T[2 * rank :, 2 * dp :] = np.eye(m + q)
        return cls(
            l=l,
            k=k,
            m=m,
            q=q,
            future_inputs=future_inputs,
            n_windows=nw,
            n_windows_dropped=count.dropped,
            past_mean=past_mean,
            projection=J,
            canonical_correlations=np.clip(s_aux[:rank], 0.0, 1.0),
            log_scale=float(2.0 * np.sum(np.log(data.output_scale))),
            _moments=linalg.sym(T @ ev @ T.T),
        )

    def orders(self, nmax: int | None = None) -> range:
        top = self.rank if nmax is None else min(nmax, self.rank)
        return range(1, top + 1)

    def fit(self, n: int) -> OrderFit:
        """Least squares for Theta at order n (cached)."""
        if not 1 <= n <= self.rank:
            raise VslearnError(f"order n={n} is not available at l={self.l} (1..{self.rank})")
        if n in self._fits:
            return self._fits[n]
        r, m, q = self.rank, self.m, self.q
        ix_x = np.r_[0:n, 2 * r : 2 * r + m]
        ix_t = np.r_[r : r + n, 2 * r + m : 2 * r + m + q]
        E = self._moments
        phi = E[np.ix_(ix_x, ix_x)]
        cxt = E[np.ix_(ix_t, ix_x)]
        ett = E[np.ix_(ix_t, ix_t)]
        theta = cxt @ linalg.pinv_psd(phi)
        res = ett - theta @ cxt.T - cxt @ theta.T + theta @ phi @ theta.T
        R = linalg.sym(res[n:, n:])
        log_det = linalg.logdet_psd(R) + self.log_scale
        fit = OrderFit(
            n=n,
            A=theta[:n, :n],
            B=theta[:n, n:],
            C=theta[n:, :n],
            D=theta[n:, n:],
            R=R,
            log_det_R=log_det,
            aic=criterion_value(log_det, self.n_windows, n, m, q, "aic"),
            bic=criterion_value(log_det, self.n_windows, n, m, q, "bic"),
        )
        self._fits[n] = fit
        return fit

    def best(self, criterion: str = "aic", nmax: int | None = None, orders=None) -> OrderFit:
        fits = [self.fit(n) for n in (orders or self.orders(nmax))]
        return min(fits, key=lambda f: getattr(f, criterion))

    def per_window(self, fit: OrderFit, criterion: str = "aic") -> float:
        """The criterion per window in scaled units, log|R_scaled| + penalty / N_w: what the
        search compares across l. N_w changes with l (by 2 per run of windows), so the total
        N_w log|R| + penalty would move by (N_w(l) - N_w(l-1)) * log_scale from l-1 to l, a
        term that depends on the outputs' units; per window that term cancels."""
        penalty = criterion_value(0.0, self.n_windows, fit.n, self.m, self.q, criterion)
        return fit.log_det_R - self.log_scale + penalty / self.n_windows

    def _state_cost(self, n: int, A: np.ndarray, B: np.ndarray) -> float:
        """E ||mu(t+1) - A mu(t) - B u(t)||^2 over the windows (scaled units)."""
        r, m = self.rank, self.m
        ix = np.r_[r : r + n, 0:n, 2 * r : 2 * r + m]  # [mu+; mu; u]
        G = np.concatenate([np.eye(n), -A, -B], axis=1)
        return float(np.trace(G @ self._moments[np.ix_(ix, ix)] @ G.T))

    def stabilise(
        self, fit: OrderFit, method: str = "reflect", radius: float = STABLE_RADIUS
    ) -> tuple[OrderFit, dict]:
        """``fit`` with a stable A (and the record of what was done).

        "reflect": every eigenvalue lambda of A with |lambda| >= 1 moves to the same angle at
        modulus min(1/|lambda|, ``radius``) (1/conj(lambda) for |lambda| > 1/radius), the
        others stay; then B is re-fitted by least squares with that A fixed. C, D and R are
        the output equation's (y(t) on mu(t), u(t)), which A does not enter, so the one-step
        predictions do not change; the cost is in the state equation, whose mean squared
        residual grows by ``state_residual_increase`` (relative). "off" keeps A as fitted.
        """
        if method not in STABILISE:
            raise ValueError(f"stabilise must be one of {STABILISE}")
        A, B, n = fit.A, fit.B, fit.n
        lam, V = np.linalg.eig(A)
        rho = float(np.max(np.abs(lam), initial=0.0))
        info = {
            "stabilise": method,
            "stabilised": False,
            "spectral_radius_fitted": rho,
            "spectral_radius": rho,
            "state_residual_increase": 0.0,
        }
        if method == "off" or rho < 1.0:
            return fit, info
        mod = np.abs(lam)
        out = mod >= 1.0
        new = lam.copy()
        new[out] = lam[out] / mod[out] * np.minimum(1.0 / mod[out], radius)
        if np.linalg.cond(V) < 1e8:
            A2 = (V @ np.diag(new) @ np.linalg.inv(V)).real
        else:  # (nearly) defective A: shrink the whole spectrum instead
            A2 = A * (radius / rho)
        r, m = self.rank, self.m
        if m:
            E = self._moments
            mu, mup, uu = np.r_[0:n], np.r_[r : r + n], np.r_[2 * r : 2 * r + m]
            cross = E[np.ix_(mup, uu)] - A2 @ E[np.ix_(mu, uu)]
            B2 = cross @ linalg.pinv_psd(E[np.ix_(uu, uu)])
        else:
            B2 = B
        before = self._state_cost(n, A, B)
        after = self._state_cost(n, A2, B2)
        info.update(
            stabilised=True,
            spectral_radius=float(np.max(np.abs(np.linalg.eigvals(A2)))),
            state_residual_increase=float(after / before - 1.0) if before > 0 else float("inf"),
        )
        return OrderFit(
            n=n,
            A=A2,
            B=B2,
            C=fit.C,
            D=fit.D,
            R=fit.R,
            log_det_R=fit.log_det_R,
            aic=fit.aic,
            bic=fit.bic,
        ), info


class CVA:
    """CVA local predictive model for a fixed past horizon l.

    Parameters: ``l`` past horizon; ``k`` future horizon (default l); ``n`` state order
    (default: chosen by ``criterion`` among 1..``nmax``); ``future_inputs`` "remove"
    (condition on u(t..t+k-1), Larimore's CVA, default) or "ignore" (eq. (4) literally);
    ``stabilise`` "reflect" (default: eigenvalues of A outside the unit circle reflected
    inside, B re-fitted, :meth:`OrderPath.stabilise`) or "off". ``info_`` records it
    (``stabilised``, ``spectral_radius_fitted``, ``spectral_radius``,
    ``state_residual_increase``).

    Learned attributes end in ``_``: ``A_, B_, C_, D_`` (scaled units), ``R_``,
    ``state_projection_``, ``past_mean_``, ``input_mean_``, ``input_scale_``,
    ``output_mean_``, ``output_scale_``, ``log_det_R_``, ``aic_``, ``bic_``, ``n_``, ``k_``,
    ``n_windows_``, ``n_windows_dropped_``, ``n_samples_``, ``canonical_correlations_``.
    A model read from a document (:meth:`from_dict`, :func:`vslearn.sysid.load_model`) also
    has ``raw_`` (the document) and ``path_`` (the file read, "" for a dict).
    """

    def __init__(
        self,
        l: int = 1,  # noqa: E741
        k: int | None = None,
        n: int | None = None,
        *,
        nmax: int = 10,  # noqa: E741
        criterion: str = "aic",
        future_inputs: str = "remove",
        stabilise: str = "reflect",
    ):
        self.l = l
        self.k = k
        self.n = n
        self.nmax = nmax
        self.criterion = criterion
        self.future_inputs = future_inputs
        self.stabilise = stabilise

    # ---------------------------------------------------------------- fitting
    def fit(self, u, y, episodes=None, *, input_names=None, output_names=None) -> CVA:
        """Fit on inputs u (N, m) and outputs y (N, q); rows with NaN/inf are gaps."""
        if self.criterion not in CRITERIA:
            raise ValueError(f"criterion must be one of {CRITERIA}")
        if self.stabilise not in STABILISE:
            raise ValueError(f"stabilise must be one of {STABILISE}")
        with linalg.single_threaded_blas():
            data = prepare(u, y, episodes, input_names, output_names)
            path = OrderPath.compute(data, self.l, self.k or self.l, self.future_inputs)
            fit = path.fit(self.n) if self.n is not None else path.best(self.criterion, self.nmax)
            return self._set(data, path, fit, stabilise=self.stabilise)

    def _set(
        self,
        data: Prepared,
        path: OrderPath,
        fit: OrderFit,
        search: list[dict] | None = None,
        stabilise: str = "reflect",
    ) -> CVA:
        fit, stability = path.stabilise(fit, stabilise)
        self.k_ = path.k
        self.n_ = fit.n
        self.inputs_ = data.input_names
        self.outputs_ = data.output_names
        self.input_mean_, self.input_scale_ = data.input_mean, data.input_scale
        self.output_mean_, self.output_scale_ = data.output_mean, data.output_scale
        self.past_mean_ = path.past_mean
        self.state_projection_ = path.projection[: fit.n].copy()
        self.A_, self.B_, self.C_, self.D_, self.R_ = fit.A, fit.B, fit.C, fit.D, fit.R
        self.log_det_R_, self.aic_, self.bic_ = fit.log_det_R, fit.aic, fit.bic
        self.n_windows_, self.n_windows_dropped_ = path.n_windows, path.n_windows_dropped
        self.n_samples_ = data.n_samples
        self.canonical_correlations_ = path.canonical_correlations
        self.future_inputs_ = path.future_inputs
        self.search_ = (
            search
            if search is not None
            else [
                {
                    "l": path.l,
                    "n": f.n,
                    "log_det_R": f.log_det_R,
                    "aic": f.aic,
                    "bic": f.bic,
                    "n_windows": path.n_windows,
                }
                for f in (path.fit(n) for n in path.orders(max(self.nmax, fit.n)))
            ]
        )
        self.info_ = dict(stability)
        return self

    def _check(self) -> None:
        if not hasattr(self, "A_"):
            raise VslearnError("this CVA model is not fitted yet: call fit() or load_model()")

    @property
    def m_(self) -> int:
        return self.B_.shape[1]

    @property
    def q_(self) -> int:
        return self.C_.shape[0]

    # ---------------------------------------------------------------- using the model
    def _scaled(self, u, y, n_rows=None):
        y = as_2d(y, n_rows, "y") if y is not None else None
        n_rows = y.shape[0] if y is not None else n_rows
        u = as_2d(u, n_rows, "u")
        if u.shape[1] != self.m_ or (y is not None and y.shape[1] != self.q_):
            raise ValueError(f"model has {self.m_} inputs and {self.q_} outputs")
        us = (u - self.input_mean_) / self.input_scale_
        ys = (y - self.output_mean_) / self.output_scale_ if y is not None else None
        return us, ys

    def transform(self, u, y, episodes=None) -> np.ndarray:
        """States mu(t) (N, n) from the l samples before t; NaN where that past is incomplete."""
        self._check()
        us, ys = self._scaled(u, y)
        n_rows = ys.shape[0]
        x = np.concatenate([us, ys], axis=1)
        valid = np.isfinite(x).all(axis=1)
        breaks = windows.episode_breaks(n_rows, episodes)
        x[~valid] = 0.0
        ids = windows.run_ids(valid, breaks)
        l = self.state_projection_.shape[1] // (self.m_ + self.q_)  # noqa: E741
        t = windows.window_starts(ids, l, 0)
        t = t[(t < n_rows)]
        t = t[~breaks[t]]  # the past must belong to the same episode as t
        mu = np.full((n_rows, self.n_), np.nan)
        if t.size:
            h = windows.window_matrix(x, t, l, 0)
            p = h[:, past_index(l, self.m_, self.q_, lead=l)]
            mu[t] = (p - self.past_mean_) @ self.state_projection_.T
        return mu

    def predict(self, u, y, episodes=None) -> np.ndarray:
        """One-step-ahead predictions y_hat(t) from the past l samples and u(t) (NaN where unknown)."""
        mu = self.transform(u, y, episodes)
        us, _ = self._scaled(u, None, mu.shape[0])
        return self.outputs_of(mu, us)

    def outputs_of(self, mu: np.ndarray, us: np.ndarray) -> np.ndarray:
        """y = C mu + D u in the outputs' units, from states and scaled inputs (``_scaled``)."""
        return self.output_mean_ + self.output_scale_ * (mu @ self.C_.T + us @ self.D_.T)

    def simulate(self, u, y0=None, episodes=None) -> np.ndarray:
        """Free-run outputs: mu(t+1) = A mu + B u, y = C mu + D u, never fed measured outputs.

        With ``y0`` (same length as u) the state of each episode starts from its first l
        samples (outputs before that are NaN); without it, each episode starts at mu = 0
        (the past at its mean). A non-finite input ends that episode's run.
        """
        self._check()
        us, _ = self._scaled(u, None, np.asarray(u).shape[0] if u is not None else None)
        n_rows = us.shape[0]
        breaks = windows.episode_breaks(n_rows, episodes)
        starts = np.flatnonzero(breaks)
        ends = np.append(starts[1:], n_rows)
        out = np.full((n_rows, self.q_), np.nan)
        mu0 = np.zeros((starts.size, self.n_))
        first = starts.copy()
        if y0 is not None:
            states = self.transform(u, y0, episodes)
            l = self.state_projection_.shape[1] // (self.m_ + self.q_)  # noqa: E741
            first = starts + l
            ok = first < ends
            idx = np.minimum(first, n_rows - 1)
            mu0 = np.where(ok[:, None], states[idx], np.nan)
        length = int(np.max(ends - first, initial=0))
        mu = mu0.copy()
        live = np.isfinite(mu).all(axis=1)
        for s in range(length):
            t = first + s
            live &= t < ends
            if not live.any():
                break
            rows = t[live]
            uu = us[rows]
            live_rows = np.isfinite(uu).all(axis=1)
            sel = np.flatnonzero(live)
            if not live_rows.all():
                live[sel[~live_rows]] = False
                sel, rows, uu = sel[live_rows], rows[live_rows], uu[live_rows]
            m_now = mu[sel]
            out[rows] = m_now @ self.C_.T + uu @ self.D_.T
            mu[sel] = m_now @ self.A_.T + uu @ self.B_.T
        return self.output_mean_ + self.output_scale_ * out

    def eigenvalues(self) -> np.ndarray:
        """Eigenvalues of A (invariant to the state basis: compare with the true system's)."""
        self._check()
        return np.linalg.eigvals(self.A_)

    # ---------------------------------------------------------------- the model file's dict
    def to_dict(self, observer: str | None = None, target: str | None = None) -> dict:
        """The ``vslearn.cva/1`` document: the contract fields first, then extras (criterion
        values, R, canonical correlations)."""
        self._check()
        info = dict(getattr(self, "info_", {}))
        l = self.state_projection_.shape[1] // (self.m_ + self.q_)  # noqa: E741
        return {
            "format": FORMAT,
            "observer": observer if observer is not None else info.get("observer"),
            "target": target if target is not None else info.get("target"),
            "inputs": list(self.inputs_),
            "outputs": list(self.outputs_),
            "l": int(l),
            "k": int(self.k_),
            "n": int(self.n_),
            "log_det_R": float(self.log_det_R_),
            "aic": float(self.aic_),
            "n_samples": int(self.n_samples_),
            "n_windows": int(self.n_windows_),
            "input_mean": self.input_mean_,
            "input_scale": self.input_scale_,
            "output_mean": self.output_mean_,
            "output_scale": self.output_scale_,
            "past_mean": self.past_mean_,
            "state_projection": self.state_projection_,
            "A": self.A_,
            "B": self.B_,
            "C": self.C_,
            "D": self.D_,
            "search": [
                {
                    "l": int(r["l"]),
                    "n": int(r["n"]),
                    "log_det_R": float(r["log_det_R"]),
                    "aic": float(r["aic"]),
                    "bic": float(r.get("bic", np.nan)),
                }
                for r in self.search_
            ],
            # extras (allowed by the contract: extend only by adding)
            "bic": float(self.bic_),
            "criterion": info.get("criterion", getattr(self, "criterion", "aic")),
            "n_windows_dropped": int(self.n_windows_dropped_),
            "future_inputs": self.future_inputs_,
            "R": self.R_,
            "canonical_correlations": self.canonical_correlations_,
            **{k: v for k, v in info.items() if k not in ("observer", "target", "criterion")},
        }

    @classmethod
    def from_dict(cls, data: dict, path: str | Path = "<model>") -> CVA:
        """A fitted model from a ``vslearn.cva/1`` document (BadInput naming ``path`` on a
        missing field, a wrong shape, a non-finite value or a scale that is not positive).
        ``raw_`` keeps the document itself, ``path_`` is "" (:func:`load_model` sets it)."""
        try:
            inputs = [str(c) for c in data["inputs"]]
            outputs = [str(c) for c in data["outputs"]]
            l, k, n = int(data["l"]), int(data["k"]), int(data["n"])  # noqa: E741
        except (KeyError, TypeError, ValueError) as exc:
            raise BadInput(path, f"model file lacks or mistypes a required field ({exc})") from None
        m, q = len(inputs), len(outputs)
        model = cls(l=l, k=k, n=n)
        model.k_, model.n_ = k, n
        model.inputs_, model.outputs_ = inputs, outputs
        model.input_mean_ = _matrix(data, "input_mean", (m,), path)
        model.input_scale_ = _matrix(data, "input_scale", (m,), path)
        model.output_mean_ = _matrix(data, "output_mean", (q,), path)
        model.output_scale_ = _matrix(data, "output_scale", (q,), path)
        model.past_mean_ = _matrix(data, "past_mean", (l * (m + q),), path)
        model.state_projection_ = _matrix(data, "state_projection", (n, l * (m + q)), path)
        model.A_ = _matrix(data, "A", (n, n), path)
        model.B_ = _matrix(data, "B", (n, m), path)
        model.C_ = _matrix(data, "C", (q, n), path)
        model.D_ = _matrix(data, "D", (q, m), path)
        if np.any(model.input_scale_ <= 0) or np.any(model.output_scale_ <= 0):
            raise BadInput(path, "input_scale/output_scale must be positive")
        model.R_ = (
            np.array(data["R"], dtype=np.float64)
            if data.get("R") is not None
            else np.full((q, q), np.nan)
        )
        model.log_det_R_ = _number(data, "log_det_R")
        model.aic_ = _number(data, "aic")
        model.bic_ = _number(data, "bic")
        model.n_samples_ = int(data.get("n_samples", 0))
        model.n_windows_ = int(data.get("n_windows", 0))
        model.n_windows_dropped_ = int(data.get("n_windows_dropped", 0))
        model.future_inputs_ = data.get("future_inputs", "remove")
        model.canonical_correlations_ = np.array(
            [] if data.get("canonical_correlations") is None else data["canonical_correlations"],
            dtype=np.float64,
        )
        model.search_ = list(data.get("search", []))
        model.info_ = {"observer": data.get("observer"), "target": data.get("target")}
        if data.get("criterion"):
            model.info_["criterion"] = data["criterion"]
        model.info_.update({k: data[k] for k in STABILITY_FIELDS if k in data})
        if l < 1 or not outputs:
            raise BadInput(path, f"model file has l={l}, {q} outputs")
        model.raw_, model.path_ = data, ""
        return model

    def save(self, path, observer: str | None = None, target: str | None = None) -> Path:
        """Write :meth:`to_dict` as a model file (atomically); read it with :func:`load_model`."""
        return write_json_atomic(path, self.to_dict(observer=observer, target=target))

    def __repr__(self) -> str:
        fitted = f", n_={self.n_}" if hasattr(self, "n_") else ""
        return f"CVA(l={self.l}, k={self.k}, n={self.n}{fitted})"
