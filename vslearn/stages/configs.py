"""The settings of the extract, evaluate and transfer stages, importable without the engines
(numpy, pyarrow, OpenCV, the world) that the stages load: the CLI builds its options from
them at start-up."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from vslearn.config import ADVANCED, check_choice, scenario_setting, seed_setting, setting
from vslearn.errors import VslearnError

SOURCES = ("images", "features")
DEFAULT_BASELINE = "scripted"
FLOOR = "random"  # the behaviour evaluate reports as the floor
REPORT = f"{ADVANCED}: report"


def parse_camera_topics(specs: list[str] | None) -> dict[str, str] | None:
    """``["TOPIC=OBSERVER", ...]`` -> {topic: observer}; a malformed entry is a usage error."""
    if not specs:
        return None
    mapping: dict[str, str] = {}
    for spec in specs:
        topic, sep, observer = spec.rpartition("=")
        if not sep or not topic.strip() or not observer.strip():
            raise VslearnError(
                f"--camera-topic {spec!r}: expected TOPIC=OBSERVER, e.g. /cam/image=shooter"
            )
        mapping[topic.strip()] = observer.strip()
    return mapping


@dataclass(frozen=True)
class ExtractConfig:
    """How ``vslearn extract`` reads the frames."""

    SECTION = "extract"

    source: str = setting(
        "images",
        "images (colour segmentation of the frames) or features (the logged geometry)",
        flag="--source",
    )
    camera_topics: dict[str, str] | None = setting(
        None,
        "TOPIC=OBSERVER (repeatable): which camera topics to read and whose they are",
        flag="--camera-topic",
        type=list[str],
        parse=lambda v: dict(v) if isinstance(v, dict) else parse_camera_topics(v),
        default_text="every camera topic, named after it",
    )
    colors: str | None = setting(
        None,
        "colour profile: a shipped name (sim, real, msl) or a FILE.toml",
        flag="--colors",
        fallback="sim",
    )
    skip_bad: bool = setting(
        False,
        "skip unreadable inputs (counted in the summary) instead of stopping",
        flag="--skip-bad",
    )

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise VslearnError(
                f"unknown --source {self.source!r} (choose from {', '.join(SOURCES)})"
            )


@dataclass(frozen=True)
class EvaluateConfig:
    """The trials ``vslearn evaluate`` plays."""

    SECTION = "evaluate"

    passer: str | None = setting(
        None,
        "passer policy folder (or a behaviour name)",
        flag="--passer",
        default_text="--baseline",
    )
    shooter: str | None = setting(
        None,
        "shooter policy folder (or a behaviour name)",
        flag="--shooter",
        default_text="--baseline",
    )
    world: str = setting("sim", "sim, real or a profile FILE.toml", flag="--world")
    trials: int = setting(100, "number of trials", flag="--trials")
    seed: int = seed_setting()
    scenario: str = scenario_setting()
    baseline: str = setting(
        DEFAULT_BASELINE,
        "behaviour of a role without a policy",
        flag="--baseline",
        panel=REPORT,
    )
    samples: int = setting(
        1,
        "trials filmed for the report (top view, camera strips)",
        flag="--samples",
        panel=REPORT,
    )
    compare: bool = setting(
        True,
        "also play the same trials with the given roles on --baseline and on random (the "
        "floor), reported beside the policies with the differences",
        flag="--with-baseline/--no-baseline",
        panel=REPORT,
    )

    def __post_init__(self) -> None:
        if self.trials < 1:
            raise VslearnError("--trials must be at least 1")


NOT_IN_PAPER = f"{ADVANCED}: not in the paper"
RELEARN = f"{ADVANCED}: re-learning"
RELEARN_ENVS = ("log", "model", "sim")


@dataclass
class TransferConfig:
    """The transfer's inputs and schedule (stored in summary.json)."""

    SECTION = "transfer"

    models: str | None = setting(
        None,
        "the simulation models (identify output)",
        flag="--models",
        type=Path,
        parse=str,
        default_text="required",
    )
    passer: str | None = setting(
        None,
        "the passer policy learned in simulation",
        flag="--passer",
        type=Path,
        parse=str,
        default_text="required",
    )
    shooter: str | None = setting(
        None,
        "the shooter policy learned in simulation",
        flag="--shooter",
        type=Path,
        parse=str,
        default_text="required",
    )
    out: str | None = setting(
        None,
        "folder for logs, models, policies, tables, report",
        flag="--out",
        type=Path,
        parse=str,
        default_text="required",
    )
    world: str = setting(
        "real", "real, a profile FILE.toml, or a folder of real-robot logs", flag="--world"
    )
    trials: int = setting(100, "data-collection trials (80 % greedy, 20 % random)", flag="--trials")
    eval_trials: int = setting(50, "greedy trials after re-learning", flag="--eval-trials")
    select_trials: int = setting(
        0,
        "before the evaluation the simulation and the re-learned pair each play this many "
        "greedy trials, and a robot keeps its re-learned policy only if that pair does as "
        "well at its task (0: deploy the re-learned policies)",
        flag="--select-trials",
        panel=NOT_IN_PAPER,
    )
    epsilon: float = setting(
        0.2, "share of random actions while collecting", flag="--epsilon", panel=RELEARN
    )
    seed: int = seed_setting()
    scenario: str = scenario_setting(RELEARN)
    relearn_env: str = setting(
        "log",
        "log (replay the new data), model, or sim (online in the target world)",
        flag="--relearn-env",
        panel=RELEARN,
    )
    relearn_episodes: int | None = setting(
        None,
        "training budget of the re-learning",
        flag="--relearn-episodes",
        panel=RELEARN,
        default_text="train's",
    )
    prior_cap: float | None = setting(
        None,
        "the simulation Q counts as at most this many samples per state-action",
        flag="--prior-cap",
        panel=RELEARN,
        default_text="its visit counts",
    )
    prior_min_count: int = setting(
        5,
        "state-actions with fewer new transitions keep the simulation Q (--relearn-env log)",
        flag="--prior-min-count",
        panel=RELEARN,
    )
    lmax: int | None = setting(
        None,
        "largest history length l of the re-identification",
        flag="--lmax",
        panel=RELEARN,
        default_text="the simulation models' search range",
    )
    nmax: int | None = setting(
        None,
        "largest state order n of the re-identification",
        flag="--nmax",
        panel=RELEARN,
        default_text="the simulation models' search range",
    )
    task_trials: int | None = setting(
        None,
        "greedy trials of each robot alone at its task (shooter in shoot, passer in pass), "
        "with its simulation and its deployed policy (0: skip)",
        flag="--task-trials",
        panel=NOT_IN_PAPER,
        default_text="--eval-trials",
    )

    def __post_init__(self) -> None:
        for name in ("models", "passer", "shooter", "out"):
            if getattr(self, name) is None:
                raise VslearnError(f"--{name} is required")
        if self.trials < 1 or self.eval_trials < 1:
            raise VslearnError("--trials and --eval-trials must be at least 1")
        if self.select_trials < 0:
            raise VslearnError("--select-trials must be >= 0")
        if self.task_trials is not None and self.task_trials < 0:
            raise VslearnError("--task-trials must be >= 0")
        if not 0 <= self.epsilon <= 1:
            raise VslearnError("--epsilon must be in [0, 1]")
        if any(v is not None and v < 1 for v in (self.lmax, self.nmax)):
            raise VslearnError("--lmax and --nmax must be at least 1")
        if self.prior_min_count < 1:
            raise VslearnError("--prior-min-count must be at least 1")
        if self.prior_cap is not None and self.prior_cap < 0:
            raise VslearnError("--prior-cap must be >= 0")
        check_choice(self.relearn_env, RELEARN_ENVS, "--relearn-env")
