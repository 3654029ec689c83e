"""Per-channel scaling and the degenerate-channel rule.

Every input and output channel is centred and divided by its standard deviation over the
valid rows, so that Sigma_pp and Sigma_ff are well conditioned whatever the units (pixels,
pixel areas, volts). A channel that carries no information breaks CVA:

* *constant*: standard deviation <= 1e-10 * max(1, |mean|) over the valid rows;
* *duplicated*: |correlation| >= 1 - 1e-10 with an earlier channel of the same group
  (inputs or outputs): an exact copy, a negated or an affinely rescaled copy.

The rule (documented in docs/identify.md): the estimator raises
:class:`DegenerateChannelError` naming the channels (a clear error, exit 2 on the CLI);
the features mode of ``vslearn identify`` instead drops them with a warning before
fitting, keeping the first of duplicated channels, because there the columns are fixed by
the contract and e.g. a goal corner pinned at the image border is constant by geometry.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vslearn.errors import VslearnError

CONSTANT_RTOL = 1e-10
DUPLICATE_TOL = 1e-10


class DegenerateChannelError(VslearnError):
    """A constant or duplicated input/output channel."""

    def __init__(self, problems: list[ChannelProblem]):
        self.problems = problems
        super().__init__("; ".join(p.describe() for p in problems))


@dataclass(frozen=True)
class ChannelProblem:
    group: str  # "input" or "output"
    index: int
    name: str
    kind: str  # "constant" or "duplicate"
    of: str | None = None  # the channel it duplicates

    def describe(self) -> str:
        if self.kind == "constant":
            return f"{self.group} column {self.name!r} is constant"
        return f"{self.group} column {self.name!r} duplicates {self.of!r}"


@dataclass
class ChannelMoments:
    """Count, mean and centred co-moment sum M2 = sum (x - mean)(x - mean)^T of the valid rows.

    Chunks merge exactly (Chan et al.'s pairwise update), without the cancellation of a
    raw sum of squares, so a constant column stays exactly constant however the rows are
    split: what lets the out-of-core path screen and scale like the in-memory one.
    """

    n: int
    mean: np.ndarray
    m2: np.ndarray

    @classmethod
    def of(cls, x: np.ndarray) -> ChannelMoments:
        if x.shape[0] == 0:
            return cls(0, np.zeros(x.shape[1]), np.zeros((x.shape[1], x.shape[1])))
        mean = x.mean(axis=0)
        d = x - mean
        return cls(int(x.shape[0]), mean, d.T @ d)

    def merge(self, other: ChannelMoments) -> ChannelMoments:
        if other.n == 0:
            return self
        if self.n == 0:
            return other
        n = self.n + other.n
        delta = other.mean - self.mean
        mean = self.mean + delta * (other.n / n)
        m2 = self.m2 + other.m2 + np.outer(delta, delta) * (self.n * other.n / n)
        return ChannelMoments(n, mean, m2)

    def select(self, columns) -> ChannelMoments:
        ix = np.asarray(columns, dtype=np.int64)
        return ChannelMoments(self.n, self.mean[ix], self.m2[np.ix_(ix, ix)])

    @property
    def std(self) -> np.ndarray:
        if self.n == 0:
            return np.zeros(self.mean.size)
        return np.sqrt(np.maximum(np.diag(self.m2), 0.0) / self.n)

    def mean_scale(self) -> tuple[np.ndarray, np.ndarray]:
        """Mean and standard deviation per column (scale 1 for a constant column)."""
        if self.n == 0:
            return np.zeros(self.mean.size), np.ones(self.mean.size)
        std = self.std
        scale = np.where(std > CONSTANT_RTOL * np.maximum(1.0, np.abs(self.mean)), std, 1.0)
        return self.mean, scale

    def screen(self, names: list[str], group: str) -> list[ChannelProblem]:
        """Constant and duplicated columns (:func:`screen`'s rule)."""
        problems: list[ChannelProblem] = []
        width = self.mean.size
        if width == 0:
            return problems
        if self.n < 2:
            return [ChannelProblem(group, j, names[j], "constant") for j in range(width)]
        std = self.std
        constant = std <= CONSTANT_RTOL * np.maximum(1.0, np.abs(self.mean))
        for j in np.flatnonzero(constant):
            problems.append(ChannelProblem(group, int(j), names[j], "constant"))
        live = np.flatnonzero(~constant)
        if live.size > 1:
            d = np.sqrt(np.diag(self.m2)[live])
            corr = np.abs(self.m2[np.ix_(live, live)]) / np.outer(d, d)
            seen: set[int] = set()
            for a in range(live.size):
                if a in seen:
                    continue
                for b in range(a + 1, live.size):
                    if b not in seen and corr[a, b] >= 1.0 - DUPLICATE_TOL:
                        seen.add(b)
                        problems.append(
                            ChannelProblem(
                                group, int(live[b]), names[live[b]], "duplicate", names[live[a]]
                            )
                        )
        return sorted(problems, key=lambda p: p.index)


def mean_scale(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard deviation per column (scale 1 for a constant column)."""
    return ChannelMoments.of(x).mean_scale()


def screen(x: np.ndarray, names: list[str], group: str) -> list[ChannelProblem]:
    """Constant and duplicated columns of x (rows are valid samples)."""
    return ChannelMoments.of(x).screen(names, group)
