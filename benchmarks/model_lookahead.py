"""Can the identified models plan? Decision-time look-ahead and softmax play, measured.

The shooter's task module plays the shoot scenario three ways, over the same trials:

- ``greedy``: argmax of its Q row (what ``vslearn evaluate`` plays);
- ``softmax:TAU``: an action drawn with probability proportional to exp(Q / TAU), a
  stochastic memoryless policy for the aliased states (Singh, Jaakkola and Jordan 1994);
- ``lookahead:K:MIX``: while ball and goal are in view, each action is held K steps on the
  robot's own CVA models (mu(t+1) = s(t) + the input's term, y = mean + scale C mu, fed back
  through copies of its estimators, as ``--env model`` does), and the action with the largest
  gamma^K (max_u Q(x^, u) + Phi(y^)) + MIX Q(x, a) is played. Q was learned on shaped rewards,
  so max Q + Phi is the unshaped value of the predicted state; otherwise greedy.

``--accuracy DATA`` also prints how well the models predict the change of their outputs K
steps ahead under the logged actions (R^2 of y(t+K) - y(t), 0 = no better than "nothing
changes"), the figure that decides whether planning on them can work.

    python benchmarks/bench_rl.py module --module shoot --models M --seeds 0 1 --save P
    python benchmarks/model_lookahead.py --policy P/seed0 --play greedy softmax:0.003 lookahead:3:0
    python benchmarks/model_lookahead.py --policy P/seed0 --play greedy --accuracy DATA.parquet
"""

from __future__ import annotations

import argparse
import copy
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("VSLEARN_QUIET", "1")

import numpy as np  # noqa: E402

from vslearn.actions import N_ACTIONS, action_command  # noqa: E402
from vslearn.rl.estimator import StateEstimator, current_states  # noqa: E402
from vslearn.rl.evaluation import run_trials  # noqa: E402
from vslearn.rl.policy import Policy, load_policy  # noqa: E402
from vslearn.rl.shaping import module_potential  # noqa: E402


class ProbePolicy(Policy):
    """The task module (modules[0]) alone, played greedily, by softmax or with look-ahead."""

    def configure(self, mode: str, shaping: float, gamma: float = 0.95) -> ProbePolicy:
        kind, *args = mode.split(":")
        self.kind = kind
        self.tau = float(args[0]) if kind == "softmax" else 0.0
        self.k = int(args[0]) if kind == "lookahead" else 0
        self.mix = float(args[1]) if kind == "lookahead" and len(args) > 1 else 0.0
        self.gamma = gamma
        self.module = self.controller.modules[0]
        self.phi = module_potential(self.role, self.module.spec.name, self.models, shaping)
        return self

    def _lookahead_value(self, a: int) -> float:
        ests = {k: copy.deepcopy(e) for k, e in self.estimators.items()}
        u = action_command(a)
        outputs: dict = {}
        for _ in range(self.k):
            outputs = {k: e.predict_next(u) for k, e in ests.items()}
            for k, e in ests.items():
                e.update(u, outputs[k])
        value = float(self.module.q.value(self.module.index(current_states(ests))))
        return self.gamma**self.k * (value + (self.phi(outputs) if self.phi else 0.0))

    def act(self, observation, rng=None, epsilon: float = 0.0) -> int:
        states = self.states(observation)
        rng = rng if rng is not None else self.ties
        row = np.asarray(self.module.q.q[self.module.index(states)], dtype=np.float64)
        in_view = all(states.get(k) is not None for k in self.module.keys)
        if self.kind == "softmax":
            p = np.exp((row - row.max()) / self.tau)
            a = int(rng.choice(N_ACTIONS, p=p / p.sum()))
        else:
            score = row
            if self.kind == "lookahead" and in_view:
                ahead = np.array([self._lookahead_value(a) for a in range(N_ACTIONS)])
                score = ahead + self.mix * row
            best = np.flatnonzero(score >= score.max() - 1e-12)
            a = int(best[0]) if len(best) == 1 else int(rng.choice(best))
        self.played(a)
        return a


def prediction_accuracy(policy: Policy, data: Path, horizons=(1, 3, 5), rows: int = 3000):
    """R^2 of the K-step change of each output, per model of the policy, on logged rows."""
    from vslearn.rl.envs import logged_transitions

    logged = logged_transitions(data, policy.role, policy.models)
    rng = np.random.default_rng(0)
    out = {}
    for key, model in policy.models.items():
        Y = logged.Y[key]
        for K in horizons:
            errors, changes = [], []
            lo, hi = model.l, logged.n - K - 1
            for t in rng.choice(np.arange(lo, hi), min(rows, hi - lo), replace=False):
                window = slice(t - model.l, t + K + 1)
                if logged.episode[t - model.l] != logged.episode[t + K]:
                    continue
                if logged.step[t + K] - logged.step[t - model.l] != K + model.l:
                    continue
                if not np.all(np.isfinite(Y[window])):
                    continue
                est = StateEstimator(model)
                for r in range(t - model.l, t + 1):
                    est.update(logged.U[r - 1] if r > t - model.l else None, Y[r])
                for j in range(K):
                    y = est.predict_next(logged.U[t + j])
                    est.update(logged.U[t + j], y)
                errors.append(y - Y[t + K])
                changes.append(Y[t + K] - Y[t])
            e, d = np.asarray(errors), np.asarray(changes)
            r2 = 1.0 - (e**2).mean(axis=0) / np.maximum((d**2).mean(axis=0), 1e-12)
            out[(key, K)] = (
                len(e),
                dict(zip(model.outputs, np.round(r2, 2).tolist(), strict=True)),
            )
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", type=Path, required=True)
    ap.add_argument("--play", nargs="+", default=["greedy"])
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--seed", type=int, default=10**6)
    ap.add_argument("--shaping", type=float, default=0.3, help="the weight the Q was learned with")
    ap.add_argument("--accuracy", type=Path, default=None, help="a feature table of logged play")
    args = ap.parse_args(argv)
    base = load_policy(args.policy)
    scenario = base.controller.modules[0].spec.scenario
    for mode in args.play:
        policy = ProbePolicy(base.role, base.models, base.controller, base.meta, base.path)
        policy.configure(mode, args.shaping)
        t0 = time.perf_counter()
        ev = run_trials(scenario, args.trials, args.seed, keep_rows=False, **{base.role: policy})
        wins = ev["shoot_success" if base.role == "shooter" else "pass_success"]
        print(f"{args.policy} {mode}: {wins}/{args.trials}  ({time.perf_counter() - t0:.0f} s)")
    if args.accuracy is not None:
        for (key, K), (n, r2) in prediction_accuracy(base, args.accuracy).items():
            print(f"{key} K={K} rows={n} R2 of the change: {r2}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
