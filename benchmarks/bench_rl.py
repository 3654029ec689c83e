"""RL benchmarks and the sim study of docs/learning.md.

    python benchmarks/bench_rl.py speed            # Q updates/s (--env log), sim steps/s
    python benchmarks/bench_rl.py study --out DIR  # data -> identify -> train passer, shooter -> 200 trials
    python benchmarks/bench_rl.py shoot-module --models DIR --seeds 0 1 2 [--alpha-min A ...]

Speed: the replay sweep of eq. (7) on 1M synthetic transitions over a 4913 x 7 table (one
core), and sim steps per second with the state estimators in the loop beside the bare world.
The study writes a feature table of random play, identifies the models, trains both robots
with the defaults and evaluates them against the random and scripted behaviours.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("VSLEARN_QUIET", "1")

import numpy as np  # noqa: E402


def bench_updates(n: int = 1_000_000, states: int = 4913, sweeps: int = 20) -> float:
    from vslearn.rl.qlearning import QTable, Schedule, batch_update, td_targets

    rng = np.random.default_rng(0)
    S = rng.integers(states, size=n)
    A = rng.integers(7, size=n)
    S2 = rng.integers(states, size=n)
    R = (rng.random(n) < 0.01).astype(np.float64)
    T = rng.random(n) < 0.01
    q = QTable(states)
    sched = Schedule()
    batch_update(q, S, A, td_targets(R, q.value(S2), T, sched.gamma), sched)  # warm up
    t0 = time.perf_counter()
    for _ in range(sweeps):
        batch_update(q, S, A, td_targets(R, q.value(S2), T, sched.gamma), sched)
    dt = time.perf_counter() - t0
    return n * sweeps / dt


def bench_train_log(models_dir: Path, data: Path, sweeps: int = 200) -> dict:
    """``vslearn train --env log`` end to end: Q updates per second of the replay sweeps."""
    import tempfile

    from vslearn.rl.config import TrainConfig
    from vslearn.stages.train import train

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        config = TrainConfig(role="shooter", env="log", episodes=sweeps)
        s = train(config, models_dir, Path(tmp) / "p", data=data)
        total = time.perf_counter() - t0
    return {
        "train_log_q_updates": s["q_updates"],
        "train_log_sweep_updates_per_s": s["q_updates"] / max(s["wall_time_s"], 1e-9),
        "train_log_total_s": total,
    }


def bench_sim(models_dir: Path | None, steps: int = 3000) -> dict:
    from vslearn.rl.envs import SimEnv
    from vslearn.rl.estimator import load_models
    from vslearn.world import SoccerWorld

    world = SoccerWorld("sim", seed=0)
    rng = np.random.default_rng(0)
    world.reset(scenario="pass_shoot", seed=0)
    t0 = time.perf_counter()
    for _ in range(steps):
        st = world.step({"passer": int(rng.integers(7)), "shooter": int(rng.integers(7))})
        if st.done:
            world.reset(scenario="pass_shoot", seed=int(rng.integers(1 << 30)))
    bare = steps / (time.perf_counter() - t0)
    out = {"world_steps_per_s": bare}
    if models_dir is not None:
        models = load_models(models_dir)
        env = SimEnv("shooter", models)
        env.reset("pass_shoot", 0)
        t0 = time.perf_counter()
        for _ in range(steps):
            res = env.step(int(rng.integers(7)))
            if res.done:
                env.reset("pass_shoot", int(rng.integers(1 << 30)))
        out["sim_env_steps_per_s"] = steps / (time.perf_counter() - t0)
        out["estimators"] = len(env.estimators)
    return out


def simulate_table(path: Path, episodes: int, seed: int = 0) -> Path:
    """A feature table of random play, made as a user would: ``vslearn collect`` (the world's
    ``random`` behaviour for both robots, a third of the episodes in each scenario, no images),
    then ``vslearn extract --source features``."""
    from vslearn.stages.collect import CollectConfig, collect
    from vslearn.stages.extract import ExtractConfig, extract

    logs = path.parent / "random_logs"
    folders = []
    for i, scenario in enumerate(("pass", "shoot", "pass_shoot")):
        count = episodes // 3 + (1 if i < episodes % 3 else 0)
        folder = logs / scenario
        collect(
            CollectConfig(
                out=str(folder),
                episodes=count,
                behaviour="random",
                scenario=scenario,
                images=False,
                seed=seed,
            )
        )
        folders.append(folder)
    extract(ExtractConfig(source="features"), folders, path)
    return path


def study(
    out: Path,
    seed: int,
    data_episodes: int,
    trials: int,
    passer_episodes: int | None,
    shooter_episodes: int | None,
    model_inputs: list[str] | None = None,
) -> dict:
    from vslearn.rl.config import TrainConfig
    from vslearn.rl.evaluation import run_trials
    from vslearn.stages.identify import identify
    from vslearn.stages.train import train
    from vslearn.sysid.config import IdentifyConfig
    from vslearn.sysid.search import CVASearch

    out.mkdir(parents=True, exist_ok=True)
    report: dict = {}
    table = out / "random_play.parquet"
    if not table.exists():
        t0 = time.perf_counter()
        simulate_table(table, data_episodes, seed)
        report["data_s"] = time.perf_counter() - t0
    models = out / "models"
    if not models.exists():
        t0 = time.perf_counter()
        config = IdentifyConfig(model_inputs=model_inputs, search=CVASearch(lmax=4, nmax=6))
        identify(config, [table], models, workers=1)
        report["identify_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    passer = TrainConfig(role="passer", episodes=passer_episodes, seed=seed, learner="paper")
    report["passer_train"] = train(passer, models, out / "passer")
    report["passer_train"]["total_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    shooter = TrainConfig(role="shooter", episodes=shooter_episodes, seed=seed, learner="paper")
    report["shooter_train"] = train(shooter, models, out / "shooter", passer=out / "passer")
    report["shooter_train"]["total_s"] = time.perf_counter() - t0
    ev = {}
    for name, p, s in (
        ("learned", out / "passer", out / "shooter"),
        ("scripted", "scripted", "scripted"),
        ("random", "random", "random"),
    ):
        ev[name] = {
            "pass": run_trials("pass", trials, seed + 1, passer=p, shooter=None, keep_rows=False),
            "shoot": run_trials("shoot", trials, seed + 1, passer=None, shooter=s, keep_rows=False),
            "pass_shoot": run_trials(
                "pass_shoot", trials, seed + 1, passer=p, shooter=s, keep_rows=False
            ),
        }
    report["evaluation"] = ev
    (out / "study.json").write_text(json.dumps(report, indent=2, default=str))
    return report


def retrain_shooter(study_dir: Path, out: Path, seed: int, trials: int = 200) -> dict:
    """Retrain only the shooter (defaults) on a study's models and passer; the study's trials."""
    from vslearn.rl.config import TrainConfig
    from vslearn.rl.evaluation import run_trials
    from vslearn.rl.policy import load_policy
    from vslearn.stages.train import train

    passer = study_dir / "passer"
    t = train(
        TrainConfig(role="shooter", seed=seed, learner="paper"),
        study_dir / "models",
        out,
        passer=passer,
    )
    policy = load_policy(out)
    report = {
        "shooter_train": {k: t[k] for k in ("episodes", "steps", "wall_time_s")},
        "shoot": run_trials("shoot", trials, seed + 1, shooter=policy, keep_rows=False),
        "pass_shoot": run_trials(
            "pass_shoot", trials, seed + 1, passer=passer, shooter=policy, keep_rows=False
        ),
    }
    policy.controller.kernels = None  # the shoot module alone, no modular split
    report["shoot_module_alone"] = run_trials(
        "shoot", trials, seed + 1, shooter=policy, keep_rows=False
    )
    return report


def truth_state_env(role: str, models: dict, config):
    """The sim env with each target's state replaced by the truth in the robot's frame:
    [distance, bearing] (m, rad, left positive), padded with zeros to the model's order,
    never lost. A diagnostic: the same learner and bins on states that lack nothing the
    camera hides (the rewards and the shaping stay the camera's)."""
    import math

    from vslearn.rl.envs import SimEnv

    class TruthStateEnv(SimEnv):
        def observe_states(self, observation, u_prev):
            # keeps the estimators (shaping) going
            states = super().observe_states(observation, u_prev)
            truth = self.world.truth
            me = truth[self.role]
            for key, model in self.models.items():
                target = truth[key.split("/", 1)[1]]
                dx, dy = target["x"] - me["x"], target["y"] - me["y"]
                bearing = math.atan2(dy, dx) - me["theta"]
                bearing = (bearing + math.pi) % (2 * math.pi) - math.pi
                vec = np.zeros(model.n)
                vec[:2] = math.hypot(dx, dy), bearing
                states[key] = vec
                states.pop(f"{key}#side", None)
            return states

    return TruthStateEnv(role, models, world=config.world)


def truth_bins(controller, step_deg: float = 16.0):
    """The controller's modules with every bearing component cut every ``step_deg`` across the
    camera's 80-degree view, plus one bin on either side outside it (where the camera has its
    lost codes); distance keeps its quantile bins. The default, 16 degrees, gives five bins in
    view, as the CVA image column has. New, empty Q tables."""
    from vslearn.rl.discretise import Discretiser, TargetBins
    from vslearn.rl.modular import ModularController, Module

    modules = []
    for m in controller.modules:
        targets = []
        bearing = np.radians(np.arange(-40.0, 40.0 + step_deg / 2, step_deg))
        for t in m.disc.targets:
            edges = np.full((2, len(bearing)), np.inf)
            edges[0, : int(np.isfinite(t.edges[0]).sum())] = t.edges[0][np.isfinite(t.edges[0])]
            edges[1] = bearing
            targets.append(TargetBins(t.key, edges, t.lost_codes))
        modules.append(Module(m.spec, m.role, Discretiser(targets)))
    return ModularController(modules)


def module_alone(
    models_dir: Path,
    seeds,
    episodes: int,
    trials: int,
    module: str = "shoot",
    truth_states: bool = False,
    truth_bearing_step: float = 16.0,
    save: Path | None = None,
    **settings,
) -> list[dict]:
    """One module alone (``shoot``: the shooter's hard skill; ``pass``: the passer's only
    one): its phase only, per seed, then ``trials`` greedy trials of it in its scenario
    without the modular split (trial seeds 10**6 + i, never used in training). ``settings``
    go to TrainConfig or its Schedule. ``truth_states``: learn and play on
    :func:`truth_state_env` (its trials are the learner's own greedy episodes, on seeds no
    training used). ``save``: write each seed's module as a policy folder ``save/seed<S>``
    (camera states only), for the play probes of ``model_lookahead.py``."""
    from dataclasses import fields

    from vslearn.rl.config import TrainConfig
    from vslearn.rl.estimator import load_models
    from vslearn.rl.evaluation import run_trials
    from vslearn.rl.learner import Progress, play_greedy, train_online
    from vslearn.rl.policy import Policy, save_policy
    from vslearn.rl.qlearning import Schedule
    from vslearn.rl.setup import build_modules, make_env, role_models, sample_states

    role = {"shoot": "shooter", "pass": "passer"}[module]
    models = role_models(load_models(models_dir), role, models_dir)
    sched_names = {f.name for f in fields(Schedule)}
    schedule = Schedule(**{k: v for k, v in settings.items() if k in sched_names})
    rest = {k: v for k, v in settings.items() if k not in sched_names}
    out = []
    for seed in seeds:
        config = TrainConfig(
            role=role, seed=seed, schedule=schedule, learner="paper", **{"restarts": 1, **rest}
        )
        config.phases = lambda n=episodes * config.runs(module): [(module, n)]  # this phase only
        make = truth_state_env if truth_states else lambda *a: make_env("sim", *a)
        env = make(role, models, config)
        samples = sample_states(env, role, models, config)
        controller = build_modules(role, samples, config, models)
        if truth_states:
            controller = truth_bins(controller, truth_bearing_step)
        t0 = time.perf_counter()
        train_online(env, controller, samples, config, Progress())
        wall = time.perf_counter() - t0
        if truth_states:
            wins = play_greedy(env, controller, module, 0, config, trials, 4)[0]
        else:
            meta = {"seed": seed, "estimator": {"carry": config.carry}}
            policy = Policy(role, models, controller, meta)
            ev = run_trials(
                module, trials, 10**6, keep_rows=False, world=config.world, **{role: policy}
            )
            wins = ev["shoot_success" if module == "shoot" else "pass_success"]
            if save is not None:
                save_policy(
                    save / f"seed{seed}", role, models, controller, {"seed": seed}, config.carry
                )
        out.append({"seed": seed, "successes": wins, "trials": trials, "wall_s": wall})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    sub = ap.add_subparsers(dest="cmd", required=True)
    sp = sub.add_parser("speed")
    sp.add_argument("--models", type=Path, default=None, help="model folder for the sim-env figure")
    sp.add_argument(
        "--data", type=Path, default=None, help="feature table for the --env log figure"
    )
    st = sub.add_parser("study")
    st.add_argument("--out", type=Path, required=True)
    st.add_argument("--seed", type=int, default=0)
    st.add_argument("--data-episodes", type=int, default=300)
    st.add_argument("--trials", type=int, default=200)
    st.add_argument("--passer-episodes", type=int, default=None)
    st.add_argument("--shooter-episodes", type=int, default=None)
    st.add_argument("--model-inputs", default=None, help="identify's, e.g. u_v,u_phi,u_turn")
    rs = sub.add_parser("shooter", help="retrain the shooter on a study folder's models/passer")
    rs.add_argument("--study", type=Path, required=True)
    rs.add_argument("--out", type=Path, required=True)
    rs.add_argument("--seed", type=int, default=0)
    rs.add_argument("--trials", type=int, default=200)
    sm = sub.add_parser("module", aliases=["shoot-module"], help="one module alone, several seeds")
    sm.add_argument("--module", choices=("shoot", "pass"), default="shoot")
    sm.add_argument("--models", type=Path, required=True)
    sm.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    sm.add_argument("--episodes", type=int, default=2400)
    sm.add_argument("--trials", type=int, default=200)
    sm.add_argument("--alpha-min", type=float, default=None)
    sm.add_argument("--eval-episodes", type=int, default=None)
    sm.add_argument("--lost-codes", type=int, default=None)
    sm.add_argument("--hold-max", type=int, default=None)
    sm.add_argument("--gamma", type=float, default=None)
    sm.add_argument("--world", type=str, default=None, help="train and play in this world")
    sm.add_argument("--dims", type=int, default=None)
    sm.add_argument("--restarts", type=int, default=None, help="runs of the phase (default 1)")
    sm.add_argument("--shaping", type=float, default=None, help="potential-based shaping weight")
    sm.add_argument("--bins", type=str, default=None, help="a count or a comma list per component")
    sm.add_argument("--tilings", type=int, default=None, help="tile coding: shifted bin copies")
    sm.add_argument("--carry", type=int, default=None, help="occlusion carry-over steps")
    sm.add_argument(
        "--truth-states",
        action="store_true",
        help="diagnostic: learn on the truth (distance, bearing) instead of the CVA states",
    )
    sm.add_argument(
        "--truth-bearing-step",
        type=float,
        default=16.0,
        help="with --truth-states: degrees per bearing bin in the 80-degree view",
    )
    sm.add_argument("--save", type=Path, default=None, help="write each seed's policy folder here")
    args = ap.parse_args(argv)
    if args.cmd in ("module", "shoot-module"):
        names = (
            "alpha_min",
            "eval_episodes",
            "lost_codes",
            "hold_max",
            "gamma",
            "world",
            "dims",
            "bins",
            "restarts",
            "shaping",
            "tilings",
            "carry",
        )
        settings = {k: getattr(args, k) for k in names if getattr(args, k) is not None}
        if "bins" in settings:
            from vslearn.rl.config import parse_bins

            settings["bins"] = parse_bins(settings["bins"])
        rows = module_alone(
            args.models,
            args.seeds,
            args.episodes,
            args.trials,
            args.module,
            args.truth_states,
            args.truth_bearing_step,
            args.save,
            **settings,
        )
        for r in rows:
            print(
                f"seed {r['seed']}: successes {r['successes']}/{r['trials']}"
                f"  train {r['wall_s']:.0f} s"
            )
        total = sum(r["successes"] for r in rows)
        print(f"{args.module} {settings or 'defaults'}: {total}/{sum(r['trials'] for r in rows)}")
        return 0
    if args.cmd == "shooter":
        r = retrain_shooter(args.study, args.out, args.seed, args.trials)
        for name in ("shoot", "pass_shoot", "shoot_module_alone"):
            ev = r[name]
            print(
                f"{name}: passes {ev['pass_success']} goals {ev['shoot_success']}/{ev['trials']}"
                f" collisions {ev['collisions']}"
            )
        t = r["shooter_train"]
        print(
            f"shooter training: episodes {t['episodes']} steps {t['steps']} wall {t['wall_time_s']} s"
        )
        return 0
    if args.cmd == "speed":
        ups = bench_updates()
        print(f"Q updates/s (--env log replay sweep, 1M transitions, 4913x7 table): {ups:,.0f}")
        sim = bench_sim(args.models)
        if args.models is not None and args.data is not None:
            sim.update(bench_train_log(args.models, args.data))
        for k, v in sim.items():
            print(f"{k}: {v:,.0f}" if isinstance(v, float) else f"{k}: {v}")
        return 0
    report = study(
        args.out,
        args.seed,
        args.data_episodes,
        args.trials,
        args.passer_episodes,
        args.shooter_episodes,
        args.model_inputs.split(",") if args.model_inputs else None,
    )
    for name, ev in report["evaluation"].items():
        print(
            f"{name:>9}: pass {ev['pass']['pass_success']}/{ev['pass']['trials']}  "
            f"shoot {ev['shoot']['shoot_success']}/{ev['shoot']['trials']}  "
            f"pass_shoot pass {ev['pass_shoot']['pass_success']} goal {ev['pass_shoot']['shoot_success']}"
        )
    for role in ("passer", "shooter"):
        t = report[f"{role}_train"]
        print(
            f"{role} training: episodes {t['episodes']} steps {t['steps']} wall {t['total_s']:.1f} s"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
