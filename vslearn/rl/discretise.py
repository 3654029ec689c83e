"""Discrete states for tabular Q: per-dimension bins over the first CVA state components.

A module reads a few targets (e.g. the shooter's ``ball`` and ``goal`` models). Of each target's
state vector s(t) it uses the first ``dims`` components (CVA orders them by canonical
correlation with the future, so the first ones are the most predictive), cuts each into
``bins`` intervals and combines them mixed-radix into one code per target, plus the "target
lost" codes. The module's state index is the mixed-radix combination of its targets' codes,
so a module with targets of b**d + L codes each has prod(b**d + L) states.

"Lost" is one code (``lost_codes=1``) or three (``lost_codes=3``, the default of ``train``):
not seen yet in this episode, and lost after last being seen on the low or the high side of
the image column (:class:`vslearn.rl.estimator.StateEstimator`). A robot that lost the ball to its
left should turn left; one shared "lost" code cannot tell it so. The side comes in the states
dict under :func:`side_key` of the target (an int per step, an (N,) array per batch).

Edges come from data quantiles by default (every bin holds about the same share of the
visited states, so no bin is wasted on rare extremes); ``method="uniform"`` spaces them evenly
between the 1st and 99th percentiles.

**Tilings** (tile coding, Sutton and Barto 2018, 9.5.4): ``tilings`` T > 1 discretisers of the
same layout whose edges are shifted by a fraction of a bin, in the quantile levels (or the
uniform grid): component c of tiling t by ((t * k_c) mod T) / T of a bin, taken into
[-1/2, 1/2), with k_c the c-th odd number coprime to T (1, 3, 5, 7, ... for T a power of 2):
the asymmetric displacements that keep the tilings from moving in step along a diagonal, and
each component takes every shift once. Tiling 0 is the plain bins; the count of bins is the
same in every tiling. A state then falls in one bin of every tiling; a tile-coded Q table
(:class:`vslearn.rl.qlearning.QTable` with ``tilings``) averages them, so it resolves T times
finer than one tiling while every update still generalises over a whole bin.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass

import numpy as np

from vslearn.errors import VslearnError

METHODS = ("quantile", "uniform")
LOST_CODES = (1, 3)


def side_key(key: str) -> str:
    """The states-dict key of a target's last-seen side (0 unseen, 1 low, 2 high)."""
    return f"{key}#side"


@dataclass
class TargetBins:
    """Bins of one target's state: ``edges[d]`` are the inner edges of component d, padded
    with +inf when components have different numbers of bins."""

    key: str
    edges: np.ndarray  # (dims, max bins - 1)
    lost_codes: int = 1  # 1: one "lost" code; 3: unseen / lost low side / lost high side

    def __post_init__(self):
        if self.lost_codes not in LOST_CODES:
            raise VslearnError(f"{self.key}: lost_codes must be 1 or 3, got {self.lost_codes}")

    @property
    def dims(self) -> int:
        return int(self.edges.shape[0])

    @property
    def bins_per_dim(self) -> list[int]:
        return [int(np.isfinite(e).sum()) + 1 for e in self.edges]

    @property
    def bins(self) -> int | list[int]:
        b = self.bins_per_dim
        return b[0] if len(set(b)) == 1 else b

    @property
    def codes(self) -> int:
        return int(np.prod(self.bins_per_dim)) + self.lost_codes  # the last ones are "lost"

    @property
    def lost_code(self) -> int:
        """The first "lost" code (the only one with ``lost_codes=1``)."""
        return self.codes - self.lost_codes

    def lost_code_of(self, side) -> np.ndarray | int:
        """The lost code for a last-seen side (0 unseen, 1 low, 2 high; None: unseen)."""
        side = np.asarray(0 if side is None else side, dtype=np.int64)
        return self.lost_code + np.clip(side, 0, self.lost_codes - 1)

    def _scalars(self) -> tuple:
        """(edges per component as lists of floats, bins per component, codes, first lost
        code) for the one-state path, rebuilt when ``edges`` is replaced (never changed in
        place) or an edge is NaN (None then: the one-state path uses ``code``)."""
        cache = self.__dict__.get("_scalar_cache")
        if cache is None or cache[0] is not self.edges or cache[1] != self.lost_codes:
            edges = self.edges
            per = self.bins_per_dim
            codes = int(np.prod(per)) + self.lost_codes
            lists = None if np.isnan(edges).any() else [e.tolist() for e in edges]
            cache = (edges, self.lost_codes, lists, per, codes, codes - self.lost_codes)
            self.__dict__["_scalar_cache"] = cache
        return cache

    @property
    def codes_one(self) -> int:
        """``codes`` of the one-state path (cached with the edges)."""
        return self._scalars()[4]

    def lost_code_one(self, side) -> int:
        """``lost_code_of`` for one side (an int, or None: unseen)."""
        _, lost_codes, _, _, _, lost = self._scalars()
        if side is None:
            return lost
        return lost + min(max(int(side), 0), lost_codes - 1)

    def code_one(self, state) -> int:
        """``code`` of one state vector (the first lost code when it is not finite).

        ``bisect_right`` on the finite edges (+inf pads) gives the index of
        ``np.searchsorted(..., side="right")``: the comparisons are the same IEEE ones."""
        _, _, lists, per, _, lost = self._scalars()
        dims = len(per)
        if (
            lists is None
            or not isinstance(state, np.ndarray)
            or state.ndim != 1
            or state.dtype != np.float64
        ):
            return int(self.code(np.asarray(state)[None, :])[0])
        if state.shape[0] < dims:
            raise VslearnError(
                f"{self.key}: state has {state.shape[0]} components, the bins need {dims}"
            )
        x = state[:dims].tolist()
        code = 0
        for d in range(dims):
            v = x[d]
            if not math.isfinite(v):
                return lost
            b = per[d]
            code = code * b + min(bisect_right(lists[d], v), b - 1)
        return code

    def code(self, states: np.ndarray, sides=None) -> np.ndarray:
        """(N, n) states (NaN rows = lost) and (N,) last-seen sides -> (N,) codes."""
        states = np.atleast_2d(np.asarray(states, dtype=np.float64))
        if states.shape[1] < self.dims:
            raise VslearnError(
                f"{self.key}: state has {states.shape[1]} components, the bins need {self.dims}"
            )
        x = states[:, : self.dims]
        lost = ~np.all(np.isfinite(x), axis=1)
        code = np.zeros(len(x), dtype=np.int64)
        for d, b in enumerate(self.bins_per_dim):
            idx = np.searchsorted(self.edges[d], np.where(lost, 0.0, x[:, d]), side="right")
            code = code * b + np.minimum(idx, b - 1)
        code[lost] = np.broadcast_to(self.lost_code_of(sides), code.shape)[lost]
        return code


def bins_list(bins, dims: int) -> list[int]:
    """``bins`` as one count per component: an int for all, or a list (the last one repeats)."""
    b = [int(bins)] if np.isscalar(bins) else [int(v) for v in bins]
    if not b or min(b) < 1:
        raise VslearnError(f"bins must be >= 1, got {bins}")
    return (b + [b[-1]] * dims)[:dims]


def tile_shifts(tilings: int, tiling: int, dims: int, first: int = 0) -> np.ndarray:
    """The shift of each of ``dims`` components (numbered from ``first`` across a module's
    targets) in ``tiling`` of ``tilings``, as a fraction of a bin in [-1/2, 1/2): centred, so
    the edges of all tilings together spread evenly from half a bin above the lowest edge's
    level to half a bin below the highest (only the outer half bins stay coarse)."""
    T = max(int(tilings), 1)
    strides = [k for k in range(1, 2 * (first + dims) * T + 2, 2) if math.gcd(k, T) == 1]
    stride = np.array(strides[first : first + dims], dtype=np.int64)
    f = ((int(tiling) * stride) % T) / T
    return np.where(f >= 0.5, f - 1.0, f)


def bins_for_column(bins, dims: int, column: int | None) -> list[int]:
    """Counts per component, with the image column's count on the component that carries it.

    ``bins`` lists counts in the order (distance, image column, further components): the
    count at position 1 is the column's. CVA orders components by canonical correlation, and
    which one carries the column depends on the models (with the input ``u_turn`` the column
    is the most predictable, component 0), so the count at position 1 goes to component
    ``column`` and that component's count to position 1. A swap: applied twice, it gives the
    counts back. ``column`` None (or 1, or not among the first ``dims``): ``bins`` as given."""
    if column is None or dims < 2 or column == 1 or not 0 <= column < dims:
        return bins
    per = bins_list(bins, dims)
    per[1], per[column] = per[column], per[1]
    return per


def fit_edges(
    samples: np.ndarray, dims: int, bins, method: str = "quantile", shift=0.0
) -> np.ndarray:
    """Inner edges (dims, max bins - 1) of the first ``dims`` components from finite rows.

    ``bins`` is a count for every component or a list of counts (the last one repeats).
    ``shift`` (per component, a fraction of a bin in [-1/2, 1/2)) moves every inner edge by
    that much of a bin (tilings); the count of bins stays, the outer bins widen or narrow.
    """
    if method not in METHODS:
        raise VslearnError(f"unknown binning method {method!r} (use {', '.join(METHODS)})")
    if dims < 0:
        raise VslearnError(f"dims must be >= 0, got {dims}")
    per_dim = bins_list(bins, dims)
    width = max(per_dim, default=1) - 1
    samples = np.atleast_2d(np.asarray(samples, dtype=np.float64))
    x = samples[:, :dims]
    x = x[np.all(np.isfinite(x), axis=1)]
    if dims and len(x) < max(per_dim):
        raise VslearnError(f"only {len(x)} visible samples to place {max(per_dim)} bins")
    shift = np.broadcast_to(np.asarray(shift, dtype=np.float64), (dims,))
    edges = np.full((dims, width), np.inf)
    for d, b in enumerate(per_dim):
        if b < 2:
            continue
        step = shift[d] / b  # 0 for tiling 0: exactly the plain bins
        if method == "quantile":
            edges[d, : b - 1] = np.quantile(x[:, d], np.linspace(0.0, 1.0, b + 1)[1:-1] + step)
        else:
            lo, hi = np.percentile(x[:, d], [1, 99])
            edges[d, : b - 1] = np.linspace(lo, hi, b + 1)[1:-1] + (hi - lo) * step
    return edges


@dataclass
class Discretiser:
    """The state index of one module from the states of its targets."""

    targets: list[TargetBins]

    @property
    def keys(self) -> list[str]:
        return [t.key for t in self.targets]

    @property
    def n_states(self) -> int:
        return int(np.prod([t.codes for t in self.targets])) if self.targets else 1

    def index(self, states: dict[str, np.ndarray]) -> np.ndarray:
        """Batch: dict key -> (N, n) states (NaN rows lost) -> (N,) state indices."""
        out = None
        for t in self.targets:
            code = t.code(states[t.key], states.get(side_key(t.key)))
            out = code if out is None else out * t.codes + code
        return out if out is not None else np.zeros(1, dtype=np.int64)

    def index_one(self, states: dict[str, np.ndarray | None]) -> int:
        """One step: dict key -> state vector or None (lost) -> state index.

        In scalars (what ``index`` gives for one row): a state that is not None but not
        finite in the binned components takes the first lost code, as a row of ``index``
        without sides."""
        index = 0
        for t in self.targets:
            s = states.get(t.key)
            if s is None:
                code = t.lost_code_one(states.get(side_key(t.key)))
            else:
                code = t.code_one(s)
            index = index * t.codes_one + code
        return index

    def to_json(self) -> list[dict]:
        return [
            {"model": t.key, "dims": t.dims, "bins": t.bins, "lost_codes": t.lost_codes}
            for t in self.targets
        ]


def fit_discretiser(
    samples: dict[str, np.ndarray],
    keys: list[str],
    dims: int,
    bins,
    method: str = "quantile",
    lost_codes: int = 1,
) -> Discretiser:
    """Bins for ``keys`` from sample states (dict key -> (N, n), NaN rows ignored)."""
    targets = []
    for key in keys:
        x = np.atleast_2d(samples[key])
        d = min(dims, x.shape[1])
        targets.append(TargetBins(key, fit_edges(x, d, bins, method), lost_codes))
    return Discretiser(targets)
