"""Modular reinforcement learning (the paper's section 5.2).

Each robot has one module per sub-task, each with its own state (a few CVA states) and reward:

- passer: ``pass`` on (ball, shooter): +1 when the ball reaches the shooter, -0.3 on collision;
- shooter: ``shoot`` on (ball, goal): +1 on a goal; ``avoid`` on (passer): -0.3 on collision.

Each module is first learned alone (its own Q table). The composite state x (all modules'
states together) is then split into *no-more-learning* areas X_i, where module i's behaviour
applies as it is, and the *re-learning* area X_rl, where modules compete:

- **Kernel states** of module i are the states where its choice of action matters most: of the
  states sampled in its learning scenario, those whose spread of Q over actions,
  max_u Q_i - min_u Q_i, is in the top ``kernel_fraction`` (20 %) and at least
  ``min_spread`` (10 %) of the module's largest |reward| (so ``avoid`` does not take over
  where its Q rows are flat, i.e. no collision threatens). Their mean m_i and
  covariance S_i define the Mahalanobis distance d_i(x) = sqrt((x_i - m_i)' S_i^-1 (x_i - m_i))
  on module i's continuous state x_i (the components that are binned); when some of the
  module's targets are lost, on the visible ones (the kernel's marginal); none visible gives
  d_i = inf.
- Module i is *near* when d_i <= tau_i, with tau_i^2 the chi-square ``coverage`` (90 %) quantile
  for as many degrees of freedom as components used (most of a Gaussian cloud falls inside),
  and its Q row at the state itself spreads by at least the kernel's ``gate`` (the train
  config's ``area_min_spread``, 0.5, times its largest |reward|): a Gaussian around the kernel
  states is broad, and without the gate ``avoid`` took over where its choice barely matters.
- x is in X_rl when two or more modules are near (their behaviours compete), in X_i when only
  module i is near, and otherwise in X_0, the task module's (``shoot``: no other behaviour
  has a claim there). An earlier rule, "the module with the smallest d_i / tau_i", handed
  half of the shoot scenario's steps to ``avoid`` and cut shooting from 0.26 to 0.18.

In X_i the robot acts greedily with Q_i and nothing is updated. In X_rl it learns a composite
Q over the product of the module states, initialised to sum_i Q_i (so it starts from the
modules' joint preference), with the robot's full reward; the value of a next state in X_i
is max_u Q_i there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from vslearn.actions import N_ACTIONS
from vslearn.errors import VslearnError
from vslearn.rl.discretise import Discretiser
from vslearn.rl.qlearning import QTable

RELEARN = -1


@dataclass(frozen=True)
class ModuleSpec:
    """One sub-task: the targets whose states it reads, its rewards, where it is learned."""

    name: str
    targets: tuple[str, ...]
    rewards: tuple[tuple[str, float], ...]  # (event, reward)
    scenario: str
    success: str | None  # the event that counts as success (None: success = no penalty event)

    def reward(self, events, logged: float = 0.0) -> float:
        """The module's reward of a step's events (and, for a module rewarded by the logged
        ``reward`` column, that reward ``logged``)."""
        if not events and not logged:  # most steps: nothing to look up
            return 0.0
        table = dict(self.rewards)
        out = float(sum(table.get(e, 0.0) for e in events))
        if REWARD_COLUMN in table:
            out += table[REWARD_COLUMN] * float(logged)
        return out

    def succeeded(self, events_so_far) -> bool:
        if self.success is not None:
            return self.success in events_so_far
        return not any(dict(self.rewards).get(e, 0.0) < 0 for e in events_so_far)

    def to_json(self) -> dict:
        return {
            "name": self.name,
            "targets": list(self.targets),
            "rewards": dict(self.rewards),
            "scenario": self.scenario,
            "success": self.success,
        }

    @classmethod
    def from_json(cls, data: dict) -> ModuleSpec:
        return cls(
            name=str(data["name"]),
            targets=tuple(data["targets"]),
            rewards=tuple((str(k), float(v)) for k, v in data["rewards"].items()),
            scenario=str(data["scenario"]),
            success=data.get("success"),
        )


ROLE_MODULES: dict[str, tuple[ModuleSpec, ...]] = {
    "passer": (
        ModuleSpec(
            "pass", ("ball", "shooter"), (("pass", 1.0), ("collision", -0.3)), "pass", "pass"
        ),
    ),
    "shooter": (
        ModuleSpec("shoot", ("ball", "goal"), (("goal", 1.0),), "shoot", "goal"),
        ModuleSpec("avoid", ("passer",), (("collision", -0.3),), "pass_shoot", None),
    ),
}
#: the composite (re-learning) phase: full play with the robot's own reward from the world.
COMPOSITE_SCENARIO = "pass_shoot"
#: your own robot (a learner that is not passer or shooter): one module, ``task``, on every
#: target of its observer's models, rewarded by the table's ``reward`` column
TASK = "task"
#: the "event" of a module's rewards that stands for the logged ``reward`` column
REWARD_COLUMN = "reward"


def soccer_role(role: str) -> bool:
    """Whether ``role`` is one of the soccer robots (with their own modules and rewards)."""
    return role in ROLE_MODULES


def task_spec(targets) -> ModuleSpec:
    """The single module of your own robot: every target, the logged reward (weight 1)."""
    return ModuleSpec(TASK, tuple(targets), ((REWARD_COLUMN, 1.0),), TASK, None)


def role_modules(role: str, targets=()) -> tuple[ModuleSpec, ...]:
    """The modules of a learner: the soccer robot's own, else the one ``task`` on ``targets``."""
    return ROLE_MODULES[role] if soccer_role(role) else (task_spec(targets),)


class Module:
    """A sub-task's discretiser and Q table.

    ``tilings``: further discretisers of the same layout with shifted edges (tile coding,
    :mod:`vslearn.rl.discretise`); ``disc`` is tiling 0. With tilings a state is the tuple of
    its codes in every tiling (a batch: (N, T) codes), which the Q table averages.
    """

    def __init__(
        self,
        spec: ModuleSpec,
        role: str,
        disc: Discretiser,
        q: QTable | None = None,
        tilings: list[Discretiser] | None = None,
        n_actions: int = N_ACTIONS,
    ):
        self.spec = spec
        self.role = role
        self.disc = disc
        self.tiles = [disc, *(tilings or [])]
        self.keys = [f"{role}/{t}" for t in spec.targets]
        for d in self.tiles:
            if d.keys != self.keys:
                raise VslearnError(f"module {spec.name}: bins for {d.keys}, expected {self.keys}")
            if d.n_states != disc.n_states:
                raise VslearnError(f"module {spec.name}: its tilings differ in their states")
        self.q = q if q is not None else QTable(disc.n_states, n_actions, tilings=len(self.tiles))
        if self.q.tilings != len(self.tiles) or self.q.n_states != disc.n_states:
            raise VslearnError(
                f"module {spec.name}: a Q of {self.q.tilings} x {self.q.n_states} states, "
                f"the bins give {len(self.tiles)} x {disc.n_states}"
            )

    @property
    def dims(self) -> list[int]:
        return [t.dims for t in self.disc.targets]

    @property
    def tilings(self) -> int:
        return len(self.tiles)

    def index(self, states: dict) -> int | tuple[int, ...]:
        if len(self.tiles) == 1:
            return self.disc.index_one(states)
        return tuple(d.index_one(states) for d in self.tiles)

    def index_batch(self, states: dict[str, np.ndarray]) -> np.ndarray:
        """(N,) state indices, or (N, T) codes with tilings."""
        if len(self.tiles) == 1:
            return self.disc.index(states)
        return np.stack([d.index(states) for d in self.tiles], axis=-1)

    def vector(self, states: dict) -> np.ndarray | None:
        parts = []
        for key, d in zip(self.keys, self.dims, strict=True):
            s = states.get(key)
            if s is None:
                return None
            parts.append(np.asarray(s)[:d])
        return np.concatenate(parts) if parts else np.zeros(0)

    def vector_one(self, states: dict) -> np.ndarray:
        """One step's state vector of this module's targets for its kernel: each target's
        first ``dims`` components, NaN where it is lost (or has fewer components)."""
        parts = []
        for key, d in zip(self.keys, self.dims, strict=True):
            v = states.get(key)
            v = None if v is None else np.asarray(v, dtype=np.float64)
            parts.append(v[:d] if v is not None and v.shape[0] >= d else np.full(d, np.nan))
        return np.concatenate(parts)

    def vector_batch(self, states: dict[str, np.ndarray]) -> np.ndarray:
        return np.hstack(
            [np.atleast_2d(states[k])[:, :d] for k, d in zip(self.keys, self.dims, strict=True)]
        )


@dataclass
class Kernel:
    """Mean and covariance of one module's kernel states, and the chi-square coverage of
    "near". ``blocks`` are the components per target: when some of a module's targets are
    lost, the distance uses the marginal of the visible ones (the kernel's sub-mean and
    sub-covariance), so a shooter that sees the ball but not the goal can still be near its
    ``shoot`` kernel."""

    mean: np.ndarray
    cov: np.ndarray
    coverage: float
    count: int
    blocks: tuple[int, ...] = ()
    gate: float = 0.0  # near only where the module's Q spread at the state is at least this

    @property
    def tau(self) -> float:
        """The radius of "near" with every target visible."""
        return radius(self.coverage, len(self.mean))

    #: per visibility pattern of the targets: (components, sub-mean, inverse sub-covariance,
    #: radius), worked out once; the learner classifies every step (a fresh dict on replace)
    _plans: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def _plan(self, pattern: tuple[bool, ...]):
        plan = self._plans.get(pattern)
        if plan is None:
            blocks = self.blocks or (len(self.mean),)
            starts = np.cumsum((0,) + tuple(blocks))[:-1]
            idx = np.concatenate(
                [np.arange(a, a + b) for a, b, v in zip(starts, blocks, pattern, strict=True) if v]
            )
            icov = np.linalg.inv(self.cov[np.ix_(idx, idx)])
            plan = self._plans[pattern] = (
                idx,
                self.mean[idx],
                icov,
                radius(self.coverage, len(idx)),
            )
        return plan

    def ratio_one(self, x: np.ndarray) -> float:
        """:meth:`ratio_batch` of one state vector, without the batch's pattern sort (the
        learner and a playing policy classify every step); the same float."""
        if self.count == 0:
            return math.inf
        blocks = self.blocks or (len(self.mean),)
        pattern, a = [], 0
        for b in blocks:
            pattern.append(bool(np.isfinite(x[a : a + b]).all()))
            a += b
        if not any(pattern):
            return math.inf
        idx, mean, icov, tau = self._plan(tuple(pattern))
        d = (x[idx] - mean)[None, :]
        d2 = np.einsum("ni,ij,nj->n", d, icov, d)
        return float((np.sqrt(np.maximum(d2, 0.0)) / tau)[0])

    def ratio_batch(self, X: np.ndarray) -> np.ndarray:
        """d / tau per row (d the Mahalanobis distance on the visible targets; inf if none)."""
        X = np.atleast_2d(X)
        out = np.full(len(X), np.inf)
        if self.count == 0 or len(X) == 0:
            return out
        blocks = self.blocks or (len(self.mean),)
        starts = np.cumsum((0,) + tuple(blocks))[:-1]
        vis = np.stack(
            [
                np.all(np.isfinite(X[:, a : a + b]), axis=1)
                for a, b in zip(starts, blocks, strict=True)
            ],
            axis=1,
        )
        patterns, which = np.unique(vis, axis=0, return_inverse=True)
        for p_i, pattern in enumerate(patterns):
            if not pattern.any():
                continue
            idx, mean, icov, tau = self._plan(tuple(bool(v) for v in pattern))
            rows = np.flatnonzero(which.reshape(-1) == p_i)
            d = X[np.ix_(rows, idx)] - mean
            d2 = np.einsum("ni,ij,nj->n", d, icov, d)
            out[rows] = np.sqrt(np.maximum(d2, 0.0)) / tau
        return out


def radius(coverage: float, dim: int) -> float:
    from scipy.stats import chi2

    return float(np.sqrt(chi2.ppf(coverage, dim)))


def choose_kernel(
    module: Module,
    samples: dict[str, np.ndarray],
    fraction: float = 0.2,
    coverage: float = 0.9,
    min_spread: float = 0.1,
    gate: float = 0.0,
) -> Kernel:
    """Kernel states: sampled states where the module's Q spread over actions is largest.

    The top ``fraction`` by spread, and of those only states whose spread is at least
    ``min_spread`` times the module's largest |reward| (where the choice of action matters
    materially), unless fewer than dim + 2 states reach that (an untrained or flat module:
    then the plain top ``fraction``, all states when Q is flat).
    """
    X = module.vector_batch(samples)
    ok = np.all(np.isfinite(X), axis=1)
    X = X[ok]
    dim = X.shape[1]
    blocks = tuple(module.dims)
    if len(X) < dim + 2:  # too few states to place a kernel: the module is never "near"
        return Kernel(np.zeros(dim), np.eye(dim), coverage, 0, blocks)
    scale = max((abs(v) for _, v in module.spec.rewards), default=0.0)
    idx = module.index_batch(
        {k: np.atleast_2d(v)[ok] for k, v in samples.items() if k in module.keys}
    )
    q = module.q.rows(idx)
    spread = q.max(axis=1) - q.min(axis=1)
    floor = float(min_spread) * scale
    cut = float(np.quantile(spread, 1.0 - fraction))
    if np.sum(spread >= max(cut, floor)) >= dim + 2:
        cut = max(cut, floor)
    kernel = X[spread >= cut] if np.any(spread > 0) else X
    if len(kernel) < dim + 2:
        kernel = X[np.argsort(-spread, kind="stable")[: dim + 2]]
    mean = kernel.mean(axis=0)
    cov = np.atleast_2d(np.cov(kernel, rowvar=False)) if len(kernel) > 1 else np.eye(dim)
    # ridge: a thousandth of each component's overall variance, so a flat kernel stays invertible
    ridge = 1e-3 * np.maximum(np.var(X, axis=0), 1e-12)
    return Kernel(
        mean, cov + np.diag(ridge), coverage, int(len(kernel)), blocks, float(gate) * scale
    )


class ModularController:
    """Modules, their kernels and the composite Q of the re-learning area."""

    def __init__(
        self,
        modules: list[Module],
        kernels: list[Kernel] | None = None,
        composite: QTable | None = None,
    ):
        self.modules = modules
        self.kernels = kernels
        self.composite = composite
        self._radix = [m.disc.n_states for m in modules]
        tilings = {m.tilings for m in modules}
        if len(tilings) > 1:
            raise VslearnError(f"the modules differ in their tilings: {sorted(tilings)}")
        self.tilings = tilings.pop() if tilings else 1

    @property
    def n_composite(self) -> int:
        return int(np.prod(self._radix))

    @property
    def modular(self) -> bool:
        return len(self.modules) > 1

    def init_composite(self) -> None:
        """Q_rl(x, u) = sum_i Q_i(x_i, u) over the product of the module state spaces (with
        tilings: tiling by tiling, so the mean over the tilings is the sum of the modules')."""
        T, A = self.tilings, self.modules[0].q.q.shape[1]
        q = np.zeros((T, 1, A))
        for m in self.modules:
            qm = m.q.q.reshape(T, -1, A)
            q = (q[:, :, None, :] + qm[:, None, :, :]).reshape(T, -1, A)
        self.composite = QTable(q.shape[1], A, q.reshape(-1, A), tilings=T)

    def composite_index(self, module_idx) -> np.ndarray | int | tuple[int, ...]:
        """The composite state: mixed radix over the modules (tiling by tiling)."""
        if module_idx and isinstance(module_idx[0], tuple):  # one state's codes per tiling
            return tuple(int(v) for v in self.composite_index([np.asarray(s) for s in module_idx]))
        out = 0
        for r, s in zip(self._radix, module_idx, strict=True):
            out = out * r + s
        return out

    def classify_batch(self, states: dict[str, np.ndarray], module_idx=None) -> np.ndarray:
        """(N,) areas: RELEARN (-1) or the index of the module whose behaviour applies.

        ``module_idx``: the modules' (N,) state indices when the caller has them already.
        """
        N = len(next(iter(states.values())))
        if not self.modular or self.kernels is None:
            return np.zeros(N, dtype=np.int64)
        ratio = np.stack(
            [
                k.ratio_batch(m.vector_batch(states))
                for m, k in zip(self.modules, self.kernels, strict=True)
            ],
            axis=1,
        )
        near = ratio <= 1.0
        for i, (m, k) in enumerate(zip(self.modules, self.kernels, strict=True)):
            if k.gate > 0:  # near only where this module's choice of action matters here
                q = m.q.rows(m.index_batch(states) if module_idx is None else module_idx[i])
                near[:, i] &= (q.max(axis=1) - q.min(axis=1)) >= k.gate
        n_near = near.sum(axis=1)
        area = np.zeros(len(ratio), dtype=np.int64)  # none near: the task module (first)
        area[n_near == 1] = np.argmax(near[n_near == 1], axis=1)
        area[n_near >= 2] = RELEARN
        return area.astype(np.int64)

    def classify(self, states: dict, idx: list[int] | None = None) -> int:
        """The area of one step's states (``idx``: its module indices, when known): what
        :meth:`classify_batch` gives for them as a batch of one row, in scalars."""
        if not self.modular or self.kernels is None:
            return 0
        near = []
        for i, (m, k) in enumerate(zip(self.modules, self.kernels, strict=True)):
            ok = k.ratio_one(m.vector_one(states)) <= 1.0
            if ok and k.gate > 0:  # near only where this module's choice of action matters
                row = m.index(states) if idx is None else idx[i]
                q = m.q.rows(np.array([row]))[0]
                ok = bool((q.max() - q.min()) >= k.gate)
            near.append(ok)
        count = sum(near)
        if count == 1:
            return near.index(True)
        return RELEARN if count >= 2 else 0

    def tables(self) -> list:
        """(name, Q table) of every module and of the composite, when built."""
        named = [(m.spec.name, m.q) for m in self.modules]
        return named + ([("composite", self.composite)] if self.composite is not None else [])

    def module_indices(self, states: dict) -> list[int]:
        return [m.index(states) for m in self.modules]

    def act(
        self, states: dict, rng: np.random.Generator | None = None, epsilon: float = 0.0
    ) -> tuple[int, int, list[int]]:
        """(action, area, module indices); explores with ``epsilon`` only in the re-learning area."""
        idx = self.module_indices(states)
        area = self.classify(states, idx)
        if area == RELEARN:
            c = self.composite_index(idx)
            a = self.composite.act(c, rng, epsilon) if rng is not None else self.composite.greedy(c)
        else:
            a = self.modules[area].q.greedy(idx[area], rng)
        return a, area, idx

    def value(self, area: int, idx: list[int]) -> float:
        if area == RELEARN:
            return float(self.composite.value(self.composite_index(idx)))
        return float(self.modules[area].q.value(idx[area]))
