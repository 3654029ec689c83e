"""A ppo policy's rollouts beside the world's own rate on the same play.

    python benchmarks/ppo_replay_rate.py --models M --policy DIR [--episodes 200] [--chunk 25]

The world's rate on random play (``bench_rl.bench_sim``) need not be the rate of a policy's
play (a passer that drives the ball gives pymunk other contacts to solve, and its short
episodes more resets). So this plays ``--episodes`` episodes of the policy's task scenario as
training plays them (greedy, and sampling its actions), records every action, then replays
the actions alone from the same seeds (the same trajectories, the world being deterministic)
and times only the world and the estimators. CPU time of this process, one core. This
machine's speed drifts by tens of per cent within a minute, so the episodes are played and
replayed in chunks of ``--chunk``, each chunk's replay right after its play, and the share is
the median of the chunks' (the rates, of all the steps).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("VSLEARN_QUIET", "1")


def rollout_task(models: Path, policy_dir: Path, seeds, greedy: bool):
    """The RolloutTask that plays ``seeds`` with the policy as training plays it."""
    from vslearn.rl.config import TrainConfig
    from vslearn.rl.estimator import load_models
    from vslearn.rl.policy import load_policy
    from vslearn.rl.ppo import PPOSettings, RolloutTask
    from vslearn.rl.setup import role_models
    from vslearn.stages.train import EnvRecipe

    policy = load_policy(policy_dir)
    config = TrainConfig(role=policy.role, carry=policy.carry)
    models = role_models(load_models(models), policy.role, models)
    return RolloutTask(
        recipe=EnvRecipe(config, models, None, None),
        policy=tuple(policy.params),
        mean=policy.mean,
        scale=policy.scale,
        seeds=tuple(seeds),
        greedy=greedy,
        keys=tuple(policy.inputs.keys),
        dims=tuple(policy.inputs.dims),
        settings=PPOSettings(max_age=policy.inputs.max_age),
        shaping=float(config.schedule.shaping or 0.0),
    )


def task_seeds(policy_dir: Path, episodes: int) -> list:
    """Seeds of the policy's task scenario that no training or evaluation uses."""
    from vslearn.rl.policy import load_policy
    from vslearn.rl.ppo import episode_seeds, task_module

    return episode_seeds(0, 0xBE5C, 0, episodes, task_module(load_policy(policy_dir).role).scenario)


def play_and_replay(models: Path, policy_dir: Path, episodes: int, chunk: int, greedy: bool):
    """(steps, successes, rollout CPU-s, replay CPU-s, the chunks' shares)."""
    from dataclasses import replace

    from vslearn.rl.parallel_runs import _env
    from vslearn.rl.ppo import play_episodes

    seeds = task_seeds(policy_dir, episodes)
    task = rollout_task(models, policy_dir, seeds, greedy)
    _env(task.recipe)  # the rollouts' environment built before the clock starts, as in training
    env = task.recipe.build()
    played = replayed = 0.0
    steps = successes = 0
    shares = []
    for at in range(0, len(seeds), chunk):
        part = seeds[at : at + chunk]
        t0 = time.process_time()
        episodes_played = play_episodes(replace(task, seeds=tuple(part)))
        play = time.process_time() - t0
        t0 = time.process_time()
        for (world_seed, _, scenario), ep in zip(part, episodes_played, strict=True):
            env.reset(scenario, world_seed)
            for a in ep.actions:
                env.step(int(a))
        replay = time.process_time() - t0
        played, replayed = played + play, replayed + replay
        steps += sum(len(e.actions) for e in episodes_played)
        successes += sum(e.success for e in episodes_played)
        shares.append(replay / play)
    return steps, successes, played, replayed, shares


def replay_rate(args: tuple) -> float:
    """World and estimators' steps per CPU-second replaying the policy's sampled play, one
    core (``args``: models, policy folder, episodes; a tuple, for a pool's map)."""
    models, policy_dir, episodes = args
    steps, _, _, replayed, _ = play_and_replay(Path(models), Path(policy_dir), episodes, 25, False)
    return steps / replayed


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--models", type=Path, required=True)
    ap.add_argument("--policy", type=Path, required=True, help="a --learner ppo policy folder")
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--chunk", type=int, default=25, help="episodes played, then replayed")
    args = ap.parse_args(argv)
    print(
        "| play | steps | successes | rollouts, steps/CPU-s | world + estimators on the same "
        "actions | share (median of the chunks) |"
    )
    print("|---|---|---|---|---|---|")
    for greedy in (True, False):
        steps, successes, played, replayed, shares = play_and_replay(
            args.models, args.policy, args.episodes, args.chunk, greedy
        )
        print(
            f"| {'greedy' if greedy else 'sampled (as in training)'} | {steps:,} | "
            f"{successes} | {steps / played:,.0f} | {steps / replayed:,.0f} | "
            f"{float(np.median(shares)):.2f} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
