"""``vslearn evaluate``: trials of given policies (or baselines) and their success rates.

Trials are independent: trial i plays in a world seeded from ``SeedSequence([seed, i])``, so
the results do not depend on how trials are split over workers. A role without a policy
plays its baseline behaviour (``scripted`` by default).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa

from vslearn.errors import BadInput, VslearnError
from vslearn.logs.artifacts import write_json_atomic
from vslearn.logs.tables import ROLES, write_table_atomic
from vslearn.parallel import get_executor
from vslearn.progress import log

SUMMARY_KEYS = (
    "trials",
    "world",
    "pass_success",
    "shoot_success",
    "collisions",
    "pass_rate",
    "shoot_rate",
)
DEFAULT_BASELINE = "scripted"


@dataclass
class TrialSpec:
    """What a worker needs to play some trials: plain strings and numbers only (picklable)."""

    scenario: str
    world: str
    seed: int
    trials: list[int]
    agents: dict[str, str | None]  # role -> policy folder or behaviour name
    epsilon: float = 0.0
    record: list[int] = field(default_factory=list)  # trials to film (frames and trails)
    max_steps: int | None = None


def make_agents(agents: dict[str, str | None]) -> dict:
    from vslearn.rl.evaluation import make_agent

    return {role: make_agent(spec, role) for role, spec in agents.items()}


def play_trial(
    world,
    agents: dict,
    scenario: str,
    seed: int,
    trial: int,
    epsilon: float = 0.0,
    record: bool = False,
) -> dict:
    """One episode; returns its row (and, with ``record``, frames and trails under '_film')."""
    ss = np.random.SeedSequence([int(seed), int(trial)])
    world_ss, agent_ss = ss.spawn(2)
    rngs = {
        r: np.random.default_rng(s)
        for r, s in zip(agents, agent_ss.spawn(len(agents)), strict=True)
    }
    obs = world.reset(scenario=scenario, seed=world_ss)
    for agent in agents.values():
        if agent is not None:
            agent.reset()
    returns = dict.fromkeys(ROLES, 0.0)
    events: list[str] = []
    film = (
        {"frames": {r: [obs[r].image] for r in ROLES}, "trails": {k: [] for k in ("ball", *ROLES)}}
        if record
        else None
    )
    steps = 0
    done = False
    while not done:
        if film is not None:
            for k in film["trails"]:
                film["trails"][k].append((world.truth[k]["x"], world.truth[k]["y"]))
        actions = {}
        for role, agent in agents.items():
            if agent is None:
                actions[role] = 0
            elif epsilon > 0 and hasattr(agent, "controller"):
                actions[role] = agent.act(obs[role], rngs[role], epsilon)
            else:
                actions[role] = agent.act(obs[role], rngs[role])
        step = world.step(actions)
        obs = step.observations
        for role in ROLES:
            returns[role] += float(step.rewards[role])
        events.extend(step.events)
        if film is not None:
            for r in ROLES:
                film["frames"][r].append(obs[r].image)
        steps += 1
        done = bool(step.done)
    row = {
        "trial": int(trial),
        "scenario": scenario,
        "passed": bool(world.passed),
        "scored": bool(world.scored),
        "collisions": int(world.collisions),
        "steps": steps,
        "return_passer": returns["passer"],
        "return_shooter": returns["shooter"],
        "events": ",".join(events),
    }
    if film is not None:
        film["trails"] = {k: np.array(v) for k, v in film["trails"].items()}
        film["top_view"] = world.render_top_view(scale=120, trails=film["trails"])
        row["_film"] = film
    return row


def run_trial_chunk(spec: TrialSpec) -> list[dict]:
    """Play ``spec.trials`` (a worker task)."""
    from vslearn.world import SoccerWorld, load_profile

    profile = load_profile(spec.world)
    agents = make_agents(spec.agents)
    rows = []
    plain = SoccerWorld(profile, seed=0, images=False, max_steps=spec.max_steps)
    filming = (
        SoccerWorld(profile, seed=0, images=True, max_steps=spec.max_steps) if spec.record else None
    )
    for trial in spec.trials:
        record = trial in spec.record
        world = filming if record else plain
        rows.append(
            play_trial(world, agents, spec.scenario, spec.seed, trial, spec.epsilon, record)
        )
    return rows


def summarise(rows: list[dict], world: str) -> dict:
    """The contract's summary.json fields from trial rows."""
    n = len(rows)
    passes = sum(bool(r["passed"]) for r in rows)
    goals = sum(bool(r["scored"]) for r in rows)
    return {
        "trials": n,
        "world": world,
        "pass_success": passes,
        "shoot_success": goals,
        "collisions": int(sum(int(r["collisions"]) for r in rows)),
        "pass_rate": passes / n if n else 0.0,
        "shoot_rate": goals / n if n else 0.0,
    }


def check_agent(spec: str | None, role: str) -> str | None:
    """A policy folder must hold a policy of this role; a behaviour name must exist."""
    if spec is None:
        return None
    path = Path(spec)
    if path.exists():
        if not (path / "policy.json").is_file():
            raise BadInput(path, "not a policy folder (no policy.json)")
        from vslearn.rl.policy import load_policy

        policy = load_policy(path)
        if policy.role != role:
            raise BadInput(path, f"is a {policy.role} policy, given as --{role}")
        return str(path)
    from vslearn.world.behaviours import BEHAVIOURS

    if spec not in BEHAVIOURS:
        raise VslearnError(
            f"--{role}: {spec!r} is neither a policy folder nor a behaviour ({', '.join(sorted(BEHAVIOURS))})"
        )
    return spec


def play(
    agents: dict[str, str | None],
    world: str = "sim",
    trials: int = 100,
    seed: int = 0,
    scenario: str = "pass_shoot",
    epsilon: float = 0.0,
    record: int = 0,
    executor: str = "local",
    scheduler: str | None = None,
    workers: int | None = None,
    max_steps: int | None = None,
) -> list[dict]:
    """Play ``trials`` trials, split in chunks over the executor; rows in trial order."""
    if trials < 1:
        raise VslearnError("--trials must be at least 1")
    with get_executor(executor, scheduler, workers) as ex:
        n_chunks = max(1, min(trials, 4 * getattr(ex, "workers", 2)))
        chunks = [c.tolist() for c in np.array_split(np.arange(trials), n_chunks) if len(c)]
        film = list(range(min(record, trials)))
        specs = [
            TrialSpec(
                scenario,
                world,
                seed,
                chunk,
                agents,
                epsilon,
                [t for t in film if t in chunk],
                max_steps,
            )
            for chunk in chunks
        ]
        results = ex.map(run_trial_chunk, specs, description=f"trials ({world})")
    return [row for chunk in results for row in chunk]


def rows_table(rows: list[dict]) -> pa.Table:
    keys = [k for k in rows[0] if not k.startswith("_")]
    return pa.table({k: [r[k] for r in rows] for k in keys})


def evaluate(
    out: str | Path,
    passer: str | None = None,
    shooter: str | None = None,
    world: str = "sim",
    trials: int = 100,
    seed: int = 0,
    scenario: str = "pass_shoot",
    baseline: str = DEFAULT_BASELINE,
    training: list[str | Path] | None = None,
    samples: int = 1,
    executor: str = "local",
    scheduler: str | None = None,
    workers: int | None = None,
) -> dict:
    """Play the trials, write results.parquet, summary.json and report.md (+ PNGs) to ``out``."""
    from vslearn.world import load_profile

    profile = load_profile(world)  # fail early on an unknown world
    agents = {
        "passer": check_agent(passer, "passer") or check_agent(baseline, "passer"),
        "shooter": check_agent(shooter, "shooter") or check_agent(baseline, "shooter"),
    }
    rows = play(
        agents,
        world,
        trials,
        seed,
        scenario,
        record=samples,
        executor=executor,
        scheduler=scheduler,
        workers=workers,
    )
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary = summarise(rows, str(getattr(profile, "name", world)))
    summary["scenario"] = scenario
    summary["seed"] = seed
    summary["agents"] = agents
    from vslearn.stages.evaluate_report import write_report

    write_report(out, rows, summary, training or [])
    write_table_atomic(rows_table(rows), out / "results.parquet")
    write_json_atomic(out / "summary.json", summary)
    log(
        f"{out}: {summary['trials']} trials, pass {summary['pass_success']}, shoot {summary['shoot_success']}"
    )
    return summary
