"""``vslearn pipeline``: the paper's whole experiment as the chain of commands a user would
type (collect, identify, train the passer then the shooter, evaluate, transfer), each
stage's output under one folder, then one report.

The pipeline only orchestrates: every step is a command line of the public CLI, run in
this process, so its files are exactly those a user gets by hand, and the report lists the
lines. ``pipeline.json`` records each step's key (a hash of its command line, of a
``--config`` file it names, of the keys of the steps it reads and of vslearn's version); a
rerun skips a step whose key and outputs are unchanged and redoes a changed one and
everything after it.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import shlex
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from vslearn.config import check_choice, seed_setting, setting
from vslearn.errors import VslearnError
from vslearn.logs.outputs import locks_output
from vslearn.progress import log

STATE_FILE = "pipeline.json"
STEP_OUTPUT = "steps"  # each step's stdout, as NAME.txt
TRAIN_SETTINGS = "train.toml"  # the budget's train settings that have no flag


@dataclass(frozen=True)
class Budget:
    """What a budget asks of each stage (and what it cost, measured, for the help)."""

    cost: str
    collect_episodes: int
    passer_episodes: int | None  # None: train's own default
    shooter_episodes: int | None
    restarts: int | None
    split_episodes: int | None
    train_settings: dict = field(default_factory=dict)  # settings without a flag (TOML)
    trials: int = 200
    transfer_trials: int = 100
    transfer_eval_trials: int = 50
    relearn_episodes: int | None = None
    steps: int | None = None  # collect's steps per episode (None: the scenario's)


BUDGETS = {
    "smoke": Budget(
        cost="about 1 min: checks an install, its figures mean nothing",
        collect_episodes=6,
        steps=60,
        passer_episodes=12,
        shooter_episodes=12,
        restarts=1,
        split_episodes=0,
        train_settings={
            "warmup_episodes": 2,
            "eval_points": 1,
            "eval_episodes": 2,
            "select_episodes": 2,
        },
        trials=6,
        transfer_trials=8,
        transfer_eval_trials=4,
        relearn_episodes=2,
    ),
    "quick": Budget(
        cost="about 4 min on 2 cores (measured)",
        collect_episodes=40,
        passer_episodes=300,
        shooter_episodes=500,
        restarts=1,
        split_episodes=0,
        train_settings={"eval_points": 5, "eval_episodes": 20, "select_episodes": 50},
        trials=50,
        transfer_trials=40,
        transfer_eval_trials=20,
        relearn_episodes=100,
    ),
    "paper": Budget(
        cost="about 1 h on 2 cores (estimated from the rates of quick)",
        collect_episodes=100,
        passer_episodes=None,
        shooter_episodes=None,
        restarts=None,
        split_episodes=None,
        trials=200,
        transfer_trials=100,
        transfer_eval_trials=50,
    ),
    "full": Budget(
        cost="about 1.5 h on 2 cores (estimated)",
        collect_episodes=300,
        passer_episodes=None,
        shooter_episodes=None,
        restarts=5,
        split_episodes=None,
        trials=500,
        transfer_trials=200,
        transfer_eval_trials=200,
    ),
}


def _budget_help() -> str:
    return "; ".join(f"{name}: {b.cost}" for name, b in BUDGETS.items())


@dataclass(frozen=True)
class PipelineConfig:
    """The experiment ``vslearn pipeline`` runs."""

    SECTION = "pipeline"

    out: str | None = setting(
        None,
        "folder for every stage's output and the report",
        flag="--out",
        type=Path,
        parse=str,
        default_text="required",
    )
    budget: str = setting("quick", f"{', '.join(BUDGETS)} ({_budget_help()})", flag="--budget")
    world: str = setting("sim", "the simulation world: sim or a profile FILE.toml", flag="--world")
    target_world: str = setting(
        "real",
        "the world the policies transfer to: real or a profile FILE.toml",
        flag="--target-world",
    )
    seed: int = seed_setting()
    force: bool = setting(False, "redo every stage, even the finished ones", flag="--force")

    def __post_init__(self) -> None:
        if self.out is None:
            raise VslearnError("--out is required")
        check_choice(self.budget, tuple(BUDGETS), "--budget")


@dataclass(frozen=True)
class Step:
    """One command line of the chain, the folders it writes and the steps it reads."""

    name: str
    argv: list[str]
    outputs: list[str]
    reads: tuple[str, ...] = ()

    @property
    def command(self) -> str:
        return shlex.join(["vslearn", *self.argv])


def plan(config: PipelineConfig, execution: list[str] | None = None) -> list[Step]:
    """The chain's command lines for the config's budget (``execution``: the executor
    options passed to the stages that fan out)."""
    b = BUDGETS[config.budget]
    d = Path(config.out)
    ex = list(execution or [])
    seed = config.seed

    def opt(flag: str, value) -> list[str]:
        return [] if value is None else [flag, str(value)]

    # the paper's schedule: its transfer re-learns the Q tables of the paper's learner
    train_common = ["--models", str(d / "models"), "--learner", "paper"]
    train_common += opt("--restarts", b.restarts) + opt("--split-episodes", b.split_episodes)
    if b.train_settings:
        train_common += ["--config", str(d / TRAIN_SETTINGS)]
    world = ["--world", config.world]
    steps = [
        Step(
            f"collect_{scenario}",
            ["collect", "--out", str(d / "logs" / scenario), "--episodes", str(b.collect_episodes)]
            + ["--behaviour", "random", "--scenario", scenario, "--no-images"]
            + opt("--steps", b.steps)
            + world
            + ["--seed", str(seed + i)]
            + ex,
            [f"logs/{scenario}"],
        )
        for i, scenario in enumerate(("pass", "shoot"))
    ]
    steps += [
        Step(
            "identify",
            ["identify", str(d / "logs"), "--out", str(d / "models"), "--lmax", "4", "--nmax", "6"]
            + ex,
            ["models"],
            ("collect_pass", "collect_shoot"),
        ),
        Step(
            "train_passer",
            ["train", *train_common, "--role", "passer", "--out", str(d / "passer")]
            + opt("--episodes", b.passer_episodes)
            + world
            + ["--seed", str(seed)],
            ["passer"],
            ("identify",),
        ),
        Step(
            "train_shooter",
            ["train", *train_common, "--role", "shooter", "--passer", str(d / "passer")]
            + ["--out", str(d / "shooter")]
            + opt("--episodes", b.shooter_episodes)
            + world
            + ["--seed", str(seed + 1)],
            ["shooter"],
            ("identify", "train_passer"),
        ),
        Step(
            "evaluate",
            ["evaluate", "--passer", str(d / "passer"), "--shooter", str(d / "shooter")]
            + ["--out", str(d / "evaluate"), "--trials", str(b.trials)]
            + world
            + ["--seed", str(seed + 2)]
            + ["--training", str(d / "passer"), "--training", str(d / "shooter")]
            + ex,
            ["evaluate"],
            ("train_passer", "train_shooter"),
        ),
        Step(
            "transfer",
            ["transfer", "--models", str(d / "models"), "--passer", str(d / "passer")]
            + ["--shooter", str(d / "shooter"), "--out", str(d / "transfer")]
            + ["--world", config.target_world, "--trials", str(b.transfer_trials)]
            + ["--eval-trials", str(b.transfer_eval_trials)]
            + opt("--relearn-episodes", b.relearn_episodes)
            + ["--seed", str(seed + 3)]
            + ex,
            ["transfer"],
            ("identify", "train_passer", "train_shooter"),
        ),
    ]
    return steps


def _key(step: Step, keys: dict[str, str]) -> str:
    """The step's command line, the keys of the steps it reads, the text of any --config
    file it names, and vslearn's version."""
    from vslearn import __version__

    configs = [
        Path(step.argv[i + 1]).read_text()
        for i, arg in enumerate(step.argv[:-1])
        if arg == "--config" and Path(step.argv[i + 1]).is_file()
    ]
    text = json.dumps(
        {
            "argv": step.argv,
            "reads": [keys[r] for r in step.reads],
            "configs": configs,
            "version": __version__,
        },
        sort_keys=True,
    )
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _read_state(path: Path) -> dict:
    if not path.is_file():
        return {}
    try:
        state = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}  # an unreadable record: every step is redone
    return state.get("steps", {}) if isinstance(state, dict) else {}


def _write_state(out: Path, config: PipelineConfig, steps: dict) -> None:
    from vslearn.logs.artifacts import write_json_atomic

    write_json_atomic(
        out / STATE_FILE,
        {
            "budget": config.budget,
            "world": config.world,
            "target_world": config.target_world,
            "seed": config.seed,
            "steps": steps,
        },
    )


def _train_settings(out: Path, budget: Budget) -> None:
    """The budget's train settings without a flag, as the TOML file train reads."""
    from vslearn.logs.artifacts import write_bytes_atomic

    if not budget.train_settings:
        return
    text = "# written by vslearn pipeline: the budget's train settings that have no flag\n"
    text += "[train]\n" + "".join(f"{k} = {v!r}\n" for k, v in budget.train_settings.items())
    write_bytes_atomic(out / TRAIN_SETTINGS, text.encode())


@locks_output("pipeline", lambda args: args["config"].out)
def run_pipeline(
    config: PipelineConfig,
    runner: Callable[[list[str]], int],
    execution: list[str] | None = None,
) -> dict:
    """Run (or resume) the chain with ``runner`` (the CLI: argv -> exit code); returns the
    state of every step. A failed step stops the chain with its exit code in ``failed``."""
    out = Path(config.out)
    if out.exists() and not out.is_dir():
        raise VslearnError(f"--out {out}: exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    (out / STEP_OUTPUT).mkdir(exist_ok=True)
    _train_settings(out, BUDGETS[config.budget])
    steps = plan(config, execution)
    recorded = {} if config.force else _read_state(out / STATE_FILE)
    state: dict[str, dict] = {}
    keys: dict[str, str] = {}
    result = {"out": str(out), "budget": config.budget, "steps": state, "ran": [], "failed": None}
    log(
        f"pipeline: budget {config.budget}, {BUDGETS[config.budget].cost}: "
        f"{', '.join(s.name for s in steps)} into {out}"
    )
    for i, step in enumerate(steps, 1):
        keys[step.name] = key = _key(step, keys)
        done = recorded.get(step.name, {})
        finished = done.get("key") == key and done.get("status") == "done"
        if finished and all((out / o).exists() for o in step.outputs):
            state[step.name] = done
            log(f"pipeline: {i}/{len(steps)} {step.name}: unchanged, kept")
            continue
        if step.argv[0] == "collect":
            # collect adds to its folder (and refuses episodes of other settings): its old
            # episodes go; every other stage replaces its output whole only once it succeeds,
            # so a failed step keeps its last good output
            for o in step.outputs:
                shutil.rmtree(out / o, ignore_errors=True)
        log(f"pipeline: {i}/{len(steps)} {step.name}: {step.command}")
        result["ran"].append(step.name)
        t0 = time.perf_counter()
        captured = io.StringIO()
        with contextlib.redirect_stdout(captured):
            code = runner(step.argv)
        seconds = round(time.perf_counter() - t0, 1)
        (out / STEP_OUTPUT / f"{step.name}.txt").write_text(captured.getvalue())
        state[step.name] = {
            "key": key,
            "command": step.command,
            "status": "done" if code == 0 else f"failed (exit {code})",
            "seconds": seconds,
        }
        _write_state(out, config, state)
        if code != 0:
            result["failed"] = {"step": step.name, "code": code}
            return result
        log(f"pipeline: {step.name} done in {seconds:.0f} s")
    _write_state(out, config, state)
    from vslearn.report.pipeline import write_pipeline_report

    result["report"] = str(write_pipeline_report(out, config.budget, steps, state))
    return result
