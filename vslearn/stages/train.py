"""``vslearn train``: modular Q-learning on CVA states (the paper's section 5 and schedule).

Models first (``identify``); then the passer learns with the shooter standing still; then,
with the passer's policy fixed (``--passer DIR``), the shooter learns to shoot the passed ball.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np

from vslearn.errors import BadInput, VslearnError
from vslearn.logs.artifacts import load_npz, read_json, save_npz_atomic, write_json_atomic
from vslearn.progress import log, progress_bar
from vslearn.rl.discretise import (
    LOST_CODES,
    Discretiser,
    TargetBins,
    bins_for_column,
    fit_edges,
    tile_shifts,
)
from vslearn.rl.envs import ENVS
from vslearn.rl.estimator import column_component, load_models
from vslearn.rl.learner import (
    Progress,
    TrainConfig,
    episode_rng,
    train_log,
    train_online,
)
from vslearn.rl.modular import COMPOSITE_SCENARIO, ROLE_MODULES, ModularController, Module
from vslearn.rl.policy import (
    POLICY_FORMAT,
    build_controller,
    controller_arrays,
    controller_meta,
    save_policy,
)
from vslearn.rl.qlearning import Schedule

#: default budgets: a few minutes on one core with the sim world.
DEFAULT_EPISODES = {
    "sim": {"passer": 2000, "shooter": 4000},
    "model": {"passer": 3000, "shooter": 4000},
    "log": {"passer": 300, "shooter": 300},
}
CHECKPOINT_DIR = "checkpoint"
#: how --init-policy initialises: map its Q onto new models, or continue the policy itself
INIT_MODES = ("map", "continue", "rebase")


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


def role_models(models: dict, role: str, source) -> dict:
    keys = [f"{role}/{t}" for spec in ROLE_MODULES[role] for t in spec.targets]
    missing = [k for k in keys if k not in models]
    if missing:
        raise BadInput(
            source,
            f"no model for {', '.join(missing)} (found: {', '.join(sorted(models)) or 'none'})",
        )
    return {k: models[k] for k in keys}


def scenarios(role: str) -> list[str]:
    out = [s.scenario for s in ROLE_MODULES[role]]
    if len(ROLE_MODULES[role]) > 1:
        out.append(COMPOSITE_SCENARIO)
    return list(dict.fromkeys(out))


def sample_states(
    env, role: str, models: dict, config: TrainConfig
) -> dict[str, dict[str, np.ndarray]]:
    """States seen with random actions in each scenario (bins and kernels are placed on them)."""
    out = {}
    for si, scenario in enumerate(scenarios(role)):
        rows = {k: [] for k in models}
        for e in range(config.warmup_episodes):
            rng = episode_rng(config.seed, 1000 + si, e)
            states = env.reset(scenario, int(rng.integers(2**31 - 1)))
            for _ in range(10_000):
                for k in models:
                    rows[k].append(
                        states[k] if states[k] is not None else np.full(models[k].n, np.nan)
                    )
                res = env.step(int(rng.integers(7)))
                states = res.states
                if res.done:
                    break
        out[scenario] = {
            k: np.array(v, dtype=np.float64).reshape(-1, models[k].n) for k, v in rows.items()
        }
    return out


def build_modules(
    role: str, samples: dict, config: TrainConfig, models: dict | None = None
) -> ModularController:
    """The role's modules with bins placed on ``samples``. With ``models``, each target's
    column count goes to the component that carries its image column
    (:func:`~vslearn.rl.discretise.bins_for_column`); without, the counts are in component
    order."""
    pooled = {}
    keys = {f"{role}/{t}" for spec in ROLE_MODULES[role] for t in spec.targets}
    for key in sorted(keys):
        pooled[key] = np.vstack([per[key] for per in samples.values() if key in per])
    edges = {}  # (key, tiling) -> edges; a target's components are numbered across the keys
    for pos, (key, x) in enumerate(pooled.items()):
        d = min(config.dims, x.shape[1])
        column = column_component(models[key], d) if models and key in models else None
        bins = bins_for_column(config.bins, d, column)
        for t in range(config.tilings):
            shift = tile_shifts(config.tilings, t, d, first=pos * config.dims)
            try:
                edges[key, t] = fit_edges(x, d, bins, config.bin_method, shift)
            except VslearnError as exc:
                raise VslearnError(f"cannot place the bins of {key}: {exc}") from None
    modules = []
    for spec in ROLE_MODULES[role]:
        tiles = [
            Discretiser(
                [
                    TargetBins(f"{role}/{t}", edges[f"{role}/{t}", k], config.lost_codes)
                    for t in spec.targets
                ]
            )
            for k in range(config.tilings)
        ]
        modules.append(Module(spec, role, tiles[0], tilings=tiles[1:]))
    return ModularController(modules)


def _samples_arrays(samples) -> dict[str, np.ndarray]:
    return {
        f"samples__{sc}__{k.replace('/', '.')}": v
        for sc, per in samples.items()
        for k, v in per.items()
    }


def _samples_from(arrays) -> dict:
    out: dict = {}
    for name, v in arrays.items():
        if name.startswith("samples__"):
            _, sc, key = name.split("__")
            out.setdefault(sc, {})[key.replace(".", "/")] = v
    return out


def _save_checkpoint(
    folder: Path, config: TrainConfig, controller, samples, progress: Progress
) -> None:
    token = f"{progress.phase_index}.{progress.episode_index}.{len(progress.rows)}"
    arrays = {
        **controller_arrays(controller),
        **_samples_arrays(samples),
        "token": np.array([token]),
    }
    for phase, (q, visits) in progress.best_q.items():
        arrays[f"bestq__{phase}"] = q
        arrays[f"bestvisits__{phase}"] = visits
    for phase, (q, visits) in progress.start_q.items():
        arrays[f"startq__{phase}"] = q
        arrays[f"startvisits__{phase}"] = visits
    for name, table in controller.tables():
        if getattr(table, "prior_n", None) is not None:  # a warm start's prior
            arrays[f"priorq__{name}"], arrays[f"priorn__{name}"] = table.prior_q, table.prior_n
    save_npz_atomic(folder / "state.npz", **arrays)
    write_json_atomic(
        folder / "state.json",
        {
            "format": "vslearn.checkpoint/1",
            "token": token,
            "config": config.to_json(),
            **controller_meta(controller),
            "progress": {
                "phase_index": progress.phase_index,
                "episode_index": progress.episode_index,
                "steps": progress.steps,
                "updates": progress.updates,
                "wall_time_s": progress.wall_time_s,
                "evals": progress.evals,
                "best": progress.best,
                "started": sorted(progress.start_q),
                "selections": progress.selections,
                "snapshots": sorted(progress.best_q),
            },
            "rows": progress.rows,
        },
    )


def _load_checkpoint(folder: Path, config: TrainConfig, role: str):
    meta = read_json(folder / "state.json")
    arrays = load_npz(folder / "state.npz")
    if str(arrays.get("token", np.array([""]))[0]) != meta.get("token"):
        raise BadInput(
            folder, "checkpoint files do not belong together (interrupted while saving?)"
        )
    saved = TrainConfig.from_json(meta["config"])
    if json.dumps(saved.to_json(), sort_keys=True) != json.dumps(config.to_json(), sort_keys=True):
        raise VslearnError(
            f"{folder}: the checkpoint was made with other settings ({saved.to_json()}); "
            "rerun without --resume to start over"
        )
    controller = build_controller(role, meta, arrays, folder / "state.json")
    p = meta["progress"]
    progress = Progress(
        int(p["phase_index"]),
        int(p["episode_index"]),
        int(p["steps"]),
        int(p["updates"]),
        float(p["wall_time_s"]),
        list(meta["rows"]),
        list(p.get("evals", [])),
        dict(p.get("best", {})),
    )
    progress.selections = list(p.get("selections", []))
    for phase in p.get("snapshots", progress.best):
        progress.best_q[phase] = (arrays[f"bestq__{phase}"], arrays[f"bestvisits__{phase}"])
    for phase in p.get("started", []):
        progress.start_q[phase] = (arrays[f"startq__{phase}"], arrays[f"startvisits__{phase}"])
    for name, table in controller.tables():
        if f"priorq__{name}" in arrays:
            table.prior_q, table.prior_n = arrays[f"priorq__{name}"], arrays[f"priorn__{name}"]
    return controller, _samples_from(arrays), progress


def _check_same_models(models: dict, policy, source) -> None:
    """``continue`` learns on the policy's own state vectors: the models must be its own."""
    for key, model in models.items():
        own = policy.models.get(key)
        if own is None or own.raw != model.raw:
            raise BadInput(
                source,
                f"model {key} is not the one of the --init-policy; --init-mode continue "
                "needs the policy's own models (its models/ folder)",
            )


def make_env(
    kind: str, role: str, models: dict, config: TrainConfig, data_path=None, partner=None, data=None
):
    from vslearn.rl.envs import ModelEnv, SimEnv

    if kind == "sim":
        return SimEnv(role, models, world=config.world, partner=partner)
    if kind == "model":
        from vslearn.rl.discretise import fit_discretiser

        disc = fit_discretiser(
            data.states,
            list(models),
            config.dims,
            config.bins,
            config.bin_method,
            config.lost_codes,
        )
        return ModelEnv(role, models, data, disc, horizon=config.horizon)
    raise VslearnError(f"unknown env {kind!r}")


def train(
    models_dir: str | Path,
    role: str,
    out: str | Path,
    env: str = "sim",
    data: str | Path | None = None,
    episodes: int | None = None,
    passer: str | Path | None = None,
    seed: int = 0,
    resume: bool = False,
    checkpoint_every: int | None = None,
    dims: int = 2,
    bins: int | list[int] | str | None = None,
    lost_codes: int | None = None,
    tilings: int | None = None,
    world: str = "sim",
    schedule: Schedule | None = None,
    shaping: float | None = None,
    warmup_episodes: int = 20,
    eval_points: int = 10,
    eval_episodes: int = 50,
    init_policy: str | Path | None = None,
    init_mode: str = "map",
    prior_cap: float | None = None,
    prior_min_count: int = 5,
    area_min_spread: float = 0.5,
    restarts: int = 3,
    select_episodes: int = 200,
    split_episodes: int = 200,
    composite_scenarios: list[str] | None = None,
    stop_after: int | None = None,
    env_factory=None,
) -> dict:
    """Train one robot and write its policy folder; returns a summary dict.

    ``init_policy`` (a policy folder of the same role, e.g. from simulation) initialises every
    Q through :func:`vslearn.rl.warm_start.warm_start` (its bins and dims are the defaults);
    with ``init_mode="continue"`` the policy itself goes on learning: its models (``models_dir``
    must hold the same ones), bins, kernels and Q, its visit counts the prior's weight; with
    ``init_mode="rebase"`` likewise, except that a target whose order grew in ``models_dir``
    reads its new model, rebased onto the policy's through the ``data`` rows
    (:mod:`vslearn.rl.rebase`);
    ``shaping`` overrides the schedule's shaping weight; None keeps it, or on a warm start
    takes the ``init_policy``'s own (its Q holds that shaping);
    ``stop_after`` stops after that many episodes as if interrupted (the checkpoint is kept);
    ``env_factory(role, models, config)`` replaces the sim world (tests, other simulators);
    one without ``outputs()`` (the camera features per model) learns without shaping.
    """
    if role not in ROLE_MODULES:
        raise VslearnError(f"--role must be passer or shooter, got {role!r}")
    if env not in ENVS:
        raise VslearnError(f"--env must be one of {', '.join(ENVS)}, got {env!r}")
    if env in ("log", "model") and data is None:
        raise VslearnError(f"--env {env} needs --data FILE.parquet (logged transitions)")
    if episodes is not None and episodes < 1:
        raise VslearnError("--episodes must be >= 1")
    if init_mode not in INIT_MODES:
        raise VslearnError(f"--init-mode must be {' or '.join(INIT_MODES)}, got {init_mode!r}")
    if prior_min_count < 1:
        raise VslearnError(f"--prior-min-count must be >= 1, got {prior_min_count}")
    if prior_cap is not None and prior_cap < 0:
        raise VslearnError(f"--prior-cap must be >= 0, got {prior_cap}")
    if not area_min_spread >= 0:
        raise VslearnError(f"--area-min-spread must be >= 0, got {area_min_spread}")
    if init_mode in ("continue", "rebase") and init_policy is None:
        raise VslearnError(f"--init-mode {init_mode} needs --init-policy")
    if init_mode == "rebase" and data is None:
        raise VslearnError(
            "--init-mode rebase needs --data FILE.parquet (the logged rows that tie the new "
            "models to the policy's)"
        )
    if lost_codes is not None and lost_codes not in LOST_CODES:
        raise VslearnError(f"--lost-codes must be 1 or 3, got {lost_codes}")
    out = Path(out)
    models = role_models(load_models(models_dir), role, models_dir)
    sim_policy = None
    if init_policy is not None:
        from vslearn.rl.policy import load_policy

        sim_policy = load_policy(init_policy)
        if sim_policy.role != role:
            raise BadInput(init_policy, f"policy role is {sim_policy.role!r}, expected {role}")
        first = sim_policy.controller.modules[0].disc.targets[0]
        if bins is None:  # in (distance, column) order, as --bins gives them
            column = column_component(sim_policy.models[first.key], first.dims)
            bins = bins_for_column(first.bins_per_dim, first.dims, column)
        if dims == 2:
            dims = first.dims
        if lost_codes is None:
            lost_codes = first.lost_codes
        if tilings is None:
            tilings = sim_policy.controller.tilings
        if init_mode == "continue":
            _check_same_models(models, sim_policy, models_dir)
        if init_mode == "rebase":
            from vslearn.rl.rebase import rebase_onto_policy

            models, rebased, notes = rebase_onto_policy(sim_policy, models, data, role)
            for note in notes:
                log(f"train: rebase: {note}")
        if shaping is None:
            saved = sim_policy.meta.get("config", {}).get("schedule", {})
            shaping = Schedule.from_json(saved).shaping  # older policies: unshaped
    schedule = schedule or Schedule()
    if shaping is not None:
        schedule = dataclasses.replace(schedule, shaping=float(shaping))
    config = TrainConfig(
        role=role,
        env=env,
        episodes=int(episodes or DEFAULT_EPISODES[env][role]),
        seed=int(seed),
        dims=int(dims),
        bins=None if bins is None else parse_bins(bins),  # None: TrainConfig's role default
        lost_codes=int(3 if lost_codes is None else lost_codes),
        tilings=int(1 if tilings is None else tilings),
        world=str(world),
        warmup_episodes=int(warmup_episodes),
        eval_points=int(eval_points),
        eval_episodes=int(eval_episodes),
        init_policy=None if init_policy is None else str(init_policy),
        init_mode=str(init_mode),
        prior_cap=None if prior_cap is None else float(prior_cap),
        prior_min_count=int(prior_min_count),
        area_min_spread=float(area_min_spread),
        restarts=int(restarts),
        select_episodes=int(select_episodes),
        split_episodes=int(split_episodes),
        composite_scenarios=list(composite_scenarios or [COMPOSITE_SCENARIO]),
        schedule=schedule,
    )
    if checkpoint_every is None:
        checkpoint_every = max(1, config.episodes // 10)
    partner = None
    if passer is not None:
        if role != "shooter":
            raise VslearnError(
                "--passer is for training the shooter (the passer learns with the shooter standing)"
            )
        from vslearn.rl.policy import load_policy

        partner = load_policy(passer)
        if partner.role != "passer":
            raise BadInput(passer, f"policy role is {partner.role!r}, expected passer")
    elif role == "shooter" and env == "sim":
        log("train: no --passer given: the passer stands still in the full play")

    dataset = None
    if env in ("log", "model"):
        from vslearn.rl.envs import logged_transitions

        dataset = logged_transitions(data, role, models)
    if env == "sim" or env == "model":
        envobj = (
            env_factory(role, models, config)
            if env_factory is not None and env == "sim"
            else make_env(env, role, models, config, partner=partner, data=dataset)
        )
    else:
        envobj = None
    if envobj is not None and not hasattr(envobj, "outputs") and config.schedule.shaping > 0:
        # an env_factory's world without camera outputs cannot be shaped: say so in policy.json
        config.schedule = dataclasses.replace(config.schedule, shaping=0.0)

    ckpt = out / CHECKPOINT_DIR
    loaded = None
    if resume and (ckpt / "state.json").is_file():
        loaded = _load_checkpoint(ckpt, config, role)
        log(f"train: resuming from {ckpt} at episode {len(loaded[2].rows)}")
    elif resume:
        log(f"train: nothing to resume in {ckpt}; starting")

    rows_for_warm_start = ()
    if sim_policy is not None and dataset is not None and init_mode == "map":
        # the same logged rows under the simulation policy's own models (warm start from data)
        sim_rows = logged_transitions(data, role, role_models(sim_policy.models, role, init_policy))
        rows_for_warm_start = (dataset.states, sim_rows.states)
    if loaded is not None:
        controller, samples, progress = loaded
    else:
        if env == "log" or env == "model":
            samples = {sc: dataset.states for sc in scenarios(role)}
        else:
            log(
                f"train: sampling states with random actions ({config.warmup_episodes} episodes per scenario)"
            )
            samples = sample_states(envobj, role, models, config)
        if init_mode in ("continue", "rebase"):
            from vslearn.rl.warm_start import cap_prior, continue_from

            controller = continue_from(sim_policy)
            if init_mode == "rebase":
                from vslearn.rl.rebase import shift_states

                shift_states(controller, {k: r.offset for k, r in rebased.items()})
            cap_prior([t for _, t in controller.tables()], config.prior_cap)
            log(
                f"train: continuing {init_policy} ("
                + ("its models" if init_mode == "continue" else "the models above")
                + ", bins, kernels and Q)"
            )
        else:
            controller = build_modules(role, samples, config, models)
        if sim_policy is not None and init_mode == "map":
            from vslearn.rl.warm_start import cap_prior, warm_start

            for note in warm_start(controller, sim_policy, models, *rows_for_warm_start):
                log(f"train: warm start: {note}")
            cap_prior([t for _, t in controller.tables()], config.prior_cap)
        progress = Progress()
        if ckpt.exists():
            shutil.rmtree(ckpt)
        # a fresh run replaces any policy in --out: drop its marker first, so an interrupted
        # run never leaves an old policy.json over new arrays
        (out / "policy.json").unlink(missing_ok=True)

    on_composite = None
    if sim_policy is not None and init_mode == "map":

        def on_composite(ctl):
            """Composite Q from the simulation composite; the learned module Qs stay."""
            from vslearn.rl.warm_start import cap_prior, warm_start

            kept = [(m.q.q.copy(), m.q.visits.copy()) for m in ctl.modules]
            notes = warm_start(ctl, sim_policy, models, *rows_for_warm_start)
            for m, (q, visits) in zip(ctl.modules, kept, strict=True):
                m.q.q[:], m.q.visits[:] = q, visits
            cap_prior([ctl.composite], config.prior_cap)
            for note in notes:
                if note.startswith("composite"):
                    log(f"train: warm start: {note}")

    total = sum(n for _, n in config.phases())
    checkpoint = lambda p: _save_checkpoint(ckpt, config, controller, samples, p)  # noqa: E731
    with progress_bar(f"train {role} ({env})", total) as advance:
        advance(len(progress.rows))
        if env == "log":
            train_log(
                dataset,
                controller,
                config,
                progress,
                checkpoint,
                checkpoint_every,
                advance,
                stop_after,
                on_composite,
            )
        else:
            train_online(
                envobj,
                controller,
                samples,
                config,
                progress,
                checkpoint,
                checkpoint_every,
                advance,
                stop_after,
                on_composite,
            )
    if len(progress.rows) < total:
        _save_checkpoint(ckpt, config, controller, samples, progress)
        return {
            "role": role,
            "env": env,
            "complete": False,
            "episodes_done": len(progress.rows),
            "checkpoint": str(ckpt),
        }

    from vslearn.rl.curves import write_curves

    phases = config.phases()
    per_phase = {}
    for name, _ in phases:
        rows = [r for r in progress.rows if r["phase"] == name]
        tail = rows[-max(1, len(rows) // 10) :]
        per_phase[name] = {
            "episodes": len(rows),
            "final_success_rate": None
            if env == "log"
            else float(np.mean([r["success"] for r in tail])),
            "final_mean_return": float(np.mean([r["return"] for r in tail])),
            "kept_snapshot": progress.best.get(name),  # best greedy evaluation, if any
        }
    training = {
        "episodes": {name: n for name, n in phases},
        "restarts": {name: config.runs(name) for name, _ in phases},
        "steps": progress.steps,
        "q_updates": progress.updates,
        "wall_time_s": round(progress.wall_time_s, 3),
        "phases": per_phase,
        "greedy_evaluations": progress.evals,
        "restart_selection": progress.selections,
        "split_guard": progress.split or None,
        "partner": None if partner is None else str(passer),
        "data": None if data is None else str(data),
    }
    extra = {
        "schedule": config.schedule.to_json(),
        "seed": config.seed,
        "env": env,
        "config": config.to_json(),
        "training": training,
    }
    write_curves(progress.rows, out, title=f"{role}: {env}, seed {seed}", evals=progress.evals)
    if init_mode == "rebase":  # written with the policy, so a failed run leaves none
        from vslearn.rl.rebase import save_rebased

        (out / "models").mkdir(parents=True, exist_ok=True)
        for key, done in rebased.items():
            models[key] = save_rebased(done, out / "models" / Path(done.model.path).name)
    save_policy(out, role, models, controller, extra)
    if ckpt.exists():
        shutil.rmtree(ckpt)
    return {
        "role": role,
        "env": env,
        "complete": True,
        "policy": str(out),
        "format": POLICY_FORMAT,
        **training,
    }
