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
   With ``select_trials`` > 0 (not in the paper) a robot whose re-learned pair did worse at
   its task than the simulation pair in that many trials plays its simulation policy instead.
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

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa

from vslearn.errors import BadInput, VslearnError
from vslearn.logs.artifacts import read_json, write_bytes_atomic, write_json_atomic
from vslearn.logs.tables import write_table_atomic
from vslearn.progress import log
from vslearn.report.markdown import md_table, rate

#: the paper's Table 1 and Table 2, for the report
PAPER_TABLE1 = [
    ("sim", "shooter", "ball", 2, 4, 0.23, 138),
    ("sim", "shooter", "goal", 1, 2, -0.01, 121),
    ("sim", "shooter", "passer", 3, 6, 1.22, 210),
    ("sim", "passer", "ball", 2, 4, 0.78, 142),
    ("sim", "passer", "shooter", 3, 5, 0.85, 198),
    ("real", "shooter", "ball", 4, 4, 1.88, 284),
    ("real", "shooter", "goal", 1, 3, -1.73, -817),
    ("real", "shooter", "passer", 5, 4, 3.43, 329),
    ("real", "passer", "ball", 4, 4, 1.36, 173),
    ("real", "passer", "shooter", 5, 4, 2.17, 284),
]
PAPER_TABLE2 = {"shoot": ((57, 100), (32, 50)), "pass": ((30, 100), (22, 50))}
SWAPS = (  # (observer whose data is predicted, target columns, own model, swapped model)
    ("shooter", "ball", "shooter_ball.json", "passer_ball.json"),
    ("passer", "ball", "passer_ball.json", "shooter_ball.json"),
    ("shooter", "passer", "shooter_passer.json", "passer_shooter.json"),
    ("passer", "shooter", "passer_shooter.json", "shooter_passer.json"),
)


@dataclass
class TransferConfig:
    models: str
    passer: str
    shooter: str
    out: str
    world: str = "real"
    trials: int = 100
    eval_trials: int = 50
    select_trials: int = 0  # > 0: the simulation and the re-learned pair each play this many
    # greedy trials; per robot the re-learned policy is kept only if its pair does as well
    epsilon: float = 0.2
    seed: int = 0
    scenario: str = "pass_shoot"
    relearn_env: str = "log"
    relearn_episodes: int | None = None
    prior_cap: float | None = None
    prior_min_count: int = 5
    lmax: int | None = None  # None: the simulation models' search range
    nmax: int | None = None
    task_trials: int | None = None  # each robot alone at its task, before and after; None:
    # as many as eval_trials, 0: not played


def _is_log_folder(world: str) -> bool:
    path = Path(world)
    return path.is_dir()


def _check(cfg: TransferConfig) -> None:
    for name in ("models", "passer", "shooter"):
        path = Path(getattr(cfg, name))
        if not path.is_dir():
            raise BadInput(path, f"--{name} must be a folder")
    for role in ("passer", "shooter"):
        if not (Path(getattr(cfg, role)) / "policy.json").is_file():
            raise BadInput(getattr(cfg, role), "not a policy folder (no policy.json)")
    if cfg.trials < 1 or cfg.eval_trials < 1:
        raise VslearnError("--trials and --eval-trials must be at least 1")
    if cfg.select_trials < 0:
        raise VslearnError("--select-trials must be >= 0")
    if cfg.task_trials is not None and cfg.task_trials < 0:
        raise VslearnError("--task-trials must be >= 0")
    if not 0 <= cfg.epsilon <= 1:
        raise VslearnError("--epsilon must be in [0, 1]")
    if any(v is not None and v < 1 for v in (cfg.lmax, cfg.nmax)):
        raise VslearnError("--lmax and --nmax must be at least 1")
    if cfg.prior_min_count < 1:
        raise VslearnError("--prior-min-count must be at least 1")
    if cfg.prior_cap is not None and cfg.prior_cap < 0:
        raise VslearnError("--prior-cap must be >= 0")
    if cfg.relearn_env not in ("log", "model", "sim"):
        raise VslearnError("--relearn-env must be log, model or sim")
    if cfg.relearn_env == "sim" and _is_log_folder(cfg.world):
        raise VslearnError("--relearn-env sim needs a world profile, not a folder of logs")
    if not _is_log_folder(cfg.world):
        from vslearn.world import load_world_profile as load_profile

        load_profile(cfg.world)


def _model_docs(folder: Path):
    """The model files' contents in a folder (other JSON files are passed over)."""
    for path in sorted(folder.glob("*.json")):
        data = read_json(path)
        if isinstance(data, dict) and str(data.get("format", "")).startswith("vslearn.cva/"):
            yield data


def search_range(models: str | Path) -> tuple[int, int]:
    """The largest l and n that the simulation models' l/AIC search tried.

    Re-identifying over the same range makes "the order grew" a statement about the data,
    not about a wider search."""
    lmax = nmax = 0
    for data in _model_docs(Path(models)):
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

    found = {str(c) for data in _model_docs(Path(models)) for c in data.get("inputs", ())}
    if not found or not found <= set(COMMAND_INPUTS):
        return None
    return [c for c in COMMAND_INPUTS if c in found]


def relearn_plan(policy_dir: str | Path, real_models: Path) -> dict:
    """How one robot re-learns: ``rebase`` when one of its models grew in order n (the new
    model in the simulation state's basis, :mod:`vslearn.rl.rebase`), else ``continue`` its
    simulation policy; with the orders compared."""
    from vslearn.rl.estimator import load_models
    from vslearn.rl.policy import load_policy

    policy = load_policy(policy_dir)
    real = load_models(real_models)
    orders = {}
    for key, model in sorted(policy.models.items()):
        new = real.get(key)
        if new is None:
            raise BadInput(real_models, f"re-identification gave no model for {key}")
        orders[key] = {"sim_n": model.n, "real_n": new.n, "sim_l": model.l, "real_l": new.l}
    grew = [k for k, o in orders.items() if o["real_n"] > o["sim_n"]]
    mode = "rebase" if grew else "continue"
    models = real_models if grew else Path(policy_dir) / "models"
    return {"mode": mode, "grew": grew, "orders": orders, "models": str(models)}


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


def table1(sim_models: Path, real_models: Path) -> list[dict]:
    """Estimated l, n, log|R|, AIC per observer and target, sim and real."""
    rows = []
    for world, folder in (("sim", sim_models), ("real", real_models)):
        for data in _model_docs(folder):
            rows.append(
                {
                    "world": world,
                    "observer": data["observer"],
                    "target": data["target"],
                    "l": int(data["l"]),
                    "n": int(data["n"]),
                    "log_det_R": float(data["log_det_R"]),
                    "aic": float(data["aic"]),
                }
            )
    return rows


def model_swap(models: Path, features: Path) -> list[dict]:
    """Section 6.2: one-step errors of each observer's own model and of the other robot's."""
    from vslearn.stages.identify import load_features
    from vslearn.sysid.model_file import load_model
    from vslearn.sysid.validate import validate

    targets: dict[str, list[str]] = {}
    for observer, target, own, other in SWAPS:
        if (models / own).is_file() and (models / other).is_file():
            targets.setdefault(observer, []).append(target)
    if not targets:
        return []
    series = {
        (s.observer, s.target): s for s in load_features([features], targets, screen_columns=False)
    }
    rows = []
    for observer, target, own, other in SWAPS:
        s = series.get((observer, target))
        if s is None or not (models / own).is_file() or not (models / other).is_file():
            continue
        row = {"observer": observer, "target": target}
        for label, file in (("own", own), ("swapped", other)):
            model = load_model(models / file)
            try:
                cols_u = [s.inputs.index(c) for c in model.inputs_]
                cols_y = [s.outputs.index(c) for c in model.outputs_]
            except ValueError:
                continue
            report, _, _ = validate(model, s.u[:, cols_u], s.y[:, cols_y], s.episodes)
            row[f"{label}_model"] = file
            row[f"{label}_nrmse"] = float(np.nanmean(report["one_step_nrmse"]))
            row[f"{label}_fit"] = float(np.nanmean(report["one_step_fit"]))
        if "own_nrmse" in row and "swapped_nrmse" in row:
            row["ratio"] = row["swapped_nrmse"] / max(row["own_nrmse"], 1e-12)
            rows.append(row)
    return rows


def transfer(
    cfg: TransferConfig,
    executor: str = "local",
    scheduler: str | None = None,
    workers: int | None = None,
) -> dict:
    """Run the whole schedule into ``cfg.out``; returns the summary (also summary.json)."""
    from vslearn.stages.evaluate import SUMMARY_KEYS
    from vslearn.stages.extract import extract
    from vslearn.stages.identify import SearchOptions, identify
    from vslearn.stages.train import train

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
    extract(logs, features, source="features", executor=executor)
    log(f"transfer: 2/4 re-identifying the local predictive models (l <= {lmax}, n <= {nmax})")
    models_real = out / "models"
    identify(
        [features],
        models_real,
        options=SearchOptions(lmax=lmax, nmax=nmax),
        model_inputs=model_inputs_of(cfg.models),
        executor=executor,
        scheduler=scheduler,
        workers=workers,
    )
    log("transfer: 3/4 re-learning the passer, then the shooter")
    policies = {}
    summary["relearn"] = {}
    for role in ("passer", "shooter"):
        policies[role] = out / role
        plan = relearn_plan(getattr(cfg, role), models_real)
        summary["relearn"][role] = plan
        log(
            f"transfer: {role}: "
            + (
                f"order grew for {', '.join(plan['grew'])}: new models in the simulation "
                "basis, Q from simulation"
                if plan["grew"]
                else "no order grew: the simulation policy goes on learning"
            )
        )
        train(
            plan["models"],
            role,
            policies[role],
            env=cfg.relearn_env,
            data=features if cfg.relearn_env != "sim" or plan["grew"] else None,
            episodes=cfg.relearn_episodes,
            passer=policies["passer"] if role == "shooter" else None,
            seed=cfg.seed,
            world=cfg.world if real_world else "sim",
            init_policy=getattr(cfg, role),
            init_mode=plan["mode"],
            prior_cap=cfg.prior_cap,
            prior_min_count=cfg.prior_min_count,
        )
    rows1 = table1(Path(cfg.models), models_real)
    swap = model_swap(models_real, features)
    if real_world and cfg.select_trials > 0:
        log(f"transfer: choosing per robot, {cfg.select_trials} greedy trials of each pair")
        policies, summary["selection"] = select_policies(
            cfg, policies, out / "select", executor, scheduler, workers
        )
    if real_world:
        log(f"transfer: 4/4 evaluating {_after_label(summary)}")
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


def _after_label(summary: dict) -> str:
    kept = summary.get("selection", {}).get("kept")
    if not kept or all(v == "relearned" for v in kept.values()):
        return "the re-learned policies"
    return ", ".join(f"the {v} {role}" for role, v in kept.items()) + " (chosen, see selection)"


#: each robot's own task: (task, scenario, role, success key); the other robot stands still
OWN_TASKS = (
    ("shoot", "shoot", "shooter", "shoot_success"),
    ("pass", "pass", "passer", "pass_success"),
)
#: the success each robot is judged by when the pairs are compared
ROLE_SUCCESS = {role: key for _, _, role, key in OWN_TASKS}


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
    from vslearn.stages.evaluate import evaluate

    executor, scheduler, workers = engine
    return evaluate(
        out,
        world=cfg.world,
        trials=trials,
        seed=seed,
        scenario=scenario or cfg.scenario,
        baseline="stationary",
        executor=executor,
        scheduler=scheduler,
        workers=workers,
        **{role: str(folder) for role, folder in robots.items()},
    )


def task_rates(cfg: TransferConfig, out: Path, deployed: dict, trials: int, *engine) -> dict:
    """Each robot alone at its task in the target world: ``trials`` greedy trials of its
    scenario with the simulation policy ("before") and with the deployed one ("after"), the
    other robot standing still (as in training); the same trial seeds for both."""
    rates = {}
    for task, scenario, role, key in OWN_TASKS:
        counts = {}
        for name, policy in (("before", getattr(cfg, role)), ("after", deployed[role])):
            res = play_robots(
                cfg,
                out / task / name,
                {role: policy},
                trials,
                cfg.seed + 3,
                *engine,
                scenario=scenario,
            )
            counts[name] = int(res[key])
        rates[task] = {"scenario": scenario, "trials": trials, **counts}
    return rates


def select_policies(cfg: TransferConfig, relearned: dict, out: Path, *engine):
    """Guard against a re-learned policy that plays worse than the one it came from: the
    simulation pair and the re-learned pair each play ``select_trials`` greedy trials in the
    target world (seeds no other trials use); a robot keeps its re-learned policy only if the
    re-learned pair does at least as well at that robot's task (passes, goals). Not in the
    paper, which deploys the re-learned policies as they are; it costs 2 x select_trials
    trials in the target world."""
    pairs = {"simulation": {r: Path(getattr(cfg, r)) for r in ROLE_SUCCESS}, "relearned": relearned}
    scores = {}
    for name, pair in pairs.items():
        res = play_robots(cfg, out / name, pair, cfg.select_trials, cfg.seed + 2, *engine)
        scores[name] = {k: int(res[k]) for k in ROLE_SUCCESS.values()}
    kept, choice = {}, {}
    for role, key in ROLE_SUCCESS.items():
        better = scores["relearned"][key] >= scores["simulation"][key]
        choice[role] = "relearned" if better else "simulation"
        kept[role] = pairs[choice[role]][role]
    return kept, {"trials": cfg.select_trials, "scores": scores, "kept": choice}


def table2(summary: dict) -> list[dict]:
    """Rows per task and measure: ``play`` (the paper's schedule: the data-collection trials
    before, the greedy trials after, in the collection scenario) and, when played, ``own
    task`` (each robot alone in its task's scenario, simulation policy against deployed)."""
    rows = []
    b, a = summary["before"], summary["after"]
    scenario = summary["config"]["scenario"]
    for task, _, _, key in OWN_TASKS:
        (pb, pbn), (pa_, pan) = PAPER_TABLE2[task]
        paper = {
            "paper_before": pb,
            "paper_before_trials": pbn,
            "paper_after": pa_,
            "paper_after_trials": pan,
        }
        rows.append(
            {
                "task": task,
                "measure": "play",
                "scenario": scenario,
                "before": int(b[key]),
                "before_trials": int(b["trials"]),
                "after": int(a[key]),
                "after_trials": int(a["trials"]),
                **paper,
            }
        )
        own = summary.get("tasks", {}).get(task)
        if own:
            rows.append(
                {
                    "task": task,
                    "measure": "own task",
                    "scenario": own["scenario"],
                    "before": own["before"],
                    "before_trials": own["trials"],
                    "after": own["after"],
                    "after_trials": own["trials"],
                    **paper,
                }
            )
    return rows


def write_tables(out: Path, rows1: list[dict], summary: dict, swap: list[dict]) -> None:
    """table1/table2 (.parquet, .md), model_swap.parquet and report.md."""
    rows2 = table2(summary) if summary.get("before") and summary.get("after") else []
    if rows1:
        write_table_atomic(pa.Table.from_pylist(rows1), out / "table1.parquet")
    if rows2:
        write_table_atomic(pa.Table.from_pylist(rows2), out / "table2.parquet")
    if swap:
        write_table_atomic(pa.Table.from_pylist(swap), out / "model_swap.parquet")
    paper = {(w, o, t): rest for w, o, t, *rest in PAPER_TABLE1}
    t1 = []
    for r in rows1:
        p = paper.get((r["world"], r["observer"], r["target"]))
        t1.append(
            {
                **r,
                "paper l": p[0] if p else "",
                "paper n": p[1] if p else "",
                "paper log|R|": p[2] if p else "",
                "paper AIC": p[3] if p else "",
            }
        )
    text = [
        "# Transfer from simulation",
        "",
        "## Table 1: estimated dimensions",
        "",
        md_table(t1),
        "",
    ]
    write_bytes_atomic(out / "table1.md", md_table(t1).encode())
    if rows2:
        t2 = [
            {
                "task": r["task"],
                "measured in": r["scenario"] + (" (alone)" if r["measure"] == "own task" else ""),
                "before learning": rate(r["before"], r["before_trials"]),
                "after learning": rate(r["after"], r["after_trials"]),
                "paper before": rate(r["paper_before"], r["paper_before_trials"]),
                "paper after": rate(r["paper_after"], r["paper_after_trials"]),
            }
            for r in rows2
        ]
        write_bytes_atomic(out / "table2.md", md_table(t2).encode())
        text += [
            "## Table 2: success in the target world",
            "",
            f"Before: the {summary['before']['trials']} data-collection trials "
            f"({1 - summary['before']['epsilon']:.0%} greedy, {summary['before']['epsilon']:.0%} random); "
            f"after: {summary['after']['trials']} greedy trials of "
            + _after_label(summary)
            + "."
            + (
                " Rows measured alone: each robot in its own task's scenario with the other "
                "standing still, greedy, before with its simulation policy, after with the "
                "deployed one (not in the paper)."
                if summary.get("tasks")
                else ""
            ),
            "",
            md_table(t2),
            "",
        ]
    else:
        text += ["Table 2 needs a world to play in; the target was a folder of logs.", ""]
    if summary.get("relearn"):
        text += ["## Re-learning", ""]
        for role, plan in summary["relearn"].items():
            orders = ", ".join(
                f"{k} n {o['sim_n']} -> {o['real_n']}" for k, o in plan["orders"].items()
            )
            how = (
                f"order grew for {', '.join(plan['grew'])}: the new models in the simulation "
                "state's basis, the simulation policy (bins, Q) went on learning on them"
                if plan["mode"] == "rebase"
                else "no order grew: the simulation policy (models, bins, Q) went on learning"
            )
            text.append(f"- {role}: {how} ({orders})")
        text.append("")
    if swap:
        text += [
            "## Model swap (section 6.2)",
            "",
            "One-step NRMSE (mean over outputs) of each robot's own model and of the other robot's "
            "model for the same target, on the target-world data:",
            "",
            md_table(
                [
                    {k: r[k] for k in ("observer", "target", "own_nrmse", "swapped_nrmse", "ratio")}
                    for r in swap
                ]
            ),
            "",
        ]
    write_bytes_atomic(out / "report.md", "\n".join(text).encode())
