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
from vslearn.logs.tables import write_table_atomic
from vslearn.parallel import get_executor
from vslearn.progress import log
from vslearn.rl.evaluation import make_agent, play_trial, summarise
from vslearn.stages.configs import DEFAULT_BASELINE, REPORT, EvaluateConfig  # noqa: F401

SUMMARY_KEYS = (
    "trials",
    "world",
    "pass_success",
    "shoot_success",
    "collisions",
    "pass_rate",
    "shoot_rate",
)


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


def run_trial_chunk(spec: TrialSpec) -> list[dict]:
    """Play ``spec.trials`` (a worker task)."""
    from vslearn.world import SoccerWorld, load_world_profile

    profile = load_world_profile(spec.world)
    agents = {role: make_agent(s, role) for role, s in spec.agents.items()}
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
    import vslearn.rl.policy  # noqa: F401 - registers the "policy" behaviour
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
        log(
            f"evaluate: {trials} trial(s) of {scenario} in world {world}, in {len(specs)} "
            f"chunk(s) over {getattr(ex, 'workers', None) or 'dask'} worker(s)"
        )
        results = ex.map(
            run_trial_chunk,
            specs,
            f"evaluate ({world})",
            unit="trials",
            sizes=[len(s.trials) for s in specs],
        )
    return [row for chunk in results for row in chunk]


def rows_table(rows: list[dict]) -> pa.Table:
    keys = [k for k in rows[0] if not k.startswith("_")]
    return pa.table({k: [r[k] for r in rows] for k in keys})


def evaluate(
    config: EvaluateConfig,
    out: str | Path,
    *,
    training: list[str | Path] | None = None,
    executor: str = "local",
    scheduler: str | None = None,
    workers: int | None = None,
) -> dict:
    """Play the trials, write results.parquet, summary.json and report.md (+ PNGs) to ``out``;
    ``training``: training folders whose learning curves go in the report."""
    c = config
    passer, shooter, world, trials, seed = c.passer, c.shooter, c.world, c.trials, c.seed
    scenario, baseline, samples = c.scenario, c.baseline, c.samples
    from vslearn.world import load_world_profile

    profile = load_world_profile(world)  # fail early on an unknown world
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
    from vslearn.report.evaluate import write_report

    write_report(out, rows, summary, training or [])
    write_table_atomic(rows_table(rows), out / "results.parquet")
    write_json_atomic(out / "summary.json", summary)
    log(
        f"{out}: {summary['trials']} trials, pass {summary['pass_success']}, shoot {summary['shoot_success']}"
    )
    return summary
