"""Past/future windows that never span an episode boundary or a gap of missing samples.

A *run* is a stretch of consecutive valid rows (all inputs and outputs finite) within
one episode. A window of ``before`` past rows and ``after`` future rows around time t
(rows t-before .. t+after-1) is used only if it lies inside one run. Windows are read
straight out of a row-major data matrix: L consecutive rows of an (N, w) C-contiguous
array are one contiguous block of L*w numbers, so a Hankel row is a strided view and
the Gram matrix of all windows is a handful of BLAS calls, with no per-sample Python loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import as_strided

#: windows per chunk are chosen so one chunk holds about this many float64 numbers.
CHUNK_NUMBERS = 4_000_000


def episode_breaks(n_rows: int, episodes: np.ndarray | None) -> np.ndarray:
    """Boolean array: True where row i starts a new episode (a label change; row 0 always)."""
    brk = np.zeros(n_rows, dtype=bool)
    if n_rows:
        brk[0] = True
    if episodes is not None and n_rows > 1:
        ep = np.asarray(episodes)
        if ep.shape[0] != n_rows:
            raise ValueError(f"episodes has {ep.shape[0]} labels for {n_rows} rows")
        brk[1:] = ep[1:] != ep[:-1]
    return brk


def run_ids(valid: np.ndarray, breaks: np.ndarray) -> np.ndarray:
    """Label each valid row with its run number; invalid rows get -1."""
    start = breaks.copy()
    start[1:] |= ~valid[:-1]
    ids = np.cumsum(start) - 1
    ids[~valid] = -1
    return ids


def window_starts(ids: np.ndarray, before: int, after: int) -> np.ndarray:
    """Times t (row index) whose rows t-before .. t+after-1 all lie in one run."""
    n = ids.shape[0]
    if n < before + after or before + after == 0:
        return np.zeros(0, dtype=np.int64)
    t = np.arange(before, n - after + 1, dtype=np.int64)
    first = ids[t - before]
    last = ids[t + after - 1]
    return t[(first == last) & (first >= 0)]


@dataclass(frozen=True)
class WindowCount:
    used: int
    possible: int

    @property
    def dropped(self) -> int:
        return self.possible - self.used


def count_windows(
    ids: np.ndarray, breaks: np.ndarray, before: int, after: int, used: int | None = None
) -> WindowCount:
    """Windows used, and the windows the episodes would give if no sample were missing."""
    if used is None:
        used = window_starts(ids, before, after).size
    possible = window_starts(np.cumsum(breaks) - 1, before, after).size
    return WindowCount(used, possible)


@dataclass
class WindowStats:
    """What CVA needs of the data at one (before, after): the windows used, the windows the
    episodes would give without gaps, and the sum and Gram matrix of the used windows.
    Sums over disjoint sets of windows add up, so chunks of a table are summed."""

    used: int
    possible: int
    total: np.ndarray
    gram: np.ndarray

    def __add__(self, other: WindowStats) -> WindowStats:
        return WindowStats(
            self.used + other.used,
            self.possible + other.possible,
            self.total + other.total,
            self.gram + other.gram,
        )

    @property
    def count(self) -> WindowCount:
        return WindowCount(self.used, self.possible)

    @classmethod
    def empty(cls, d: int) -> WindowStats:
        """No window of dimension d (what a sum starts from)."""
        return cls(0, 0, np.zeros(d), np.zeros((d, d)))


def window_stats(
    x: np.ndarray,
    ids: np.ndarray,
    breaks: np.ndarray,
    before: int,
    after: int,
    last_from: int = 0,
) -> WindowStats:
    """:class:`WindowStats` of the windows of x whose last row is at index >= ``last_from``
    (a chunk read with ``last_from`` rows carried over from the previous one counts each
    window that straddles the boundary once, in the chunk that holds its last row)."""
    starts = window_starts(ids, before, after)
    starts = starts[starts + after - 1 >= last_from]
    possible = window_starts(np.cumsum(breaks) - 1, before, after)
    possible = possible[possible + after - 1 >= last_from]
    total, gram = window_moments(x, starts, before, after)
    return WindowStats(int(starts.size), int(possible.size), total, gram)


def hankel_view(x: np.ndarray, length: int) -> np.ndarray:
    """Zero-copy (N-length+1, length*w) view: row j = rows j .. j+length-1 of x, flattened."""
    x = np.ascontiguousarray(x)
    n, w = x.shape
    rows = n - length + 1
    return as_strided(
        x, shape=(max(rows, 0), length * w), strides=(w * x.itemsize, x.itemsize), writeable=False
    )


def window_moments(
    x: np.ndarray, starts: np.ndarray, before: int, after: int
) -> tuple[np.ndarray, np.ndarray]:
    """Sum and Gram matrix of the flattened windows x[t-before : t+after] for t in starts.

    Flattened index = r * w + c, with r the row offset in the window (0 is t-before) and c
    the column of x. The Gram matrix of stacked (Hankel) windows is block-Toeplitz up to
    edge terms: block (i, i+h) = sum over window starts s of x(s+i) x(s+i+h)^T, which is
    the lag-h product summed over the starts, corrected by the few products at the head
    and tail of each stretch of consecutive starts. So the cost is one pass of L lagged
    products (N L w^2) instead of N (L w)^2 for the stacked matrix, L = before + after.
    """
    length = before + after
    n, w = x.shape
    d = length * w
    s0 = np.asarray(starts, dtype=np.int64) - before
    if s0.size == 0:
        return np.zeros(d), np.zeros((d, d))
    cut = np.flatnonzero(np.diff(s0) != 1)
    a = s0[np.r_[0, cut + 1]]  # first start of each stretch of consecutive starts
    e = s0[np.r_[cut, s0.size - 1]]  # last start
    marks = np.zeros(n + 1)
    np.add.at(marks, a, 1.0)
    np.add.at(marks, e + 1, -1.0)
    rows = n - length + 1
    mask = np.cumsum(marks)[:rows] > 0.5
    xmt = np.empty((w, rows))  # x(s) for the window starts s, zero elsewhere, transposed
    np.multiply(x[:rows].T, mask, out=xmt)
    lag = np.empty((w, d))  # lag[:, h*w:(h+1)*w] = sum over starts s of x(s) x(s+h)^T
    for h in range(length):
        lag[:, h * w : (h + 1) * w] = xmt @ x[h : h + rows]
    first = xmt.sum(axis=1)
    gram = np.zeros((length, w, length, w))
    total = np.zeros((length, w))
    total[0] = first
    if length > 1:
        offsets = np.arange(length - 1)[:, None]
        head = x[a[None, :] + offsets]  # (L-1, stretches, w): rows a .. a+L-2
        tail = x[e[None, :] + 1 + offsets]  # rows e+1 .. e+L-1 (the last window's end)
        total[1:] = first + np.cumsum(tail.sum(axis=1) - head.sum(axis=1), axis=0)
    for h in range(length):
        block0 = lag[:, h * w : (h + 1) * w]
        m = length - 1 - h
        if m > 0:
            hp = np.matmul(head[:m].transpose(0, 2, 1), head[h : h + m])
            tp = np.matmul(tail[:m].transpose(0, 2, 1), tail[h : h + m])
            corr = np.cumsum(tp - hp, axis=0)
        for i in range(length - h):
            block = block0 if i == 0 else block0 + corr[i - 1]
            gram[i, :, i + h, :] = block
            if h:
                gram[i + h, :, i, :] = block.T
    return total.reshape(d), gram.reshape(d, d)


def window_moments_direct(
    x: np.ndarray, starts: np.ndarray, before: int, after: int
) -> tuple[np.ndarray, np.ndarray]:
    """Reference for :func:`window_moments`: the Gram of the explicitly stacked windows."""
    length = before + after
    h = hankel_view(x, length)
    d = h.shape[1]
    total = np.zeros(d)
    gram = np.zeros((d, d))
    first = np.asarray(starts, dtype=np.int64) - before
    chunk = max(256, CHUNK_NUMBERS // max(d, 1))
    for a in range(0, first.size, chunk):
        z = h[first[a : a + chunk]]
        gram += z.T @ z
        total += z.sum(axis=0)
    return total, gram


def window_matrix(x: np.ndarray, starts: np.ndarray, before: int, after: int) -> np.ndarray:
    """The flattened windows as a (len(starts), (before+after)*w) array (for prediction)."""
    h = hankel_view(x, before + after)
    return h[starts - before]
