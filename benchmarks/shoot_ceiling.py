"""How often can the shooter score at all? A planner that knows the truth, as a reference.

The shoot scenario's target (0.80, issue 6) is for a robot that sees only image features. This
asks what the same robot, with the same 7 actions and the same 80 steps, scores when it knows
the world's truth and can look ahead: every ``--every`` steps it tries each action, held that
long and followed by the scripted kicker (the world's truth-driven ``scripted`` behaviour)
to the end of the episode, and the kicker's own next steps, and takes the one that scores
soonest (else the one that leaves the ball nearest the goal). That is one step of rollout
policy improvement (Bertsekas): the kicker's own steps are a candidate, so on this
deterministic world it never scores less often than the kicker. The world is deterministic
for a seed and an action sequence, so a look-ahead replays the episode from its start.

    python benchmarks/shoot_ceiling.py --trials 100 [--world sim] [--every 3] [--seed 1000000]

Trial i starts as ``run_trials("shoot", ..., seed)``'s trial i (the same start poses).
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from vslearn.actions import N_ACTIONS
from vslearn.world import SoccerWorld
from vslearn.world.behaviours import make_behaviour


def _world_seed(seed: int, trial: int):
    return np.random.SeedSequence([int(seed), int(trial)]).spawn(2)[0]


def _replay(world, seed: int, trial: int, plan: list[int]) -> tuple[bool, int, float, list[int]]:
    """Play ``plan`` from the start of the trial, then the kicker to the end: (scored, steps,
    the ball's distance to the goal mouth at the end, every action played)."""
    # a new SeedSequence every time: spawning from one is stateful
    obs = world.reset(scenario="shoot", seed=_world_seed(seed, trial))
    kicker = make_behaviour("scripted", "shooter")
    kicker.reset()
    rng = np.random.default_rng(0)
    played: list[int] = []
    while not world.done:
        a = plan[len(played)] if len(played) < len(plan) else kicker.act(obs["shooter"], rng)
        obs = world.step({"shooter": int(a), "passer": 0}).observations
        played.append(int(a))
    ball, goal = world.truth["ball"], world.truth["goal"]
    gap = math.hypot(ball["x"] - goal["x"], ball["y"] - goal["y"])
    return bool(world.scored), len(played), gap, played


def plan_trial(world, seed: int, trial: int, every: int) -> dict:
    """Choose ``every`` steps at a time among the 7 held actions and the kicker's own next
    steps (so the plan never scores less soon than the kicker from where it stands)."""
    taken: list[int] = []
    rollouts = 0
    while True:
        best = None
        for block in [None, *range(N_ACTIONS)]:
            plan = taken if block is None else taken + [block] * every
            scored, steps, gap, played = _replay(world, seed, trial, plan)
            rollouts += 1
            score = (1, -steps) if scored else (0, -gap)
            if best is None or score > best[0]:
                best = (score, played, scored, steps)
        _, played, scored, steps = best
        taken = played[: len(taken) + every]
        if steps <= len(taken):  # the episode ends within the plan
            return {"trial": trial, "scored": scored, "steps": steps, "rollouts": rollouts}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--seed", type=int, default=10**6)
    ap.add_argument("--world", default="sim")
    ap.add_argument("--every", type=int, default=3, help="steps between the planner's choices")
    args = ap.parse_args(argv)
    world = SoccerWorld(args.world, seed=0, images=False)
    t0 = time.perf_counter()
    kicker = sum(_replay(world, args.seed, i, [])[0] for i in range(args.trials))
    rows = [plan_trial(world, args.seed, i, args.every) for i in range(args.trials)]
    goals = sum(r["scored"] for r in rows)
    print(
        json.dumps(
            {
                "world": args.world,
                "trials": args.trials,
                "scripted_kicker_goals": int(kicker),
                "planner_goals": int(goals),
                "planner_rate": goals / args.trials,
                "every": args.every,
                "wall_s": round(time.perf_counter() - t0, 1),
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
