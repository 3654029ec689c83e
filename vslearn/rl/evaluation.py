"""Run N trials of policies or behaviours in the world and count successes.

``run_trials(scenario, trials, seed, passer=..., shooter=...)`` where each robot is a
:class:`~vslearn.rl.policy.Policy`, a policy folder path, a world behaviour name
("random", "stationary", "scripted", ...), a Behaviour object, or None (stands still). Every
agent is called as ``agent.act(observation, rng)`` and ``agent.reset()`` per trial. Trial i
uses world seed derived from (seed, i), so results are reproducible and trials independent.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def make_agent(spec, role: str):
    """A Policy, a policy folder, a behaviour name or object, or None -> an agent (or None)."""
    if spec is None:
        return None
    if isinstance(spec, str | Path) and Path(spec).is_dir():
        from vslearn.rl.policy import load_policy

        policy = load_policy(spec)
        if policy.role != role:
            from vslearn.errors import BadInput

            raise BadInput(spec, f"policy role is {policy.role!r}, expected {role}")
        return policy
    if isinstance(spec, str):
        from vslearn.world import make_behaviour

        return make_behaviour(spec, role)
    return spec


def run_trials(
    scenario: str,
    trials: int,
    seed: int = 0,
    passer=None,
    shooter=None,
    world="sim",
    epsilon: float = 0.0,
    keep_rows: bool = True,
) -> dict:
    """Play ``trials`` episodes of ``scenario``; return counts, rates and one row per trial.

    ``epsilon`` > 0 makes policies explore semi-uniformly (random action with that
    probability), as in the paper's data collection for transfer.
    """
    from vslearn.world import SoccerWorld, load_profile

    agents = {"passer": make_agent(passer, "passer"), "shooter": make_agent(shooter, "shooter")}
    profile = world if not isinstance(world, str | Path) else load_profile(str(world))
    sim = SoccerWorld(profile, seed=0, images=False)
    rows = []
    for i in range(int(trials)):
        ss = np.random.SeedSequence([int(seed), i])
        world_ss, agent_ss = ss.spawn(2)
        rngs = {r: np.random.default_rng(s) for r, s in zip(agents, agent_ss.spawn(2), strict=True)}
        obs = sim.reset(scenario=scenario, seed=world_ss)
        for a in agents.values():
            if a is not None:
                a.reset()
        returns = {"passer": 0.0, "shooter": 0.0}
        steps = 0
        done = False
        while not done:
            actions = {}
            for role, agent in agents.items():
                if agent is None:
                    actions[role] = 0
                elif epsilon > 0 and hasattr(agent, "controller"):
                    actions[role] = agent.act(obs[role], rngs[role], epsilon)
                else:
                    actions[role] = agent.act(obs[role], rngs[role])
            step = sim.step(actions)
            obs = step.observations
            for role in returns:
                returns[role] += step.rewards[role]
            steps += 1
            done = step.done
        rows.append(
            {
                "trial": i,
                "scenario": scenario,
                "passed": bool(sim.passed),
                "scored": bool(sim.scored),
                "collisions": int(sim.collisions),
                "steps": steps,
                "return_passer": returns["passer"],
                "return_shooter": returns["shooter"],
            }
        )
    n = max(len(rows), 1)
    passes = sum(r["passed"] for r in rows)
    goals = sum(r["scored"] for r in rows)
    out = {
        "trials": len(rows),
        "scenario": scenario,
        "world": str(getattr(profile, "name", world)),
        "pass_success": passes,
        "shoot_success": goals,
        "collisions": sum(r["collisions"] for r in rows),
        "pass_rate": passes / n,
        "shoot_rate": goals / n,
    }
    if keep_rows:
        out["rows"] = rows
    return out
