"""``TrainConfig``: every setting of a training run, declared once.

The fields with a flag are ``vslearn train``'s options (with their help and panels); the
others can be set from a ``--config`` TOML file or the library. The config is stored in
policy.json and checked on ``--resume``.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from vslearn.actions import DEFAULT_ACTIONS
from vslearn.config import ADVANCED, check_choice, fallback, nested, seed_setting, setting
from vslearn.errors import VslearnError
from vslearn.rl.discretise import LOST_CODES
from vslearn.rl.estimator import MAX_CARRY
from vslearn.rl.modular import COMPOSITE_SCENARIO, TASK, soccer_role
from vslearn.rl.ppo import PPOSettings
from vslearn.rl.qlearning import Schedule

ROLES = ("passer", "shooter")
ENVS = ("sim", "log", "model")
#: paper: modular Q-learning on bins of the CVA states; ppo: a neural policy on the states;
#: auto: ppo where it can learn (passer or shooter in the world, from no --init-policy or a
#: ppo one), else paper
LEARNERS = ("auto", "paper", "ppo")
#: the paper learner's own options, with the flag that sets them: ppo refuses them when given
PAPER_ONLY = {
    "restarts": "--restarts",
    "split_episodes": "--split-episodes",
    "dims": "--dims",
    "bins": "--bins",
    "tilings": "--tilings",
    "lost_codes": "--lost-codes",
    "area_min_spread": "--area-min-spread",
    "init_mode": "--init-mode",
    "prior_cap": "--prior-cap",
    "prior_min_count": "--prior-min-count",
}
PAPER_ONLY_SCHEDULE = {"gamma": "--gamma", "exploration": "--exploration", "epsilon0": "--epsilon"}
#: --learner ppo: learning episodes per role (its default budget, --env sim)
PPO_EPISODES = {"passer": 10000, "shooter": 20000}
#: --learner ppo: the occlusion carry-over of its inputs unless --carry is given
PPO_CARRY = 10
#: how --init-policy initialises: map its Q onto new models, continue the policy itself, or
#: continue it on grown models rebased onto its state basis
INIT_MODES = ("map", "continue", "rebase")
#: share of the episode budget per phase.
PHASE_SHARE = {
    "passer": (("pass", 1.0),),
    "shooter": (("shoot", 0.6), ("avoid", 0.1), ("composite", 0.3)),
}
#: default budgets per env and role (episodes over all phases; log: sweeps per phase)
DEFAULT_EPISODES = {
    "sim": {"passer": 2000, "shooter": 4000},
    "model": {"passer": 3000, "shooter": 4000},
    "log": {"passer": 300, "shooter": 300},
}
#: the settings a warm start takes from its --init-policy unless they are given
INHERITED = ("dims", "bins", "lost_codes", "tilings", "carry")

METHOD = f"{ADVANCED}: method"
WARM = f"{ADVANCED}: warm start"
EXPERIMENT = f"{ADVANCED}: experiments"
ENVIRONMENT = f"{ADVANCED}: environment"


def policy_learner(folder) -> str:
    """The learner of a policy folder ("paper" when its policy.json does not say, or cannot
    be read: the warm start's checked read then says why)."""
    from vslearn.errors import BadInput
    from vslearn.logs.artifacts import read_json

    try:
        doc = read_json(Path(folder) / "policy.json")
    except BadInput:
        return "paper"
    return "ppo" if isinstance(doc, dict) and doc.get("learner") == "ppo" else "paper"


def _given(obj, fields, name: str) -> bool:
    """Whether ``obj.name`` was set away from its field's default."""
    f = fields[name]
    default = f.default if f.default_factory is dataclasses.MISSING else f.default_factory()
    return getattr(obj, name) != default


def parse_bins(bins) -> int | list[int]:
    """4, [3, 5] or "3,5" -> 4 or [3, 5] (bins per state component; the last repeats)."""
    if isinstance(bins, str):
        try:
            bins = [int(b) for b in bins.split(",") if b.strip()]
        except ValueError:
            raise VslearnError(
                f"--bins must be a count or a comma list of counts, got {bins!r}"
            ) from None
    values = [int(bins)] if np.isscalar(bins) else [int(b) for b in bins]
    if not values or min(values) < 1:
        raise VslearnError(f"--bins must be >= 1, got {bins!r}")
    return values[0] if len(values) == 1 else values


def _path_text(value) -> str | None:
    return None if value is None else str(value)


@dataclass
class TrainConfig:
    """Everything that decides a training run.

    ``None`` in ``episodes`` is the env's and role's default budget; in ``dims``, ``bins``,
    ``lost_codes``, ``tilings`` and the schedule's ``shaping`` it is the default, or on a warm
    start (``init_policy``) the policy's own, filled by :func:`vslearn.rl.warm_start.inherit`.
    """

    SECTION = "train"

    role: str | None = setting(
        None,
        "passer or shooter, or the observer of your own robot's table (one task module "
        "rewarded by its reward column or --task; --env log or model)",
        flag="--role",
        default_text="required",
    )
    env: str = setting(
        "sim",
        "sim (pymunk world), log (replay --data), model (Dyna rollouts of the models)",
        flag="--env",
    )
    learner: str = setting(
        "auto",
        "ppo (a neural policy on the whole CVA states, trained by PPO: passer or shooter, "
        "--env sim only, as it learns from its own play; --init-policy: a ppo policy to go on "
        "from; no transfer re-learning), paper (the paper's modular Q-learning on bins of the "
        "CVA states: every env, your own robot, Q warm starts) or auto: ppo where it can "
        "learn, else paper",
        flag="--learner",
        panel=METHOD,
    )
    episodes: int | None = setting(
        None,
        "learning episodes of one run over all phases, shared among them; a module phase "
        "runs --restarts times, and greedy evaluation, selection and split-guard episodes "
        "come on top (train prints the plan and its total first; --env log: replay sweeps "
        "per phase)",
        flag="--episodes",
        default_text=", ".join(
            f"{env} {budget['passer']}/{budget['shooter']}"
            for env, budget in DEFAULT_EPISODES.items()
        )
        + " (passer/shooter); --learner ppo: "
        + "/".join(str(PPO_EPISODES[r]) for r in ROLES),
    )
    seed: int = seed_setting()
    actions: int | None = setting(
        None,
        "your own robot: its discrete actions are the k-means centres of this many logged "
        "commands (the soccer robots have their 7)",
        flag="--actions",
        panel=METHOD,
        default_text=f"{DEFAULT_ACTIONS} for your own robot",
    )
    reward_column: str = setting(
        "reward",
        "your own robot: the table column its rewards are read from (the soccer robots have "
        "their paper rewards)",
        flag="--reward-column",
        panel=METHOD,
    )
    task: str | None = setting(
        None,
        "your own robot: a TOML task file of reward rules on the table's feature columns "
        "(when, frames, value, done) that gives its rewards instead of a column",
        flag="--task",
        panel=METHOD,
        type=Path,
        parse=_path_text,
        default_text="none",
    )
    dims: int | None = setting(
        None,
        "CVA state components used per target",
        flag="--dims",
        panel=METHOD,
        default_text="2, or the --init-policy's",
        fallback=2,
    )
    bins: int | list[int] | None = setting(
        None,
        "bins per state component, or a comma list per component, at data quantiles; the "
        "second count goes to the component that carries the image column",
        flag="--bins",
        panel=METHOD,
        type=str,
        parse=parse_bins,
        default_text="2,5, or the --init-policy's",
        fallback=[2, 5],  # distance, image column: both robots aim the ball
    )
    bin_method: str = "quantile"
    tilings: int | None = setting(
        None,
        "tile coding: T copies of the bins, each shifted by a fraction of a bin; Q is their "
        "mean (1: plain tabular Q)",
        flag="--tilings",
        panel=METHOD,
        default_text="1, or the --init-policy's",
        fallback=1,
    )
    lost_codes: int | None = setting(
        None,
        "codes for a lost target: 3 (unseen, lost on the low / high image side) or 1",
        flag="--lost-codes",
        panel=METHOD,
        default_text="3, or the --init-policy's",
        fallback=3,
    )
    carry: int | None = setting(
        None,
        "steps a target that left the image keeps a state predicted by its model before it "
        "is lost (occlusion carry-over; 0: lost at once, the paper)",
        flag="--carry",
        panel=METHOD,
        default_text="0, or the --init-policy's",
        fallback=0,
    )
    warmup_episodes: int = 20  # random-action episodes per scenario to place the bins (sim)
    kernel_fraction: float = 0.2
    kernel_coverage: float = 0.9
    kernel_min_spread: float = 0.1  # kernel states: Q spread >= this x the largest |reward|
    area_min_spread: float = setting(
        0.5,
        "shooter: a module takes over only where its Q spread at the state is at least this "
        "times its largest |reward| (0: the kernel distance alone decides)",
        flag="--area-min-spread",
        panel=EXPERIMENT,
    )
    horizon: int = 40  # model env rollout length
    eval_points: int = 10  # greedy evaluations per run of an online phase (0: keep the last Q)
    eval_episodes: int = 50  # episodes per greedy evaluation
    restarts: int = setting(
        3,
        "online: learn each module this many times from its start and keep the best greedy "
        "snapshot of all the runs: a module phase plays this many times its share of "
        "--episodes and its evaluations, plus select_episodes (200) greedy episodes per run "
        "that rank them (the composite phase runs once)",
        flag="--restarts",
        panel=EXPERIMENT,
    )
    select_episodes: int = 200  # fresh episodes on which each restart's best snapshot is scored
    split_episodes: int = setting(
        200,
        "shooter: keep the modular split only if it scores at least its shoot module alone "
        "over this many fresh shoot episodes (0: always keep it)",
        flag="--split-episodes",
        panel=EXPERIMENT,
    )
    init_policy: str | None = setting(
        None,
        "start from this policy folder of the same role (e.g. sim -> real): the paper's "
        "learner maps its Q tables, ppo goes on from its net",
        flag="--init-policy",
        panel=WARM,
        type=Path,
        parse=_path_text,
        default_text="none",
    )
    init_mode: str = setting(
        "map",
        "with --init-policy: map its Q onto the --models' states (from the --data rows), "
        "continue the policy itself (--models: its own models/ folder), or rebase: continue "
        "it on the --models whose order grew, expressed in its state basis (needs --data)",
        flag="--init-mode",
        panel=WARM,
    )
    prior_cap: float | None = setting(
        None,
        "with --init-policy: its Q counts as at most this many samples per state-action",
        flag="--prior-cap",
        panel=WARM,
        default_text="its visit counts",
    )
    prior_min_count: int = setting(
        5,
        "--env log with --init-policy: state-actions with fewer logged transitions keep the "
        "initial Q",
        flag="--prior-min-count",
        panel=WARM,
    )
    composite_scenarios: list[str] = field(default_factory=lambda: [COMPOSITE_SCENARIO])
    world: str = setting(
        "sim",
        "world profile for --env sim: sim, real or FILE.toml",
        flag="--world",
        panel=ENVIRONMENT,
    )
    schedule: Schedule = nested(lambda: Schedule(shaping=None))
    ppo: PPOSettings = nested(PPOSettings)

    def __post_init__(self) -> None:
        if self.role is None:
            raise VslearnError("--role is required: passer or shooter")
        if not isinstance(self.role, str) or not self.role.strip() or "/" in self.role:
            raise VslearnError(
                f"--role must be passer, shooter or an observer name, got {self.role!r}"
            )
        if self.env not in ENVS:
            raise VslearnError(f"--env must be one of {', '.join(ENVS)}, got {self.env!r}")
        check_choice(self.init_mode, INIT_MODES, "--init-mode")
        check_choice(self.learner, LEARNERS, "--learner")
        if self.learner == "auto":
            warm = self.init_policy is None or policy_learner(self.init_policy) == "ppo"
            can = soccer_role(self.role) and self.env == "sim" and warm
            self.learner = "ppo" if can else "paper"
        if self.learner == "ppo":
            self._check_ppo()
        if soccer_role(self.role):
            if self.actions is not None:
                raise VslearnError(
                    "--actions is for your own robot's table: the soccer robots have their 7"
                )
            if self.task is not None or self.reward_column != "reward":
                raise VslearnError(
                    f"--task and --reward-column are for your own robot's table: --role "
                    f"{self.role} keeps the paper's rewards"
                )
        else:
            if self.env == "sim":
                raise VslearnError(
                    f"--role {self.role}: the sim world trains passer or shooter; train your "
                    "own robot (an observer of your table) with --env log or model --data TABLE"
                )
            if self.init_policy is not None:
                raise VslearnError("--init-policy is for the soccer robots (passer, shooter)")
            if self.task is not None and self.reward_column != "reward":
                raise VslearnError("give --task or --reward-column, not both")
            if not isinstance(self.reward_column, str) or not self.reward_column:
                raise VslearnError(
                    f"--reward-column must be a column name, got {self.reward_column!r}"
                )
            self.actions = DEFAULT_ACTIONS if self.actions is None else int(self.actions)
            # no success event to score greedy snapshots or restarts by: the last Q is kept
            self.eval_points = 0
            if self.actions < 1:
                raise VslearnError(f"--actions must be >= 1, got {self.actions}")
        if self.episodes is None and self.learner == "ppo":
            self.episodes = PPO_EPISODES[self.role]
        if self.episodes is None:
            budget = DEFAULT_EPISODES[self.env]
            self.episodes = budget.get(self.role, budget["passer"])
        if int(self.episodes) < 1:
            raise VslearnError("--episodes must be >= 1")
        if self.init_policy is None:
            if self.init_mode in ("continue", "rebase"):
                raise VslearnError(f"--init-mode {self.init_mode} needs --init-policy")
            self.fill_defaults()
        if self.bins is not None:
            self.bins = parse_bins(self.bins)
        if self.lost_codes is not None and self.lost_codes not in LOST_CODES:
            raise VslearnError(f"--lost-codes must be 1 or 3, got {self.lost_codes}")
        if self.prior_min_count < 1:
            raise VslearnError(f"--prior-min-count must be >= 1, got {self.prior_min_count}")
        if self.prior_cap is not None and self.prior_cap < 0:
            raise VslearnError(f"--prior-cap must be >= 0, got {self.prior_cap}")
        if not self.area_min_spread >= 0:
            raise VslearnError(f"--area-min-spread must be >= 0, got {self.area_min_spread}")
        if int(self.restarts) < 1:
            raise VslearnError(f"--restarts must be >= 1, got {self.restarts}")
        if int(self.select_episodes) < 1:
            raise VslearnError(f"select_episodes must be >= 1, got {self.select_episodes}")
        if int(self.split_episodes) < 0:
            raise VslearnError(f"--split-episodes must be >= 0, got {self.split_episodes}")
        if self.carry is not None and not 0 <= int(self.carry) <= MAX_CARRY:
            raise VslearnError(f"--carry must be in 0..{MAX_CARRY}, got {self.carry}")
        if self.tilings is not None and int(self.tilings) < 1:
            raise VslearnError(f"--tilings must be >= 1, got {self.tilings}")

    def _check_ppo(self) -> None:
        """What --learner ppo cannot do, refused before anything runs."""
        if not soccer_role(self.role):
            raise VslearnError(
                f"--learner ppo trains passer or shooter in the sim world, not {self.role!r} "
                "(your own robot: --learner paper with --env log or model)"
            )
        if self.env != "sim":
            raise VslearnError(
                f"--learner ppo learns from its own play in the world: --env sim, not {self.env}"
            )
        defaults = TrainConfig.__dataclass_fields__
        given = [f for name, f in PAPER_ONLY.items() if _given(self, defaults, name)]
        schedule = Schedule.__dataclass_fields__
        given += [f for n, f in PAPER_ONLY_SCHEDULE.items() if _given(self.schedule, schedule, n)]
        if given:
            raise VslearnError(
                f"{', '.join(given)}: the paper learner's, and this trains with ppo "
                "(add --learner paper)"
            )
        if self.carry is None and self.init_policy is None:  # a warm start: the policy's
            self.carry = PPO_CARRY
        self.ppo.check()
        if self.role != "shooter" and float(self.ppo.full_play) > 0:
            raise VslearnError("ppo.full_play is the shooter's (full play with its --passer)")

    def fill_defaults(self) -> None:
        """The defaults of the settings a warm start would otherwise take from its policy."""
        for name in INHERITED:
            if getattr(self, name) is None:
                setattr(self, name, copy.copy(fallback(TrainConfig, name)))
        if self.schedule.shaping is None:
            self.schedule = dataclasses.replace(self.schedule, shaping=Schedule().shaping)

    def runs(self, phase: str) -> int:
        """Independent runs of a phase: ``restarts`` for an online module, else one."""
        if self.env == "log" or phase == "composite" or not soccer_role(self.role):
            return 1  # your own robot: no success event to rank restarts by
        return int(self.restarts)

    def run_span(self, pi: int) -> int:
        """Learning episodes of one run of phase ``pi`` (its episodes over its runs)."""
        name, n = self.phases()[pi]
        return n // self.runs(name)

    def phases(self) -> list[tuple[str, int]]:
        """(phase, episodes) in order; an online module phase counts all its restarts."""
        shares = PHASE_SHARE.get(self.role, ((TASK, 1.0),))
        if self.env == "log":
            return [(name, self.episodes) for name, _ in shares]
        counts = [max(1, int(round(self.episodes * s))) for _, s in shares]
        counts[-1] = max(1, self.episodes - sum(counts[:-1]))
        return [(name, c * self.runs(name)) for (name, _), c in zip(shares, counts, strict=True)]

    def evaluations_per_run(self, span: int) -> int:
        """Greedy evaluations in an online run of ``span`` episodes (``eval_points`` evenly
        spaced, the last at its end)."""
        if self.eval_points <= 0 or self.eval_episodes <= 0 or span <= 0:
            return 0
        every = max(1, span // self.eval_points)
        return span // every + (1 if span % every else 0)

    def plan(self, split_guard: bool = True) -> dict:
        """What a run plays, before it starts: per phase its runs, learning episodes and the
        greedy episodes (no learning) of its evaluations and of the restarts' selection; the
        split guard's; the totals. ``split_guard=False``: a controller without kernels (a
        warm start whose policy dropped its split) skips the guard."""
        online = self.env != "log"
        scored = soccer_role(self.role)  # your own robot: no greedy evaluations to rank by
        rows = []
        for name, n in self.phases():
            runs = self.runs(name)
            evals = selection = 0
            if online and scored:
                evals = runs * self.evaluations_per_run(n // runs)
                if self.init_policy is not None and self.eval_points > 0:
                    evals += 1  # the warm-started Q is evaluated before the phase learns
                selection = runs * self.select_episodes if runs > 1 else 0
            rows.append(
                {
                    "phase": name,
                    "runs": runs,
                    "per_run": n // runs,
                    "learning": n,
                    "evaluations": evals,
                    "evaluation_episodes": evals * self.eval_episodes,
                    "selection_episodes": selection,
                }
            )
        modular = any(name == "composite" for name, _ in PHASE_SHARE.get(self.role, ()))
        split = 2 * int(self.split_episodes) if online and modular and split_guard else 0
        learning = sum(r["learning"] for r in rows)
        greedy = split + sum(r["evaluation_episodes"] + r["selection_episodes"] for r in rows)
        return {
            "unit": "episodes" if online else "sweeps",
            "phases": rows,
            "split_guard_episodes": split,
            "learning": learning,
            "greedy": greedy,
            "total": learning + greedy,
        }

    def plan_lines(self, split_guard: bool = True) -> list[str]:
        """:meth:`plan` as the lines ``vslearn train`` prints on stderr before it starts."""
        plan = self.plan(split_guard)
        unit, total = plan["unit"], plan["total"]
        head = f"train {self.role} ({self.env}): plan, {total} {unit} in all"
        if self.env == "log":
            phases = ", ".join(f"{r['phase']} {r['learning']}" for r in plan["phases"])
            return [f"{head}: replay sweeps over the logged transitions, {phases}"]
        restarted = any(r["runs"] > 1 for r in plan["phases"])
        budget = (
            f"--episodes {self.episodes} per run, module phases x --restarts {self.restarts}"
            if restarted
            else f"--episodes {self.episodes}"
        )
        lines = [f"{head} ({budget}; {plan['learning']} learning, {plan['greedy']} greedy):"]
        for r in plan["phases"]:
            runs = f"{r['runs']} runs x {r['per_run']} = " if r["runs"] > 1 else ""
            text = f"  {r['phase']}: {runs}{r['learning']} learning"
            if r["evaluation_episodes"]:
                text += (
                    f" + {r['evaluation_episodes']} greedy evaluation ({r['evaluations']} x "
                    f"{self.eval_episodes})"
                )
            if r["selection_episodes"]:
                text += (
                    f" + {r['selection_episodes']} restart selection "
                    f"({self.select_episodes} per run)"
                )
            lines.append(text)
        if plan["split_guard_episodes"]:
            lines.append(
                f"  split guard: {plan['split_guard_episodes']} greedy "
                f"(2 x {self.split_episodes}: with the split, the task module alone)"
            )
        return lines

    def to_json(self) -> dict:
        data = asdict(self)
        if data["actions"] is None:  # a soccer robot: its policy.json as before --actions
            del data["actions"]
        if soccer_role(self.role):  # and without your own robot's reward source
            del data["reward_column"], data["task"]
        data["schedule"] = self.schedule.to_json()
        return data
