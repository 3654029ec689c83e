"""Tabular Q-learning, the paper's eq. (7), online and as vectorised replay sweeps.

    Q(x, u) <- (1 - alpha) Q(x, u) + alpha (r + gamma max_u' Q(x', u'))

The learning rate decays per state-action pair with its number of updates,
alpha = max(alpha_min, alpha0 / (1 + visits / alpha_tau)); the default (alpha0 = 1,
alpha_tau = 1, alpha_min = 0.01) makes Q(x, u) the running average of its targets, which
is steadier on the aliased states of the task than a rate that starts lower (docs/learning.md
gives the figures). Exploration is epsilon-greedy with epsilon decaying linearly over a
phase, or semi-uniform as in the paper's section 6.2 (a random action with a fixed
probability, 20 % there, the greedy one otherwise).

Actions are held until the discrete state changes (at most ``hold_max`` steps), as in Asada
et al.'s vision-based RL ("state-action deviation"): at 10 Hz one step rarely leaves a
coarse bin, so per-step Q values of all actions would be nearly equal. A held action of k
steps is one transition with the discounted reward sum and discount gamma**k (SMDP form of
eq. (7)); ``td_targets`` takes a per-transition discount for that.

Eligibility for the sparse rewards of the task (+1 only at the pass or the goal): after each
episode its transitions are replayed backwards with lambda-returns (Peng's Q(lambda)),
G_t = r_t + gamma ((1 - lambda) max_u Q(x_t+1, u) + lambda G_t+1), so one success updates the
whole approach to it, and aliased states (coarse bins of a partially observed world) are
valued by what actually followed rather than only by a max over their neighbours.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np

from vslearn.actions import N_ACTIONS
from vslearn.config import ADVANCED, setting
from vslearn.errors import VslearnError

EXPLORATION = ("epsilon-greedy", "semi-uniform")


@dataclass
class Schedule:
    """Learning rate, discount and exploration; stored in policy.json."""

    gamma: float = setting(0.95, "discount factor", flag="--gamma", panel=f"{ADVANCED}: method")
    alpha0: float = 1.0
    alpha_min: float = 0.01
    alpha_tau: float = 1.0  # with alpha0 = 1: alpha = 1 / (1 + visits), a sample average
    alpha_log: float = 1.0  # step of a replay sweep (its targets are already averaged)
    exploration: str = setting(
        "epsilon-greedy",
        "epsilon-greedy (decaying) or semi-uniform (fixed --epsilon)",
        flag="--exploration",
        panel=f"{ADVANCED}: exploration",
    )
    epsilon0: float = setting(
        0.3,
        "initial (epsilon-greedy) or fixed (semi-uniform) exploration probability",
        flag="--epsilon",
        panel=f"{ADVANCED}: exploration",
    )
    epsilon_min: float = 0.02
    replay_backward: bool = True  # replay each finished episode backwards (sparse rewards)
    lam: float = 0.95  # lambda of the backward replay's returns (Peng's Q(lambda)); 0 = eq. (7)
    hold_max: int = 10  # an action is held until the discrete state changes, at most this long
    shaping: float | None = setting(
        0.3,
        "weight of the potential-based reward shaping from the image features (the ball in "
        "line with the goal or the shooter, and near); 0 = the paper's rewards only",
        flag="--shaping",
        panel=f"{ADVANCED}: method",
        default_text="0.3, or the --init-policy's",
    )  # None: not set yet (a TrainConfig fills it: the default, or a warm start's own)

    def __post_init__(self) -> None:
        if self.exploration not in EXPLORATION:
            raise VslearnError(
                f"unknown exploration {self.exploration!r} (use {', '.join(EXPLORATION)})"
            )
        if not 0.0 <= self.gamma < 1.0:
            raise VslearnError(f"gamma must be in [0, 1), got {self.gamma}")
        if not 0.0 <= self.lam <= 1.0:
            raise VslearnError(f"lambda must be in [0, 1], got {self.lam}")
        if not 0.0 < self.alpha_log <= 1.0:
            raise VslearnError(f"alpha_log must be in (0, 1], got {self.alpha_log}")
        if not (0.0 < self.alpha_min <= self.alpha0 <= 1.0):
            raise VslearnError("need 0 < alpha_min <= alpha0 <= 1")
        if self.shaping is not None and not self.shaping >= 0.0:
            raise VslearnError(f"shaping must be >= 0, got {self.shaping}")

    def alpha(self, visits: np.ndarray | int) -> np.ndarray | float:
        return np.maximum(self.alpha_min, self.alpha0 / (1.0 + np.asarray(visits) / self.alpha_tau))

    def epsilon(self, progress: float) -> float:
        """Exploration probability at ``progress`` in [0, 1] of a learning phase."""
        if self.exploration == "semi-uniform":
            return self.epsilon0
        p = min(max(progress, 0.0), 1.0)
        return self.epsilon0 + (self.epsilon_min - self.epsilon0) * p

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict) -> Schedule:
        names = {f.name for f in fields(cls)}
        kw = {k: v for k, v in data.items() if k in names}
        kw.setdefault("shaping", 0.0)  # written before shaping existed: the paper's rewards
        return cls(**kw)


class QTable:
    """Q values and update counts of one state space, actions on the last axis.

    With ``tilings`` T > 1 (tile coding, :mod:`vslearn.rl.discretise`) the table stacks T
    tilings of ``n_states`` rows each; a state is a tuple of its T codes (a batch: (N, T)
    codes) and Q(x, u) is the mean of its T rows. An update moves each of the T rows towards
    the target as a tabular row would (each tiling is a sample average of the targets of the
    states in its bin): an averager in the sense of Gordon (1995), so replay sweeps stay a
    contraction and converge, which a least-squares fit of the T rows together need not.
    """

    def __init__(
        self,
        n_states: int,
        n_actions: int = N_ACTIONS,
        q: np.ndarray | None = None,
        tilings: int = 1,
    ):
        self.tilings = max(int(tilings), 1)
        shape = (n_states * self.tilings, n_actions)
        self.q = np.zeros(shape) if q is None else np.array(q, dtype=np.float64)
        self.visits = np.zeros(self.q.shape, dtype=np.int64)
        if self.q.shape[0] % self.tilings:
            raise VslearnError(f"a Q table of {self.q.shape[0]} rows has no {self.tilings} tilings")

    @property
    def n_states(self) -> int:
        """States per tiling (the discretiser's count)."""
        return self.q.shape[0] // self.tilings

    def flat_rows(self, s) -> np.ndarray:
        """The table rows of a state (an int, or T codes) or of a batch ((N,) or (N, T))."""
        s = np.asarray(s, dtype=np.int64)
        if self.tilings == 1:
            return s
        return s + self.n_states * np.arange(self.tilings)

    def rows(self, s) -> np.ndarray:
        """Q over the actions of a state, (A,), or of a batch of states, (N, A)."""
        if self.tilings == 1:
            return self.q[s]
        return self.q[self.flat_rows(s)].mean(axis=-2)

    def value(self, s) -> np.ndarray | float:
        return self.rows(s).max(axis=-1)

    def counts(self, s) -> np.ndarray:
        """Updates per action of a state or a batch (with tilings: the mean over them)."""
        if self.tilings == 1:
            return self.visits[s]
        return self.visits[self.flat_rows(s)].mean(axis=-2)

    def greedy(self, s, rng: np.random.Generator | None = None) -> int:
        """argmax_u Q(s, u); ties broken at random with ``rng`` (lowest index without)."""
        row = self.rows(s)
        if rng is None:
            return int(np.argmax(row))
        best = np.flatnonzero(row == row.max())
        return int(best[0] if len(best) == 1 else best[rng.integers(len(best))])

    def act(self, s, rng: np.random.Generator, epsilon: float) -> int:
        if rng.random() < epsilon:
            return int(rng.integers(self.q.shape[1]))
        return self.greedy(s, rng)

    def update(self, s, a: int, target: float, schedule: Schedule) -> None:
        """Eq. (7) with target = r + gamma max_u' Q(x', u') computed by the caller."""
        if self.tilings == 1:
            alpha = float(schedule.alpha(self.visits[s, a]))
            self.q[s, a] += alpha * (target - self.q[s, a])
            self.visits[s, a] += 1
            return
        r = self.flat_rows(s)
        self.q[r, a] += schedule.alpha(self.visits[r, a]) * (target - self.q[r, a])
        self.visits[r, a] += 1


def td_targets(rewards, next_values, terminal, gamma) -> np.ndarray:
    """r + gamma max Q(x') (0 after a terminal transition); ``gamma`` may be per transition."""
    return np.asarray(rewards) + np.asarray(gamma) * np.where(terminal, 0.0, next_values)


def batch_update(
    table: QTable,
    S: np.ndarray,
    A: np.ndarray,
    targets: np.ndarray,
    schedule: Schedule,
    min_count: int = 1,
) -> int:
    """One synchronous replay sweep of eq. (7) over a batch of logged transitions.

    Every transition's target is computed from the same Q (before the sweep); the targets of
    one (x, u) are averaged, and Q(x, u) moves by ``alpha_log`` towards that mean. Repeated
    sweeps (alpha_log = 1) are fitted Q iteration on the table: they converge to the optimal Q of the logged
    (empirical) MDP. Returns the number of transitions used (the Q updates of the sweep).

    On a warm-started table (a prior) this is safe policy improvement in the manner of SPIBB
    (Laroche et al. 2019) with the prior's greedy policy as the baseline: pairs with fewer than
    ``min_count`` transitions keep the prior value, and in a state with logged rows such an
    unsupported action may not become greedy unless the prior chose it. (Without that second
    rule a harder target world lowers every supported value while the unsupported ones keep
    their simulation optimism, and the greedy choice drifts to actions the data never tried.)
    With tilings every transition counts once in each tiling's row, and the restriction
    applies row by row.
    """
    n_actions = table.q.shape[1]
    rows = table.flat_rows(S)
    if rows.ndim == 2:  # tilings: every transition updates one row of each tiling
        A = np.repeat(np.asarray(A, dtype=np.int64), rows.shape[1])
        targets = np.repeat(np.asarray(targets, dtype=np.float64), rows.shape[1])
    flat = rows.reshape(-1) * n_actions + np.asarray(A, dtype=np.int64)
    size = table.q.size
    counts = np.bincount(flat, minlength=size)
    sums = np.bincount(flat, weights=targets, minlength=size)
    prior_n = getattr(table, "prior_n", None)
    hit = counts >= (max(1, int(min_count)) if prior_n is not None else 1)
    qf = table.q.reshape(-1)
    vf = table.visits.reshape(-1)
    alpha = schedule.alpha_log
    target_mean = sums[hit] / counts[hit]
    if prior_n is not None:  # warm-started: the prior (simulation) Q weighs as its visit count
        pn = prior_n.reshape(-1)[hit]
        target_mean = (pn * table.prior_q.reshape(-1)[hit] + sums[hit]) / (pn + counts[hit])
    qf[hit] += alpha * (target_mean - qf[hit])
    vf[hit] += 1
    if prior_n is not None and min_count > 1:
        _restrict_to_supported(table, counts.reshape(table.q.shape), int(min_count))
    return len(rows)


def _restrict_to_supported(table: QTable, counts: np.ndarray, min_count: int) -> None:
    """In states with logged rows, lower each action with fewer than ``min_count`` of them
    that is not one of the prior's greedy actions just below the best allowed action, so it
    is never the greedy choice there."""
    prior = table.prior_q
    allowed = (counts >= min_count) | (prior >= prior.max(axis=1, keepdims=True))
    seen = counts.sum(axis=1, keepdims=True) > 0
    q = table.q
    best = np.where(allowed, q, -np.inf).max(axis=1, keepdims=True)
    lowered = best - 1e-9 * (1.0 + np.abs(best))
    blocked = ~allowed & seen & (q >= lowered)
    q[blocked] = np.broadcast_to(lowered, q.shape)[blocked]
