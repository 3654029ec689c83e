"""What the default training budget costs and gives: both robots, wall and CPU time, rates.

    python benchmarks/bench_train_budget.py --models DIR --out RUN [--trials 200]
        [--passer-episodes N] [--shooter-episodes N] [--workers W]
        [--passer-learner paper|ppo] [--shooter-learner paper|ppo] [--seed S]

Trains the passer with ``train``'s defaults (or the given episodes), then the shooter with
that passer, on ``--env sim``; then plays each alone at its task (``pass`` and ``shoot``, the
other robot standing still, as in training) and both together (``pass_shoot``), ``--trials``
greedy trials each on trial seeds 10**6 + i that no training used. Beside it, in the same
run, the world's own step rate with the shooter's estimators (``bench_rl.bench_sim``), so the
training rate reads as a share of what the world allows: training steps (every step of the
policy.json ``training.steps``: learning, greedy evaluations, selection) per CPU-second of
the training process and its workers, against sim env steps per second on one core alone and
per core with every core running it at once (as training keeps them). Random play is not
the play a robot trains on (the passer's short episodes pushing the ball cost the world about
a third more a step), so for a ppo robot the reference is also the world and its own
estimators replaying the trained policy's own sampled play (``ppo_replay_rate``), on every
core at once, measured right after its training.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("VSLEARN_QUIET", "1")

sys.path.insert(0, str(Path(__file__).resolve().parent))

PAPER = {"pass": 22 / 50, "shoot": 32 / 50}


def cpu_seconds() -> float:
    """CPU time of this process and of its finished children (the pool's workers)."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def train_role(
    models: Path, role: str, out: Path, episodes, workers, passer=None, learner="paper", seed=0
) -> dict:
    from vslearn.rl.config import TrainConfig
    from vslearn.stages.train import train

    config = TrainConfig(role=role, episodes=episodes, learner=learner, seed=seed)
    wall0, cpu0 = time.perf_counter(), cpu_seconds()
    train(config, models, out, passer=passer, workers=workers)
    wall, cpu = time.perf_counter() - wall0, cpu_seconds() - cpu0
    training = json.loads((out / "policy.json").read_text())["training"]
    episodes = dict(training["episodes"])
    episodes.pop("full_play", None)  # ppo: a share of its episodes, not more of them
    return {
        "role": f"{role} ({learner})",
        "learning_episodes": sum(episodes.values()),
        "steps": training["steps"],
        "wall_s": wall,
        "cpu_s": cpu,
        "steps_per_cpu_s": training["steps"] / cpu,
    }


def _sim_rate(models: Path) -> float:
    from bench_rl import bench_sim

    return bench_sim(models, steps=3000)["sim_env_steps_per_s"]


def every_core(rate, arg, workers: int) -> float:
    """``rate(arg)`` (steps/s) on every one of ``workers`` cores at once, the mean a core:
    training keeps every core busy, and a core then does less than alone (shared cache and
    memory; on this machine 0.7 of its rate alone)."""
    from multiprocessing import get_context

    with get_context("spawn").Pool(workers) as pool:
        rates = pool.map(rate, [arg] * workers)
    return sum(rates) / len(rates)


def busy_rate(models: Path, workers: int) -> float:
    """The world's rate with the shooter's estimators on random play, every core busy."""
    return every_core(_sim_rate, models, workers)


def own_play_rate(models: Path, policy: Path, workers: int, episodes: int = 200) -> float:
    """The world and the robot's estimators replaying its policy's sampled play, every core
    busy."""
    from ppo_replay_rate import replay_rate

    return every_core(replay_rate, (str(models), str(policy), episodes), workers)


def main(argv=None) -> int:
    from bench_rl import bench_sim

    from vslearn.rl.evaluation import run_trials

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--models", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--passer-episodes", type=int, default=None, help="default: train's")
    ap.add_argument("--shooter-episodes", type=int, default=None, help="default: train's")
    ap.add_argument("--workers", type=int, default=None, help="default: every core")
    for role in ("passer", "shooter"):
        ap.add_argument(f"--{role}-learner", choices=("paper", "ppo"), default="paper")
    ap.add_argument("--seed", type=int, default=0, help="both robots' training seed")
    args = ap.parse_args(argv)
    world = bench_sim(args.models, steps=3000)
    cores = args.workers or os.cpu_count() or 1
    busy = busy_rate(args.models, cores)
    rows = [
        train_role(
            args.models,
            "passer",
            args.out / "passer",
            args.passer_episodes,
            args.workers,
            learner=args.passer_learner,
            seed=args.seed,
        )
    ]
    rows.append(
        train_role(
            args.models,
            "shooter",
            args.out / "shooter",
            args.shooter_episodes,
            args.workers,
            passer=args.out / "passer",
            learner=args.shooter_learner,
            seed=args.seed,
        )
    )
    for r in rows:
        if r["role"].endswith("(ppo)"):
            folder = args.out / r["role"].split()[0]
            r["own_play_rate"] = own_play_rate(args.models, folder, cores)
    passer, shooter = str(args.out / "passer"), str(args.out / "shooter")
    alone_pass = run_trials("pass", args.trials, 10**6, passer=passer, keep_rows=False)
    alone_shoot = run_trials("shoot", args.trials, 10**6, shooter=shooter, keep_rows=False)
    play = run_trials(
        "pass_shoot", args.trials, 10**6, passer=passer, shooter=shooter, keep_rows=False
    )
    env_rate = world["sim_env_steps_per_s"]
    print(
        f"world: {world['world_steps_per_s']:,.0f} steps/s bare, "
        f"{env_rate:,.0f} with the shooter's {world['estimators']} estimators (one core)"
    )
    print(
        f"world with the estimators, every one of {cores} cores at once: {busy:,.0f} steps/s a core"
    )
    print(
        "| role | learning episodes | steps | wall s | CPU s | steps per CPU-s | share of the "
        "world's rate, one core alone | every core busy | world on the robot's own play, "
        "every core busy |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        own = r.get("own_play_rate")
        print(
            f"| {r['role']} | {r['learning_episodes']} | {r['steps']:,} | {r['wall_s']:.0f} | "
            f"{r['cpu_s']:.0f} | {r['steps_per_cpu_s']:,.0f} | "
            f"{r['steps_per_cpu_s'] / env_rate:.2f} | {r['steps_per_cpu_s'] / busy:.2f} | "
            + (f"{r['steps_per_cpu_s'] / own:.2f} ({own:,.0f} steps/s a core) |" if own else "|")
        )
    wall = sum(r["wall_s"] for r in rows)
    n = args.trials
    print(f"both robots trained in {wall:.0f} s wall ({wall / 60:.1f} min)")
    print(
        f"pass alone {alone_pass['pass_success']}/{n} (paper {PAPER['pass']:.2f}), "
        f"shoot alone {alone_shoot['shoot_success']}/{n} (paper {PAPER['shoot']:.2f}), "
        f"full play {play['pass_success']} passes and {play['shoot_success']} goals of {n}"
    )
    print(f"shoot ends: {alone_shoot.get('ends')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
