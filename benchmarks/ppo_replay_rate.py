"""A ppo policy's rollouts beside the world's own rate on the same play.

    python benchmarks/ppo_replay_rate.py --models M --policy DIR [--episodes 200]

The world's rate on random play (``bench_rl.bench_sim``) need not be the rate of a policy's
play (a shooter that drives the ball gives pymunk other contacts to solve). So this plays
``--episodes`` episodes of the policy's task scenario as training plays them (greedy, and
sampling its actions), records every action, then replays the actions alone from the same
seeds (the same trajectories, the world being deterministic) and times only the world and
the estimators. CPU time of this process, one core.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("VSLEARN_QUIET", "1")


def main(argv=None) -> int:
    from vslearn.rl.config import TrainConfig
    from vslearn.rl.estimator import load_models
    from vslearn.rl.policy import load_policy
    from vslearn.rl.ppo import PPOSettings, RolloutTask, episode_seeds, play_episodes, task_module
    from vslearn.rl.setup import role_models
    from vslearn.stages.train import EnvRecipe

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--models", type=Path, required=True)
    ap.add_argument("--policy", type=Path, required=True, help="a --learner ppo policy folder")
    ap.add_argument("--episodes", type=int, default=200)
    args = ap.parse_args(argv)
    policy = load_policy(args.policy)
    role = policy.role
    config = TrainConfig(role=role, carry=policy.carry)
    recipe = EnvRecipe(config, role_models(load_models(args.models), role, args.models), None, None)
    scenario = task_module(role).scenario
    seeds = episode_seeds(0, 0xBE5C, 0, args.episodes, scenario)
    from vslearn.rl.parallel_runs import _env

    _env(recipe)  # the rollouts' environment built before the clock starts, as in training
    print(
        "| play | steps | successes | rollouts, steps/CPU-s | world + estimators on the same actions | share |"
    )
    print("|---|---|---|---|---|---|")
    for greedy in (True, False):
        task = RolloutTask(
            recipe=recipe,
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
        t0 = time.process_time()
        episodes = play_episodes(task)
        played = time.process_time() - t0
        steps = sum(len(e.actions) for e in episodes)
        env = recipe.build()
        t0 = time.process_time()
        for (world_seed, _, scen), ep in zip(seeds, episodes, strict=True):
            env.reset(scen, world_seed)
            for a in ep.actions:
                env.step(int(a))
        replay = time.process_time() - t0
        print(
            f"| {'greedy' if greedy else 'sampled (as in training)'} | {steps:,} | "
            f"{sum(e.success for e in episodes)} | {steps / played:,.0f} | "
            f"{steps / replay:,.0f} | {replay / played:.2f} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
