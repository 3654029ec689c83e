"""Can the shooter copy a planner that knows the truth? DAgger onto its own continuous state.

    python benchmarks/shoot_imitation.py --models M [--rounds 2] [--episodes 200]
        [--trials 200] [--carry 10] [--k 5] [--workers 2]

The teacher is ``shoot_ceiling.py``'s planner (200/200 in sim) made cheap: at every step of
the shooter it copies the world (``copy.deepcopy``, 3.5 ms) and, for the scripted kicker's
own choice and for each of the 7 actions held ``--every`` steps, plays the kicker to the end
from the copy; the action of the candidate that scores soonest (else leaves the ball nearest
the goal) is the label. The learner sees only what the robot has: the CVA states of the ball
and the goal (6 components each, carried by the model for ``--carry`` steps after a target
leaves the image), whether each is seen, the steps since, its image side, and the previous
action, 29 numbers. It acts by a k-nearest-neighbour vote on them (standardised).

Round 0 is behaviour cloning of the teacher's own play; each further round (DAgger, Ross,
Gordon and Bagnell 2011) plays the learner, labels every state it visits with the teacher's
action, and refits on everything. After each round: ``--trials`` greedy shoot trials on
seeds 10**6 + i (never used for labels), and the held-out accuracy of the vote (the last 20 %
of the samples), overall and where ball and goal are both in view.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import sys
import time
from multiprocessing import Pool
from pathlib import Path
from types import SimpleNamespace

import numpy as np

os.environ.setdefault("VSLEARN_QUIET", "1")

from vslearn.actions import N_ACTIONS  # noqa: E402
from vslearn.rl.envs import SimEnv  # noqa: E402
from vslearn.rl.estimator import HIGH, LOW, load_models  # noqa: E402
from vslearn.world.behaviours import make_behaviour  # noqa: E402

KEYS = ("shooter/ball", "shooter/goal")
MAX_AGE = 10


def robot_features(env: SimEnv, states: dict, prev: int | None, age: dict) -> np.ndarray:
    """What the robot has at a step: per target its CVA state (zeros when lost), seen, has a
    state, steps since seen (capped, scaled), image side; the previous action one-hot."""
    parts: list[np.ndarray] = []
    for key in KEYS:
        est = env.estimators[key]
        s = states.get(key)
        seen = est.output() is not None
        age[key] = 0 if seen else age[key] + 1
        parts.append(np.zeros(6) if s is None else np.asarray(s[:6], dtype=np.float64))
        parts.append(
            np.array(
                [
                    float(seen),
                    float(s is not None),
                    min(age[key], MAX_AGE) / MAX_AGE,
                    float(est.side == LOW),
                    float(est.side == HIGH),
                ]
            )
        )
    onehot = np.zeros(N_ACTIONS)
    if prev is not None:
        onehot[prev] = 1.0
    parts.append(onehot)
    return np.concatenate(parts)


def kicker_to_end(world, first: int | None, every: int) -> tuple[tuple, int]:
    """Play ``first`` for ``every`` steps (None: the kicker's own), then the kicker to the end:
    (score, the first action played); score (1, -steps) for a goal, else (0, -gap)."""
    kicker = make_behaviour("scripted", "shooter")
    rng = np.random.default_rng(0)
    n, first_action = 0, None
    while not world.done:
        a = (
            first
            if first is not None and n < every
            else kicker.act(SimpleNamespace(truth=world.truth), rng)
        )
        first_action = a if first_action is None else first_action
        world.step({"shooter": int(a), "passer": 0}, observe=())
        n += 1
    b, g = world.truth["ball"], world.truth["goal"]
    return (
        (1, -n) if world.scored else (0, -float(np.hypot(b["x"] - g["x"], b["y"] - g["y"])))
    ), int(first_action)


def teacher(world, every: int) -> int:
    best = None
    for block in [None, *range(N_ACTIONS)]:
        score, a = kicker_to_end(copy.deepcopy(world), block, every)
        if best is None or score > best[0]:
            best = (score, a)
    return best[1]


class NearestVote:
    """k-nearest-neighbour vote on standardised features."""

    def __init__(self, X: np.ndarray, y: np.ndarray, k: int):
        self.mean, self.sd = X.mean(0), X.std(0) + 1e-9
        self.Z = (X - self.mean) / self.sd
        self.sq = (self.Z**2).sum(1)
        self.y, self.k = y, k

    def __call__(self, x: np.ndarray) -> int:
        z = (x - self.mean) / self.sd
        idx = np.argpartition(self.sq - 2 * self.Z @ z, self.k)[: self.k]
        return int(np.argmax(np.bincount(self.y[idx], minlength=N_ACTIONS)))


_ENV: SimEnv | None = None
_ARGS: argparse.Namespace | None = None


def _init(args: argparse.Namespace) -> None:
    global _ENV, _ARGS
    _ARGS = args
    _ENV = SimEnv("shooter", load_models(args.models), carry=args.carry)


def episode(job) -> tuple[list, list, bool]:
    """One shoot episode played by ``policy`` (None: the teacher); every state labelled when
    ``label``: (features, teacher's actions, scored)."""
    seed, policy, label = job
    env, args = _ENV, _ARGS
    states = env.reset("shoot", seed)
    age = dict.fromkeys(KEYS, MAX_AGE)
    prev, X, Y, scored = None, [], [], False
    while True:
        x = robot_features(env, states, prev, age)
        a_teacher = teacher(env.world, args.every) if label or policy is None else None
        a = a_teacher if policy is None else policy(x)
        if label:
            X.append(x)
            Y.append(a_teacher)
        step = env.step(a)
        prev, states = a, step.states
        scored = scored or "goal" in step.events
        if step.done:
            return X, Y, scored


def held_out_accuracy(X: np.ndarray, Y: np.ndarray, k: int) -> dict:
    cut = int(0.8 * len(X))
    vote = NearestVote(X[:cut], Y[:cut], k)
    hit = np.array([vote(x) == y for x, y in zip(X[cut:], Y[cut:], strict=True)])
    both = (X[cut:, 6] > 0) & (X[cut:, 17] > 0)  # the two seen flags
    return {"all": round(float(hit.mean()), 3), "both_in_view": round(float(hit[both].mean()), 3)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--models", type=Path, required=True)
    ap.add_argument("--rounds", type=int, default=2, help="DAgger rounds after cloning")
    ap.add_argument("--episodes", type=int, default=200, help="labelled episodes a round")
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--carry", type=int, default=10)
    ap.add_argument("--every", type=int, default=3, help="steps the teacher holds a candidate")
    ap.add_argument("--k", type=int, default=5)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    X: list = []
    Y: list = []
    policy = None
    with Pool(args.workers, initializer=_init, initargs=(args,)) as pool:
        for r in range(args.rounds + 1):
            t0 = time.perf_counter()
            seeds = [r * 100_000 + i for i in range(args.episodes)]
            played = pool.map(episode, [(s, policy, True) for s in seeds], chunksize=4)
            for xs, ys, _ in played:
                X += xs
                Y += ys
            Xa, Ya = np.array(X), np.array(Y)
            policy = NearestVote(Xa, Ya, args.k)
            trials = pool.map(
                episode, [(10**6 + i, policy, False) for i in range(args.trials)], chunksize=4
            )
            print(
                json.dumps(
                    {
                        "round": r,
                        "played_by": "teacher" if r == 0 else "learner",
                        "goals_while_labelling": sum(p[2] for p in played),
                        "samples": len(X),
                        "learner_goals": sum(t[2] for t in trials),
                        "trials": args.trials,
                        "held_out_accuracy": held_out_accuracy(Xa, Ya, args.k),
                        "wall_s": round(time.perf_counter() - t0, 1),
                    }
                ),
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
