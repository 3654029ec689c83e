"""The paper's l/AIC search (section 4.3) over past horizons l and state orders n.

For l = 1, 2, ...: one CVA (one Gram matrix, one SVD) gives every order n; n*(l) minimises
AIC(n) = N_w log|R| + 2 lambda(n) (or BIC: lambda(n) log N_w). Then

(a) if log|R(l, n*)| < ``logdet_stop`` (0 in the paper), stop and keep (l, n*);
(b) else go on to l+1, unless the criterion at n* did not decrease from l-1 to l, in which
    case keep l-1.

Reaching ``lmax`` keeps the l with the lowest criterion. ``early_stop=False`` tries every
l and keeps the overall minimum.

Both rules are unit-free by default. log|R| is in the outputs' own units (as in the
paper's Table 1), so rule (a) fires or not with the units (at l = 1 on small-valued
outputs, never in pixels): its default threshold is -inf (off), ``logdet_stop=0`` is the
paper's literal rule. Across l the criterion is compared per window
(:meth:`OrderPath.per_window`): the number of windows N_w falls as l grows, and the total
N_w log|R| would shift by the change of N_w times a constant that depends on the units.
Within one l (the choice of n) per window and total are the same comparison.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from vslearn.config import ADVANCED, check_choice, setting
from vslearn.errors import VslearnError
from vslearn.sysid.cva import CRITERIA, CVA, STABILISE, InsufficientData, OrderPath, prepare
from vslearn.sysid.linalg import single_threaded_blas

FUTURE_INPUTS = ("remove", "ignore")
METHOD = f"{ADVANCED}: method"


def _one_or_list(value) -> list[int]:
    """``--l 3`` (or ``ls = [2, 3]`` in a config file) -> the list of values to try."""
    return [int(v) for v in value] if isinstance(value, list | tuple) else [int(value)]


@dataclass
class CVASearch:
    """Search l = 1..lmax and n = 1..nmax; the chosen model is ``best_`` (a fitted CVA).

    The fields are the search's settings (and ``vslearn identify``'s options); ``fit`` sets
    ``table_`` (every (l, n) tried with log|R|, AIC, BIC and the windows used), ``path_``
    (the chosen n per l, with ``per_window``: the criterion compared across l),
    ``stop_reason_`` (why the search stopped) and ``best_`` (its A stabilised unless
    ``stabilise="off"``; ``best_.info_`` records it).
    """

    SECTION = "search"

    lmax: int = setting(10, "largest past horizon l of the search", flag="--lmax")
    nmax: int = setting(10, "largest state order n of the search", flag="--nmax")
    criterion: str = setting("aic", "aic or bic: picks n at each l", flag="--criterion")
    k: int | None = setting(
        None, "future horizon k", flag="--k", panel=METHOD, default_text="k = l"
    )
    logdet_stop: float = setting(
        -np.inf,
        "rule (a): stop the l search once log|R| (outputs' units) falls below this "
        "(the paper: 0; -inf: never, only rule (b))",
        flag="--logdet-stop",
        panel=METHOD,
    )
    early_stop: bool = True  # False: try every l and keep the overall minimum
    future_inputs: str = setting(
        "remove",
        "remove (condition on future inputs, Larimore) or ignore (eq. 4 literally)",
        flag="--future-inputs",
        panel=METHOD,
    )
    ls: list[int] | None = setting(
        None,
        "fixed past horizon l (no search over l)",
        flag="--l",
        panel=METHOD,
        type=int,
        parse=_one_or_list,
        default_text="the search",
    )
    orders: list[int] | None = setting(
        None,
        "fixed state order n (no search over n)",
        flag="--n",
        panel=METHOD,
        type=int,
        parse=_one_or_list,
        default_text="the search",
    )
    stabilise: str = setting(
        "reflect",
        "reflect (eigenvalues of A outside the unit circle moved inside, B re-fitted) or off",
        flag="--stabilise",
        panel=METHOD,
    )

    def __post_init__(self) -> None:
        self.criterion = str(self.criterion).lower()
        check_choice(self.criterion, CRITERIA, "--criterion")
        check_choice(self.future_inputs, FUTURE_INPUTS, "--future-inputs")
        check_choice(self.stabilise, STABILISE, "--stabilise")
        for flag, values in (
            ("--lmax", [self.lmax]),
            ("--nmax", [self.nmax]),
            ("--k", [self.k]),
            ("--l", self.ls or []),
            ("--n", self.orders or []),
        ):
            for value in values:
                if value is not None and value < 1:
                    raise VslearnError(f"{flag} must be >= 1 (got {value})")

    def get_params(self) -> dict:
        """The settings (scikit-learn style), without anything learned."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def fit(self, u, y, episodes=None, *, input_names=None, output_names=None) -> CVASearch:
        with single_threaded_blas():
            return self._fit(prepare(u, y, episodes, input_names, output_names))

    def fit_data(self, data) -> CVASearch:
        """Search on prepared data: :func:`~vslearn.sysid.cva.prepare`'s (in memory) or a
        :class:`~vslearn.sysid.moments.StreamedSeries` (a table read chunk by chunk, out of
        core). The search reads nothing but their window moments, so both give one model."""
        with single_threaded_blas():
            return self._fit(data)

    def _fit(self, data) -> CVASearch:
        ls = list(self.ls) if self.ls is not None else list(range(1, self.lmax + 1))
        data.plan([(l, self.k or l) for l in ls])  # noqa: E741
        crit = self.criterion
        table: list[dict] = []
        tried: list[tuple[OrderPath, object]] = []
        chosen = None
        reason = f"reached l={ls[-1]}" if ls else "no l to try"

        def score(pf) -> float:
            return pf[0].per_window(pf[1], crit)

        for l in ls:  # noqa: E741
            try:
                path = OrderPath.compute(data, l, self.k or l, self.future_inputs)
            except InsufficientData:
                if not tried:
                    raise
                reason = f"too few windows for l={l}"
                break
            orders = [n for n in (self.orders or path.orders(self.nmax)) if n <= path.rank]
            if not orders:
                continue
            fits = [path.fit(n) for n in orders]
            for f in fits:
                table.append(
                    {
                        "l": l,
                        "n": f.n,
                        "log_det_R": f.log_det_R,
                        "aic": f.aic,
                        "bic": f.bic,
                        "n_windows": path.n_windows,
                        "n_windows_dropped": path.n_windows_dropped,
                    }
                )
            best = min(fits, key=lambda f: getattr(f, crit))
            tried.append((path, best))
            if not self.early_stop:
                continue
            if best.log_det_R < self.logdet_stop:
                chosen, reason = tried[-1], f"log|R| < {self.logdet_stop:g} at l={l}"
                break
            if len(tried) > 1 and score(tried[-1]) >= score(tried[-2]):
                chosen, reason = (
                    tried[-2],
                    f"{crit.upper()} per window stopped decreasing at l={l}",
                )
                break
        if not tried:
            raise VslearnError(
                f"no (l, n) could be fitted (orders {self.orders} exceed every rank)"
            )
        if chosen is None:
            chosen = min(tried, key=score)
        path, fit = chosen
        model = CVA(
            l=path.l,
            k=self.k,
            n=fit.n,
            nmax=self.nmax,
            criterion=crit,
            future_inputs=self.future_inputs,
            stabilise=self.stabilise,
        )
        self.best_ = model._set(data, path, fit, search=table, stabilise=self.stabilise)
        self.best_.info_["criterion"] = crit
        self.table_ = table
        self.path_ = [
            {
                "l": p.l,
                "n": f.n,
                "log_det_R": f.log_det_R,
                "aic": f.aic,
                "bic": f.bic,
                "n_windows": p.n_windows,
                # the criterion per window in the outputs' units (what is compared across l)
                "per_window": p.per_window(f, crit) + p.log_scale,
            }
            for p, f in tried
        ]
        self.stop_reason_ = reason
        return self

    @property
    def best_l_(self) -> int:
        return self.best_.state_projection_.shape[1] // (self.best_.m_ + self.best_.q_)

    @property
    def best_n_(self) -> int:
        return self.best_.n_

    def predict(self, u, y, episodes=None) -> np.ndarray:
        return self.best_.predict(u, y, episodes)

    def transform(self, u, y, episodes=None) -> np.ndarray:
        return self.best_.transform(u, y, episodes)

    def simulate(self, u, y0=None, episodes=None) -> np.ndarray:
        return self.best_.simulate(u, y0, episodes)
