"""``vslearn transfer``: the paper's schedule from simulation to a real (or reality-gapped) world.

1. In the target world, ``trials`` episodes with the simulation policies acting 80 % greedy and
   20 % at random (semi-uniform exploration): the data, and Table 2's "before learning" counts.
2. Re-identify the local predictive models on that data (Table 1, real).
3. Re-learn each robot on the new data (``--env log`` by default), the passer first, then the
   shooter. The paper's rule decides how: a robot one of whose models grew in order (n) gets
   the new models of those targets, its Q initialised from the simulation Q: each grown model
   is rebased onto the simulation state through the logged rows (:mod:`vslearn.rl.rebase`),
   so the simulation bins and Q read it (``train --init-mode rebase``); a robot whose orders
   did not grow keeps its simulation models, bins and Q and goes on learning from the new
   data (``train --init-mode continue``).
4. ``eval_trials`` greedy trials of the re-learned policies in the target world ("after").
   With ``select_trials`` > 0 (not in the paper) a robot plays its re-learned policy only if
   it was significantly better alone at its own task than its simulation policy on that many
   paired trials (one-sided exact McNemar, p < ``select_alpha``), else its simulation one.
5. Each robot's own task (not in the paper's schedule): ``task_trials`` greedy trials of the
   shooter in the ``shoot`` scenario and of the passer in the ``pass`` scenario, the other
   robot standing still, with the simulation policy and with the deployed one. The paper
   counts more shots than passes (57/100 against 30/100), so its shooting rate cannot be
   goals of the whole play, each of which needs a pass first; these rows are the per-task
   rates, measured the way the robots were trained.

The target may also be a folder of logs recorded on a real robot: then steps 1 and 4 have no
world to play in; the logs are the data, and Table 2 is not produced.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

from vslearn.errors import BadInput, VslearnError
from vslearn.logs import outputs
from vslearn.logs.artifacts import write_json_atomic
from vslearn.progress import log
from vslearn.report.transfer import OWN_TASKS, after_label, model_swap, table1, write_tables
from vslearn.rl.trial_ends import TASKS
from vslearn.stages.configs import TransferConfig


def _is_log_folder(world: str) -> bool:
    path = Path(world)
    return path.is_dir()


def _check(cfg: TransferConfig) -> None:
    for name in ("models", "passer", "shooter"):
        path = Path(getattr(cfg, name))
        if not path.is_dir():
            raise BadInput(path, f"--{name} must be a folder")
    from vslearn.rl.policy import load_policy

    for role in ("passer", "shooter"):
        folder = getattr(cfg, role)
        if not (Path(folder) / "policy.json").is_file():
            raise BadInput(folder, "not a policy folder (no policy.json)")
        # the one check, before any trial is collected
        if load_policy(folder).learner != "ppo":
            continue
        if cfg.relearn_env not in (None, "sim"):
            raise VslearnError(
                f"--relearn-env {cfg.relearn_env}: the {role} is a ppo policy, which re-learns "
                "only online in the target world (--relearn-env sim)"
            )
        if _is_log_folder(cfg.world):
            raise VslearnError(
                f"the {role} is a ppo policy, which re-learns online in the target world: "
                "--world must be a world profile, not a folder of logs"
            )
    if cfg.relearn_env == "sim" and _is_log_folder(cfg.world):
        raise VslearnError("--relearn-env sim needs a world profile, not a folder of logs")
    if not _is_log_folder(cfg.world):
        from vslearn.world import load_world_profile

        load_world_profile(cfg.world)


def model_docs(folder: Path) -> list[dict]:
    """The documents of a folder's model files, read (and checked) by the one reader."""
    from vslearn.sysid.model_file import load_models

    return [model.raw_ for model in load_models(folder)]


def search_range(models: str | Path) -> tuple[int, int]:
    """The largest l and n that the simulation models' l/AIC search tried.

    Re-identifying over the same range makes "the order grew" a statement about the data,
    not about a wider search."""
    lmax = nmax = 0
    for data in model_docs(Path(models)):
        tried = data.get("search") or [{"l": data.get("l", 0), "n": data.get("n", 0)}]
        lmax = max([lmax] + [int(e.get("l", 0)) for e in tried])
        nmax = max([nmax] + [int(e.get("n", 0)) for e in tried])
    if lmax < 1 or nmax < 1:
        raise BadInput(models, "no vslearn.cva model files with a search range in this folder")
    return lmax, nmax


def model_inputs_of(models: str | Path) -> list[str] | None:
    """The inputs the simulation models were identified with, so the target world's models
    get the same: every command input any of them has (identify may have dropped a constant
    one from a model). None: none, or an input that is not the robot's command (identify's
    default then)."""
    from vslearn.actions import COMMAND_INPUTS

    found = {str(c) for data in model_docs(Path(models)) for c in data.get("inputs", ())}
    if not found or not found <= set(COMMAND_INPUTS):
        return None
    return [c for c in COMMAND_INPUTS if c in found]


def relearn_plan(policy_dir: str | Path, real_models: Path) -> dict:
    """How one robot re-learns: ``rebase`` when one of its models grew in order n (the new
    model in the simulation state's basis, :mod:`vslearn.rl.rebase`), else ``continue`` its
    simulation policy; with the orders compared. A ppo policy always continues, online in
    the target world, on its own models (its net reads their states)."""
    from vslearn.rl.estimator import load_models
    from vslearn.rl.policy import load_policy

    policy = load_policy(policy_dir)
    learner = policy.learner
    real = load_models(real_models)
    orders = {}
    for key, model in sorted(policy.models.items()):
        new = real.get(key)
        if new is None:
            raise BadInput(real_models, f"re-identification gave no model for {key}")
        orders[key] = {"sim_n": model.n, "real_n": new.n, "sim_l": model.l, "real_l": new.l}
    grew = [k for k, o in orders.items() if o["real_n"] > o["sim_n"]]
    if learner == "ppo":
        grew = []
    mode = "rebase" if grew else "continue"
    models = real_models if grew else Path(policy_dir) / "models"
    return {
        "mode": mode,
        "grew": grew,
        "orders": orders,
        "models": str(models),
        "learner": learner,
    }


def collect_data(cfg: TransferConfig, out: Path, executor: str, scheduler, workers) -> dict:
    """Step 1: the 80/20 trials in the target world, logged as MCAP (features, no images)."""
    from vslearn.stages.collect import CollectConfig, collect

    config = CollectConfig(
        out=str(out / "logs"),
        episodes=cfg.trials,
        world=cfg.world,
        scenario=cfg.scenario,
        images=False,
        seed=cfg.seed,
        policies=(("passer", cfg.passer), ("shooter", cfg.shooter)),
        epsilon=cfg.epsilon,
    )
    return collect(config, executor=executor, scheduler=scheduler, workers=workers)


#: what a transfer folder holds (a previous one is replaced; a folder of other files is not)
TRANSFER_FOLDER = (
    ("logs", "features.parquet", "models", "passer", "shooter", "select", "evaluate", "tasks")
    + ("table1.*", "table2.*", "model_swap.parquet", "summary.json", "report.md"),
    "a transfer folder",
)


@outputs.locks_output("transfer", lambda args: args["cfg"].out, in_place=TRANSFER_FOLDER)
def transfer(
    cfg: TransferConfig,
    executor: str = "local",
    scheduler: str | None = None,
    workers: int | None = None,
) -> dict:
    """Run the whole schedule into ``cfg.out``; returns the summary (also summary.json).

    The folder is written in place (its files name each other by path); a run that fails
    leaves the folder as it was before (what it wrote removed, the previous one put back)."""
    from vslearn.stages.evaluate import SUMMARY_KEYS
    from vslearn.stages.extract import ExtractConfig, extract
    from vslearn.stages.identify import identify
    from vslearn.sysid.config import IdentifyConfig
    from vslearn.sysid.search import CVASearch

    _check(cfg)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    real_world = not _is_log_folder(cfg.world)
    summary: dict = {"config": asdict(cfg)}
    sim_lmax, sim_nmax = search_range(cfg.models)
    lmax, nmax = cfg.lmax or sim_lmax, cfg.nmax or sim_nmax
    summary["search"] = {"lmax": lmax, "nmax": nmax, "simulation": [sim_lmax, sim_nmax]}
    if real_world:
        log("transfer: 1/4 collecting the 80/20 trials in the target world")
        collected = collect_data(cfg, out, executor, scheduler, workers)
        n = collected["episodes"]
        summary["before"] = {
            "trials": n,
            "world": collected.get("world", cfg.world),
            "pass_success": int(collected["passes"]),
            "shoot_success": int(collected["goals"]),
            "collisions": int(collected["collisions"]),
            "pass_rate": collected["passes"] / n,
            "shoot_rate": collected["goals"] / n,
            "epsilon": cfg.epsilon,
        }
        logs = [out / "logs"]
    else:
        logs = [Path(cfg.world)]
    features = out / "features.parquet"
    log(
        "transfer: 2/4 extracting the features, then re-identifying the local predictive "
        f"models (l <= {lmax}, n <= {nmax})"
    )
    from vslearn.parallel import get_executor

    with get_executor(executor, scheduler, workers) as ex:  # extract takes the executor itself
        extract(ExtractConfig(source="features"), logs, features, executor=ex)
    models_real = out / "models"
    identify(
        IdentifyConfig(
            model_inputs=model_inputs_of(cfg.models), search=CVASearch(lmax=lmax, nmax=nmax)
        ),
        [features],
        models_real,
        executor=executor,
        scheduler=scheduler,
        workers=workers,
    )
    log("transfer: 3/4 re-learning the passer, then the shooter")
    policies, summary["relearn"] = relearn(cfg, out, models_real, features, real_world)
    rows1 = table1(model_docs(Path(cfg.models)), model_docs(models_real))
    swap = model_swap(models_real, features)
    if real_world and cfg.select_trials > 0:
        log(
            f"transfer: choosing per robot, {cfg.select_trials} greedy trials of its task "
            "with each policy"
        )
        policies, summary["selection"] = select_policies(
            cfg, policies, out / "select", executor, scheduler, workers
        )
    if real_world:
        log(f"transfer: 4/4 evaluating {after_label(summary)}")
        engine = (executor, scheduler, workers)
        after = play_robots(cfg, out / "evaluate", policies, cfg.eval_trials, cfg.seed + 1, *engine)
        summary["after"] = {k: after[k] for k in SUMMARY_KEYS}
        n_task = cfg.eval_trials if cfg.task_trials is None else cfg.task_trials
        if n_task > 0:
            log(f"transfer: each robot at its own task, {n_task} greedy trials before and after")
            summary["tasks"] = task_rates(cfg, out / "tasks", policies, n_task, *engine)
    write_tables(out, rows1, summary, swap)
    write_json_atomic(out / "summary.json", summary)
    return summary


def _ppo_settings_of(folder):
    """The PPO settings a ppo policy was trained with: its re-learning goes on with them."""
    from vslearn.logs.artifacts import read_json
    from vslearn.rl.ppo import PPOSettings

    saved = read_json(Path(folder) / "policy.json").get("config", {}).get("ppo")
    known = PPOSettings.__dataclass_fields__
    return PPOSettings(**{k: v for k, v in (saved or {}).items() if k in known})


#: a ppo policy's re-learning in the target world, episodes of each robot (--relearn-episodes)
PPO_RELEARN_EPISODES = 4000


def relearn(cfg: TransferConfig, out: Path, models_real: Path, features: Path, real_world: bool):
    """Step 3: the passer, then the shooter, each by its :func:`relearn_plan`; returns the
    policy folders and the plans."""
    from vslearn.rl.config import TrainConfig
    from vslearn.stages.train import train

    policies, plans = {}, {}
    for role in ("passer", "shooter"):
        policies[role] = out / role
        plan = plans[role] = relearn_plan(getattr(cfg, role), models_real)
        partner = policies["passer"] if role == "shooter" else None
        if plan["learner"] == "ppo":
            log(f"transfer: {role}: a ppo policy: it goes on learning in the target world")
            config = TrainConfig(
                role=role,
                learner="ppo",
                episodes=cfg.relearn_episodes or PPO_RELEARN_EPISODES,
                seed=cfg.seed,
                world=cfg.world,
                init_policy=str(getattr(cfg, role)),
                ppo=_ppo_settings_of(getattr(cfg, role)),
            )
            train(config, plan["models"], policies[role], passer=partner)
            continue
        log(
            f"transfer: {role}: "
            + (
                f"order grew for {', '.join(plan['grew'])}: new models in the simulation "
                "basis, Q from simulation"
                if plan["grew"]
                else "no order grew: the simulation policy goes on learning"
            )
        )
        env = cfg.relearn_env or "log"
        config = TrainConfig(
            role=role,
            learner="paper",
            env=env,
            episodes=cfg.relearn_episodes,
            seed=cfg.seed,
            world=cfg.world if real_world else "sim",
            init_policy=str(getattr(cfg, role)),
            init_mode=plan["mode"],
            prior_cap=cfg.prior_cap,
            prior_min_count=cfg.prior_min_count,
        )
        train(
            config,
            plan["models"],
            policies[role],
            data=features if env != "sim" or plan["grew"] else None,
            passer=partner,
        )
    return policies, plans


def play_robots(
    cfg: TransferConfig,
    out: Path,
    robots: dict,
    trials: int,
    seed: int,
    *engine,
    scenario: str | None = None,
):
    """Greedy trials of the given policy folders (role -> folder) in the target world, in
    ``scenario`` (default: the transfer's); a role not given stands still."""
    from vslearn.stages.evaluate import EvaluateConfig, evaluate

    executor, scheduler, workers = engine
    config = EvaluateConfig(
        world=cfg.world,
        trials=trials,
        seed=seed,
        scenario=scenario or cfg.scenario,
        baseline="stationary",
        compare=False,  # Table 2 is the comparison: before against after
        **{role: str(folder) for role, folder in robots.items()},
    )
    return evaluate(config, out, executor=executor, scheduler=scheduler, workers=workers)


def play_alone(
    cfg: TransferConfig,
    out: Path,
    role: str,
    scenario: str,
    policies: dict,
    trials: int,
    seed: int,
    *engine,
) -> dict:
    """Each of one robot's ``policies`` (name -> folder) plays ``trials`` greedy trials of
    ``scenario`` alone in the target world (the other robot standing still, as in training)
    into ``out/<name>``, all on the same trial seeds; {name: evaluate's summary}."""
    return {
        name: play_robots(cfg, out / name, {role: folder}, trials, seed, *engine, scenario=scenario)
        for name, folder in policies.items()
    }


def task_rates(cfg: TransferConfig, out: Path, deployed: dict, trials: int, *engine) -> dict:
    """Each robot alone at its task in the target world: ``trials`` greedy trials of its
    scenario with the simulation policy ("before") and with the deployed one ("after")."""
    rates = {}
    for task, scenario, role, key in OWN_TASKS:
        policies = {"before": getattr(cfg, role), "after": deployed[role]}
        played = play_alone(
            cfg, out / task, role, scenario, policies, trials, cfg.seed + 3, *engine
        )
        counts = {name: int(res[key]) for name, res in played.items()}
        rates[task] = {"scenario": scenario, "trials": trials, **counts}
    return rates


#: the per-trial column (results.parquet) of each robot's success
ROLE_OUTCOME = {task.robot: task.success for task in TASKS.values()}
#: the gain the guard should detect with power GUARD_POWER (else a warning): 0.10
GUARD_GAIN, GUARD_POWER = 0.10, 0.8


def paired_outcomes(runs: dict[str, Path], columns: tuple[str, ...]) -> dict[str, dict]:
    """Each run's per-trial ``columns`` in trial order ({run: {column: [bool, ...]}}, one
    read of each run); the runs must have played the same trials (same indices, so the same
    starts), else there is no pairing to test."""
    import pyarrow.parquet as pq

    outcomes, trials = {}, {}
    for name, folder in runs.items():
        rows = sorted(
            pq.read_table(folder / "results.parquet").to_pylist(), key=lambda r: r["trial"]
        )
        trials[name] = [int(r["trial"]) for r in rows]
        outcomes[name] = {c: [bool(r[c]) for r in rows] for c in columns}
    if len({tuple(t) for t in trials.values()}) != 1:
        raise VslearnError(f"the guard's runs did not play the same trials: {sorted(runs)}")
    return outcomes


def guard_power(trials: int, rate: float, alpha: float) -> dict:
    """The guard's power to keep a re-learned policy GUARD_GAIN better than a simulation
    policy succeeding at ``rate`` (outcomes assumed independent, :func:`vslearn.mcnemar.power`)
    and the trials that would reach GUARD_POWER; None where no such gain fits below 1."""
    from vslearn.mcnemar import power, trials_needed

    if rate + GUARD_GAIN > 1:
        return {"gain": GUARD_GAIN, "power": None, "trials_needed": None}
    return {
        "gain": GUARD_GAIN,
        "power": power(trials, rate, rate + GUARD_GAIN, alpha),
        "trials_needed": trials_needed(GUARD_GAIN, rate, alpha, GUARD_POWER),
    }


def select_policies(cfg: TransferConfig, relearned: dict, out: Path, *engine):
    """Guard against a re-learned policy that plays worse than the one it came from: per
    robot, its simulation policy and its re-learned one each play ``select_trials`` greedy
    trials of its own task in the target world (the scenario it learned, the other robot
    standing still) on the same starts (seeds no other trials use); the robot keeps its
    re-learned policy only if the one-sided exact McNemar test on those paired trials gives
    p < ``select_alpha`` (:mod:`vslearn.mcnemar`): a count one trial ahead is noise, not
    evidence. Alone, because in the pair's play one robot's count moves with the other's
    policy (a re-learned shooter that meets the ball elsewhere changes the passer's passes),
    and the two pairs differ in both. Not in the paper, which deploys the re-learned policies
    as they are; it costs 2 x select_trials trials of each task in the target world."""
    from vslearn.mcnemar import decide

    names = ("simulation", "relearned")
    scores: dict[str, dict] = {name: {} for name in names}
    kept, choice, robots = {}, {}, {}
    for task, scenario, role, key in OWN_TASKS:
        pair = {"simulation": Path(getattr(cfg, role)), "relearned": relearned[role]}
        played = play_alone(
            cfg, out / task, role, scenario, pair, cfg.select_trials, cfg.seed + 2, *engine
        )
        for name, res in played.items():
            scores[name][key] = int(res[key])
        column = ROLE_OUTCOME[role]
        outcomes = paired_outcomes({name: out / task / name for name in names}, (column,))
        test = decide(
            outcomes["relearned"][column], outcomes["simulation"][column], cfg.select_alpha
        )
        choice[role] = "relearned" if test["keep_new"] else "simulation"
        kept[role] = pair[choice[role]]
        robots[role] = {
            "task": key,
            "scenario": scenario,
            "simulation": test["old_successes"],
            "relearned": test["new_successes"],
            "b": test["b"],
            "c": test["c"],
            "p_value": test["p_value"],
            "alpha": test["alpha"],
            "decision": choice[role],
            "power": guard_power(
                cfg.select_trials, test["old_successes"] / test["trials"], cfg.select_alpha
            ),
        }
    warn_if_underpowered(cfg.select_trials, robots)
    return kept, {
        "trials": cfg.select_trials,
        "alpha": cfg.select_alpha,
        "test": "one-sided exact McNemar on the paired trials: p = P(Binomial(b + c, 1/2) >= b)",
        "scores": scores,
        "kept": choice,
        "robots": robots,
    }


def warn_if_underpowered(trials: int, robots: dict) -> None:
    """One stderr line when the guard's trials are too few to detect a GUARD_GAIN gain with
    power GUARD_POWER at a robot's observed simulation rate: its "simulation" verdicts then
    say little."""
    weak = [
        f"{role} at {r['simulation'] / trials:.2f}: power {r['power']['power']:.2f}, "
        f"about {r['power']['trials_needed']} trials needed"
        for role, r in robots.items()
        if r["power"]["power"] is not None and r["power"]["power"] < GUARD_POWER
    ]
    if weak:
        log(
            f"transfer: warning: --select-trials {trials} is too few for power {GUARD_POWER} "
            f"to detect a {GUARD_GAIN:.2f} gain at the observed rates ({'; '.join(weak)})"
        )
