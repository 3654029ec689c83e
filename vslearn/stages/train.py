"""``vslearn train``: modular Q-learning on CVA states (the paper's section 5 and schedule).

Models first (``identify``); then the passer learns with the shooter standing still; then,
with the passer's policy fixed (``passer``), the shooter learns to shoot the passed ball.
The work is in :mod:`vslearn.rl`; this function loads, builds, runs and writes.
"""

from __future__ import annotations

import contextlib
import dataclasses
import pickle
import time
import uuid
from pathlib import Path

from vslearn.errors import BadInput, VslearnError
from vslearn.logs import outputs
from vslearn.parallel import check_executor
from vslearn.progress import format_duration, log, progress_bar
from vslearn.rl.checkpoint import load_checkpoint, save_checkpoint
from vslearn.rl.config import TrainConfig
from vslearn.rl.estimator import load_models
from vslearn.rl.learner import Progress, train_log, train_online
from vslearn.rl.policy import POLICY_FORMAT, own_robot_record, save_policy
from vslearn.rl.setup import build_modules, make_env, role_models, sample_states, scenarios

CHECKPOINT_DIR = "checkpoint"
CHECKPOINT_MARK = f"{CHECKPOINT_DIR}/state.json"
#: what a policy folder holds (a previous one is replaced as a whole; nothing else is)
POLICY_FOLDER = ("policy.json", "policy.npz", "curves.*", "models", CHECKPOINT_DIR)


@outputs.locks_output("train", "out")
def train(
    config: TrainConfig,
    models: str | Path,
    out: str | Path,
    *,
    data: str | Path | None = None,
    passer: str | Path | None = None,
    resume: bool = False,
    checkpoint_every: int | None = None,
    stop_after: int | None = None,
    env_factory=None,
    executor: str = "local",
    scheduler: str | None = None,
    workers: int | None = None,
) -> dict:
    """Train one robot on the models in folder ``models`` and write its policy folder ``out``;
    returns a summary dict.

    ``data`` is the feature table of logged transitions (``env`` log and model, and the rows
    a warm start maps or rebases through); ``passer`` the fixed passer policy the shooter
    plays with; ``stop_after`` stops after that many episodes as if interrupted (the
    checkpoint is kept); ``env_factory(role, models, config)`` replaces the sim world (tests,
    other simulators): one without ``outputs()`` (the camera features per model) learns
    without shaping. The restarts of a phase run at once on ``executor`` (local: ``workers``
    processes, all cores by default; 1: one after another here), with the same result; an
    ``env_factory`` that cannot be pickled learns them one after another.

    The run writes in a staging folder beside ``out`` (its checkpoint too) that replaces
    ``out`` once the policy is complete; an interrupted run leaves ``out`` as it was and its
    staging folder for ``resume`` to continue (:mod:`vslearn.logs.outputs`).
    """
    check_executor(executor, scheduler, workers)
    if config.env in ("log", "model") and data is None:
        raise VslearnError(f"--env {config.env} needs --data FILE.parquet (logged transitions)")
    if config.init_mode == "rebase" and data is None:
        raise VslearnError(
            "--init-mode rebase needs --data FILE.parquet (the logged rows that tie the new "
            "models to the policy's)"
        )
    if passer is not None and config.role != "shooter":
        raise VslearnError(
            "--passer is for training the shooter (the passer learns with the shooter standing)"
        )
    out, role = Path(out), config.role
    from vslearn.logs.leftovers import remove_leftovers

    remove_leftovers(out)  # the temporary files of a killed run (its checkpoint stays)
    model_set = role_models(load_models(models), role, models)
    if config.learner == "ppo":
        warm = None
        if config.init_policy is not None:
            config, warm = _ppo_warm_start(config, model_set)
        if passer is not None or config.ppo.full_play > 0:  # only full play plays a passer
            _partner(passer, config)
        recipe = EnvRecipe(config, model_set, data, passer, env_factory)
        run = dict(resume=resume, checkpoint_every=checkpoint_every, stop_after=stop_after)
        return _train_ppo(config, model_set, out, recipe, run, executor, scheduler, workers, warm)
    start = None
    if config.init_policy is not None:
        from vslearn.rl.warm_start import WarmStart, inherit

        start, model_set = WarmStart.load(config, model_set, models, data, log)
        config = inherit(config, start.policy)
    partner = _partner(passer, config)
    env, dataset, config = _environment(config, model_set, data, partner, env_factory)

    # kept (for --resume) when the run stops or fails after its first checkpoint, else
    # removed when the lock is released
    stage = outputs.new_staging(
        out, POLICY_FOLDER, "a policy folder", keep_if=CHECKPOINT_MARK, resume=resume
    )
    ckpt = stage / CHECKPOINT_DIR
    if start is not None:
        start.use_rows(data, dataset, role, config.init_policy)
    warmup = None
    if resume and (ckpt / "state.json").is_file():
        controller, samples, progress = load_checkpoint(ckpt, config)
        log(f"train: resuming from {ckpt} at episode {len(progress.rows)}")
    else:
        if resume:
            log(f"train: nothing to resume for {out}; starting")
        samples, warmup = _samples(config, model_set, env, dataset)
        build = lambda: build_modules(role, samples, config, model_set)  # noqa: E731
        controller = build() if start is None else start.controller(build, model_set, log)
        progress = Progress()

    split_guard = controller.composite is None or controller.kernels is not None
    for line in config.plan_lines(split_guard):
        log(line)
    plan = config.plan(split_guard)
    learning, total, unit = plan["learning"], plan["total"], plan["unit"]
    played = progress.played(config)
    if warmup is not None:
        seconds, episodes = warmup
        log(
            f"train: estimated time {format_duration((total - played) * seconds / episodes)} "
            f"for the {total - played} {unit}, from the {episodes} random-action warm-up "
            f"episodes ({seconds / episodes:.3g} s each); an estimate: learned episodes end "
            "sooner or later than random ones (the progress lines give the measured ETA)"
        )
    first_after = max(1, min(100, total // 20))
    if warmup is None and played < total:
        log(
            f"train: the time is estimated after the first {first_after} "
            f"{unit if first_after > 1 else unit[:-1]} (the first progress line: the rate "
            "and the time left)"
        )
    every = max(1, learning // 10) if checkpoint_every is None else checkpoint_every

    def checkpoint(p: Progress) -> None:  # the pair of files replaced together: kill-safe
        outputs.replace_folder(ckpt, lambda f: save_checkpoint(f, config, controller, samples, p))

    hooks = dict(
        checkpoint=checkpoint,
        every=every,
        stop_after=stop_after,
        on_composite=None if start is None else start.composite_hook(model_set, log),
    )
    recipe = EnvRecipe(config, model_set, data, passer, env_factory)
    with (
        _run_pool(config, recipe, executor, scheduler, workers) as pool,
        progress_bar(
            f"train {role} ({config.env})",
            total,
            unit,
            completed=played,
            first_after=first_after,
            status=lambda: _status(config, progress),
        ) as advance,
    ):
        if config.env == "log":
            train_log(dataset, controller, config, progress, advance=advance, **hooks)
        else:
            online = dict(advance=advance, pool=pool, **hooks)
            train_online(env, controller, samples, config, progress, **online)
    if len(progress.rows) < learning:
        checkpoint(progress)
        log(f"train: stopped; {out} is unchanged, `--resume` continues from {ckpt}")
        return {
            "role": role,
            "env": config.env,
            "complete": False,
            "episodes_done": len(progress.rows),
            "checkpoint": str(ckpt),
        }

    from vslearn.rl.curves import write_curves

    training = {
        **progress.summary(config),
        "partner": None if partner is None else str(passer),
        "data": None if data is None else str(data),
    }
    extra = _policy_record(config, training)
    if dataset is not None and not dataset.action_set.robot:  # your own robot
        extra.update(own_robot_record(dataset, data, dataset.extra.get("reward", "reward")))
    title = f"{role}: {config.env}, seed {config.seed}"
    write_curves(progress.rows, stage, title=title, evals=progress.evals)
    if start is not None:
        model_set = start.save_models(model_set, stage / "models")
    save_policy(stage, role, model_set, controller, extra, carry=config.carry)
    outputs.remove_with_temporaries(ckpt)
    outputs.commit(stage, out)
    return {
        "role": role,
        "env": config.env,
        "complete": True,
        "policy": str(out),
        "format": POLICY_FORMAT,
        **training,
    }


@dataclasses.dataclass(frozen=True)
class EnvRecipe:
    """How a worker builds the run's online environment again: settings, the models (small)
    and paths, never the logged rows or the world (see :mod:`vslearn.rl.parallel_runs`)."""

    config: TrainConfig
    models: dict
    data: str | Path | None
    passer: str | Path | None
    env_factory: object = None
    token: str = dataclasses.field(default_factory=lambda: uuid.uuid4().hex)

    def build(self):
        partner = None
        if self.passer is not None:
            from vslearn.rl.policy import load_policy

            partner = load_policy(self.passer)
        return _environment(self.config, self.models, self.data, partner, self.env_factory)[0]


@contextlib.contextmanager
def _run_pool(config: TrainConfig, recipe: EnvRecipe, executor: str, scheduler, workers):
    """The pool the restarts of a phase run on, or None: nothing to run at once (no
    restarts, one worker) learns in this process, as before."""
    from vslearn.parallel import LocalExecutor, get_executor
    from vslearn.rl.parallel_runs import RunPool

    restarts = config.env != "log" and any(config.runs(n) > 1 for n, _ in config.phases())
    if executor == "local" and (workers == 1 or LocalExecutor(workers).workers <= 1):
        restarts = False
    if restarts and not _picklable(recipe):
        log("train: the env_factory cannot go to worker processes: the restarts run in turn")
        restarts = False
    if not restarts:
        yield None
        return
    with get_executor(executor, scheduler, workers) as ex:
        yield RunPool(ex, recipe)


def _picklable(recipe: EnvRecipe) -> bool:
    """Whether the recipe reaches a worker (a library caller's env_factory may be a lambda)."""
    try:
        pickle.dumps(recipe)
    except (pickle.PicklingError, AttributeError, TypeError):
        return False
    return True


def _environment(config: TrainConfig, models: dict, data, partner, env_factory):
    """(online env or None, logged transitions or None, config): the config loses its
    shaping in a world without camera outputs, so that policy.json says so."""
    dataset = env = None
    if config.env in ("log", "model"):
        from vslearn.rl.envs import logged_transitions

        reward = config.reward_column
        if config.task is not None:
            from vslearn.rl.task import load_task

            reward = load_task(config.task)
        dataset = logged_transitions(
            data,
            config.role,
            models,
            n_actions=config.actions,
            seed=config.seed,
            reward=reward,
            carry=config.carry,
        )
        dataset.extra["reward"] = reward
    if config.env == "sim" and env_factory is not None:
        env = env_factory(config.role, models, config)
    elif config.env in ("sim", "model"):
        env = make_env(config.env, config.role, models, config, partner=partner, data=dataset)
    if env is not None and not hasattr(env, "outputs") and config.schedule.shaping > 0:
        config = dataclasses.replace(
            config, schedule=dataclasses.replace(config.schedule, shaping=0.0)
        )
    return env, dataset, config


def _samples(config: TrainConfig, models: dict, env, dataset):
    """(the states the bins and kernels are placed on: the logged rows, or random play;
    (seconds, episodes) of the random play, or None)."""
    if dataset is not None:
        return {sc: dataset.states for sc in scenarios(config.role)}, None
    log(
        f"train: sampling states with random actions ({config.warmup_episodes} "
        "episodes per scenario)"
    )
    t0 = time.perf_counter()
    samples = sample_states(env, config.role, models, config)
    episodes = config.warmup_episodes * len(samples)
    return samples, ((time.perf_counter() - t0, episodes) if episodes else None)


def _status(config: TrainConfig, progress: Progress) -> str:
    """Where a run is and how well it plays, for the progress lines: "shoot, run 2/3; greedy
    success 0.52 (shoot)" (the newest greedy evaluation, so a batch log shows the success
    as it grows), "avoid, restart selection", "split guard"."""
    where = _where(config, progress)
    if progress.evals:
        last = progress.evals[-1]
        return f"{where}; greedy success {last['success_rate']:.2f} ({last['phase']})"
    return where


def _where(config: TrainConfig, progress: Progress) -> str:
    """The phase, run or step a run is at (see :func:`_status`)."""
    phases = config.phases()
    if progress.phase_index >= len(phases):
        return "split guard" if config.env != "log" else "done"
    if progress.running:
        return progress.running
    name, n = phases[progress.phase_index]
    runs, e = config.runs(name), progress.episode_index
    if runs > 1:
        if e >= n:
            return f"{name}, restart selection"
        return f"{name}, run {min(e // max(n // runs, 1), runs - 1) + 1}/{runs}"
    return name


def _partner(passer, config: TrainConfig):
    """The fixed passer policy the shooter plays with in the full play (None: it stands)."""
    if passer is None:
        if config.role == "shooter" and config.env == "sim":
            log("train: no --passer given: the passer stands still in the full play")
        return None
    from vslearn.rl.policy import load_policy

    partner = load_policy(passer)
    if partner.role != "passer":
        raise BadInput(passer, f"policy role is {partner.role!r}, expected passer")
    return partner


def _policy_record(config: TrainConfig, training: dict) -> dict:
    """What policy.json records of the run, for either learner."""
    return {
        "schedule": config.schedule.to_json(),
        "seed": config.seed,
        "env": config.env,
        "config": config.to_json(),
        "training": training,
    }


def _ppo_warm_start(config, model_set):
    """``--learner ppo --init-policy DIR``: the ppo policy to go on from, checked against the
    run (its role, the state orders of the ``--models``, its layers), and the config with the
    settings it leaves open (``--carry``, the shaping weight) taken from it."""
    from vslearn.rl.net_policy import NetPolicy
    from vslearn.rl.policy import load_policy
    from vslearn.rl.ppo import task_keys
    from vslearn.rl.qlearning import Schedule

    folder, settings = config.init_policy, config.ppo
    policy = load_policy(folder)
    if not isinstance(policy, NetPolicy):
        raise BadInput(
            folder,
            "is a --learner paper policy; --learner ppo goes on from a ppo policy "
            "(warm start its Q tables with --learner paper)",
        )
    if policy.role != config.role:
        raise BadInput(folder, f"policy role is {policy.role!r}, expected {config.role}")
    keys = task_keys(config.role)
    dims = [model_set[k].n for k in keys]
    if policy.inputs.keys != keys or policy.inputs.dims != dims:
        theirs = dict(zip(policy.inputs.keys, policy.inputs.dims, strict=True))
        raise BadInput(
            folder,
            f"reads states of orders {theirs}, the --models give "
            f"{dict(zip(keys, dims, strict=True))}: it goes on only on states of its orders",
        )
    net = policy.meta["net"]
    if net["hidden"] != [int(settings.hidden)] * 2 or net["max_age"] != int(settings.max_age):
        raise BadInput(
            folder,
            f"has layers of {net['hidden']} units and max_age {net['max_age']}; this run's "
            f"ppo.hidden is {settings.hidden} and ppo.max_age {settings.max_age}",
        )
    values = {}
    if config.carry is None:
        values["carry"] = policy.carry
    if config.schedule.shaping is None:
        saved = policy.meta.get("config", {}).get("schedule", {})
        values["schedule"] = dataclasses.replace(
            config.schedule, shaping=float(Schedule.from_json(saved).shaping)
        )
    return dataclasses.replace(config, **values), policy


def _train_ppo(
    config, model_set, out, recipe, run, executor, scheduler, workers, warm=None
) -> dict:
    """``--learner ppo`` (:mod:`vslearn.rl.ppo`): the same staging, checkpoints, progress
    lines and policy folder contract as the paper's learner."""
    from vslearn.parallel import get_executor
    from vslearn.rl.checkpoint import load_ppo_checkpoint, save_ppo_checkpoint
    from vslearn.rl.curves import write_curves
    from vslearn.rl.net_policy import save_net_policy
    from vslearn.rl.ppo import (
        PPORun,
        StateInputs,
        candidate_seed,
        probe_episodes,
        task_keys,
        train_run,
    )

    role, settings = config.role, config.ppo
    keys = task_keys(role)
    inputs = StateInputs(keys, [model_set[k].n for k in keys], settings.max_age)
    stage = outputs.new_staging(
        out, POLICY_FOLDER, "a policy folder", keep_if=CHECKPOINT_MARK, resume=run["resume"]
    )
    ckpt = stage / CHECKPOINT_DIR
    ppo_run = PPORun.start(config.seed, inputs.size, settings, warm)
    if run["resume"] and (ckpt / "state.json").is_file():
        load_ppo_checkpoint(ckpt, config, ppo_run)
        log(f"train: resuming from {ckpt} at episode {ppo_run.episodes}")
    elif run["resume"]:
        log(f"train: nothing to resume for {out}; starting")
    batch, probe = int(settings.batch_episodes), probe_episodes(config)
    losers = (int(settings.candidates) - 1) * probe
    total = int(config.episodes) + losers
    evals = -(-int(config.episodes) // (batch * int(settings.eval_every)))
    probes = (
        f"{settings.candidates} candidates probed for {probe} episodes each, the best goes on "
        f"(+{losers} episodes); "
        if losers
        else ""
    )
    log(
        f"train {role} (sim, ppo): plan, {probes}{config.episodes} learning episodes in "
        f"updates of {batch}, + about {evals} greedy evaluation{'s' if evals != 1 else ''} x "
        f"{settings.eval_episodes} episodes"
    )
    every_episodes = run["checkpoint_every"] or max(batch, int(config.episodes) // 10)
    every = max(1, int(every_episodes) // batch)

    def checkpoint(st) -> None:
        outputs.replace_folder(ckpt, lambda f: save_ppo_checkpoint(f, config, st))

    def status() -> str:
        if ppo_run.chosen is None:  # the candidate probing now
            probed = sum(c.episodes >= probe for c in ppo_run.candidates)
            state, where = ppo_run.candidates[min(probed, len(ppo_run.candidates) - 1)], "ppo probe"
        else:
            state, where = ppo_run.state, "ppo"
        if not state.evals:
            return where
        return f"{where}; greedy success {state.evals[-1]['success_rate']:.2f}"

    with (
        get_executor(executor, scheduler, workers) as ex,
        ex.kept_pool(),
        progress_bar(
            f"train {role} (sim, ppo)",
            total,
            "episodes",
            completed=ppo_run.episodes,
            first_after=batch,
            status=status,
        ) as advance,
    ):
        train_run(
            ex,
            recipe,
            config,
            keys,
            inputs.dims,
            ppo_run,
            checkpoint=checkpoint,
            every=every,
            stop_after=run["stop_after"],
            advance=advance,
        )
    state = ppo_run.state
    if ppo_run.chosen is None or state.episodes < config.episodes:
        checkpoint(ppo_run)
        log(f"train: stopped; {out} is unchanged, `--resume` continues from {ckpt}")
        return {
            "role": role,
            "env": config.env,
            "learner": "ppo",
            "complete": False,
            "episodes_done": ppo_run.episodes,
            "checkpoint": str(ckpt),
        }
    tail = state.rows[-max(1, len(state.rows) // 10) :]
    phase = {
        "episodes": len(state.rows),
        "final_success_rate": float(sum(r["success"] for r in tail) / len(tail)),
        "final_mean_return": float(sum(r["return"] for r in tail) / len(tail)),
        "kept_snapshot": None,
        "final_greedy_success": state.evals[-1]["success_rate"] if state.evals else None,
    }
    training = {
        "episodes": {"ppo": len(state.rows), "probes": losers, "full_play": state.full_play},
        "steps": ppo_run.steps,
        "updates": ppo_run.updates,
        "q_updates": 0,
        "wall_time_s": round(ppo_run.wall_time_s, 3),
        "phases": {"ppo": phase},
        "candidates": {
            "probe_episodes": probe,
            "seeds": [candidate_seed(config.seed, k) for k in range(len(ppo_run.candidates))],
            "probe_success": ppo_run.scores,
            "chosen": ppo_run.chosen,
        },
        "greedy_evaluations": state.evals,
        "partner": None if recipe.passer is None else str(recipe.passer),
        "data": None,
    }
    extra = _policy_record(config, training)
    write_curves(
        state.rows, stage, title=f"{role}: sim, ppo, seed {config.seed}", evals=state.evals
    )
    mean, scale = state.norm.mean, state.norm.scale()
    save_net_policy(stage, role, model_set, inputs, state.policy, mean, scale, extra, config.carry)
    outputs.remove_with_temporaries(ckpt)
    outputs.commit(stage, out)
    return {
        "role": role,
        "env": config.env,
        "learner": "ppo",
        "complete": True,
        "policy": str(out),
        "format": POLICY_FORMAT,
        **training,
    }
