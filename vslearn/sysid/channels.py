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


def mean_scale(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard deviation per column (scale 1 for a constant column)."""
    if x.shape[0] == 0:
        return np.zeros(x.shape[1]), np.ones(x.shape[1])
    mean = x.mean(axis=0)
    scale = x.std(axis=0)
    scale = np.where(scale > CONSTANT_RTOL * np.maximum(1.0, np.abs(mean)), scale, 1.0)
    return mean, scale


def screen(x: np.ndarray, names: list[str], group: str) -> list[ChannelProblem]:
    """Constant and duplicated columns of x (rows are valid samples)."""
    problems: list[ChannelProblem] = []
    if x.shape[1] == 0:
        return problems
    if x.shape[0] < 2:
        return [ChannelProblem(group, j, names[j], "constant") for j in range(x.shape[1])]
    mean = x.mean(axis=0)
    std = x.std(axis=0)
    constant = std <= CONSTANT_RTOL * np.maximum(1.0, np.abs(mean))
    for j in np.flatnonzero(constant):
        problems.append(ChannelProblem(group, int(j), names[j], "constant"))
    live = np.flatnonzero(~constant)
    if live.size > 1:
        z = (x[:, live] - mean[live]) / std[live]
        corr = np.abs(z.T @ z) / x.shape[0]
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
