"""The settings of the extract, evaluate and transfer stages, importable without the engines
(numpy, pyarrow, OpenCV, the world) that the stages load: the CLI builds its options from
them at start-up."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from vslearn.config import ADVANCED, check_choice, scenario_setting, seed_setting, setting
from vslearn.errors import VslearnError
from vslearn.shards import Shard, shard_setting

SOURCES = ("images", "features")
DEFAULT_BASELINE = "scripted"
FLOOR = "random"  # the behaviour evaluate reports as the floor
REPORT = f"{ADVANCED}: report"


def parse_camera_topics(specs: list[str] | None) -> dict[str, str] | None:
    """``["TOPIC=OBSERVER", ...]`` -> {topic: observer}: :func:`parse_topic_observers` where
    every camera must be named."""
    mapping = parse_topic_observers(specs, "--camera-topic")
    for spec, observer in (mapping or {}).items():
        if not observer:
            raise VslearnError(
                f"--camera-topic {spec!r}: expected TOPIC=OBSERVER, e.g. /cam/image=shooter"
            )
    return mapping


def parse_topic_observers(specs, flag: str) -> dict[str, str] | None:
    """``["TOPIC", "TOPIC=OBSERVER", ...]`` -> {topic: observer or ""} ("" = the log's only
    camera observer, resolved per log)."""
    if isinstance(specs, dict):
        return {str(k): str(v or "") for k, v in specs.items()} or None
    if isinstance(specs, str):
        specs = [specs]
    if not specs:
        return None
    mapping: dict[str, str] = {}
    for spec in specs:
        topic, sep, observer = str(spec).rpartition("=")
        if not sep:
            topic, observer = str(spec), ""
        if not topic.strip() or (sep and not observer.strip()):
            raise VslearnError(f"{flag} {spec!r}: expected TOPIC or TOPIC=OBSERVER")
        mapping[topic.strip()] = observer.strip()
    return mapping


def parse_fields(text) -> tuple[str, ...] | None:
    """'a.b, c.d' (or a list in a config file) -> ('a.b', 'c.d')."""
    if text is None:
        return None
    items = text if isinstance(text, list | tuple) else str(text).split(",")
    fields = tuple(str(f).strip() for f in items if str(f).strip())
    bad = [f for f in fields if any(not part for part in f.split("."))]
    if not fields or bad:
        raise VslearnError(
            f"--command-fields {text!r}: expected field paths like linear.x,angular.z"
        )
    return fields


FOREIGN = f"{ADVANCED}: foreign logs"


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
    command_topics: dict[str, str] | None = setting(
        None,
        "TOPIC[=OBSERVER] (repeatable): commands from Twist, TwistStamped, "
        "AckermannDriveStamped, Joy or JSON messages into float columns cmd_<field>, held from "
        "the last message at or before each frame",
        flag="--command-topic",
        type=list[str],
        parse=lambda v: parse_topic_observers(v, "--command-topic"),
        default_text="vslearn's /ROBOT/cmd only",
    )
    command_fields: tuple[str, ...] | None = setting(
        None,
        "the numeric fields of the command messages, by path (a.b,c.d)",
        flag="--command-fields",
        type=str,
        parse=parse_fields,
        default_text="per message type",
        panel=FOREIGN,
    )
    command_max_age: float | None = setting(
        None,
        "a command older than this many seconds at a frame is missing (NaN)",
        flag="--command-max-age",
        type=float,
        default_text="no limit",
        panel=FOREIGN,
    )
    reward_topics: dict[str, str] | None = setting(
        None,
        "TOPIC[=OBSERVER] (repeatable): std_msgs numbers or Bool (or JSON with a reward key), "
        "summed over the messages since the previous frame",
        flag="--reward-topic",
        type=list[str],
        parse=lambda v: parse_topic_observers(v, "--reward-topic"),
        default_text="the /episode records",
    )
    episode_gap: float | None = setting(
        None,
        "a time gap between frames longer than this many seconds starts a new episode",
        flag="--episode-gap",
        type=float,
        default_text="one episode per file",
        panel=FOREIGN,
    )
    episode_topic: str | None = setting(
        None,
        "each message on this topic starts a new episode",
        flag="--episode-topic",
        default_text="one episode per file",
        panel=FOREIGN,
    )
    shard: Shard | None = shard_setting("input files (one file is not split)")

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise VslearnError(
                f"unknown --source {self.source!r} (choose from {', '.join(SOURCES)})"
            )
        for flag, value in (
            ("--command-max-age", self.command_max_age),
            ("--episode-gap", self.episode_gap),
        ):
            if value is not None and not value > 0:
                raise VslearnError(f"{flag} must be a positive number of seconds, got {value}")
        if self.command_fields is not None and not self.command_topics:
            raise VslearnError("--command-fields needs --command-topic")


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
    world: str = setting("sim", "sim, real, harsh or a profile FILE.toml", flag="--world")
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
    shard: Shard | None = shard_setting("trials")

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
        "before the evaluation each robot plays this many greedy trials of its own task "
        "alone with its simulation and its re-learned policy on the same starts, and keeps "
        "the re-learned one only if it is significantly better on those paired trials "
        "(one-sided exact McNemar test, p < --select-alpha), else it plays its simulation "
        "policy (0: deploy the re-learned policies)",
        flag="--select-trials",
        panel=NOT_IN_PAPER,
    )
    select_alpha: float = setting(
        0.05,
        "significance level of the --select-trials guard: the chance of keeping a "
        "re-learned policy that is no better than the simulation one",
        flag="--select-alpha",
        panel=NOT_IN_PAPER,
    )
    epsilon: float = setting(
        0.2, "share of random actions while collecting", flag="--epsilon", panel=RELEARN
    )
    seed: int = seed_setting()
    scenario: str = scenario_setting(RELEARN)
    relearn_env: str | None = setting(
        None,
        "log (replay the new data), model, or sim (online in the target world); a ppo "
        "policy re-learns in sim only",
        flag="--relearn-env",
        panel=RELEARN,
        default_text="log; sim for a ppo policy",
    )
    relearn_episodes: int | None = setting(
        None,
        "training budget of the re-learning",
        flag="--relearn-episodes",
        panel=RELEARN,
        default_text="train's; a ppo policy: 4000",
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
        if not 0 < self.select_alpha < 1:
            raise VslearnError("--select-alpha must be in (0, 1)")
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
        if self.relearn_env is not None:
            check_choice(self.relearn_env, RELEARN_ENVS, "--relearn-env")
