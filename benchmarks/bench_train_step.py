"""Steps per second of the per-step path of ``vslearn train --env sim``.

    python benchmarks/bench_train_step.py --models DIR [--role passer] [--steps 2000]
    python benchmarks/bench_train_step.py --models DIR --baseline REV [--reps 5]

One step is what the learner does every 0.1 s of world time: ``SimEnv.step`` (both robots
driven, the world stepped, both cameras' features, the learner's estimators) and the discrete
state of one module (``Discretiser.index_one``, bins fitted on a warm-up of random play), plus
the model outputs the shaping potential reads. ``bare`` is the world alone (``SoccerWorld.step``).

``--baseline REV``: the same measurement of the code at git revision REV (exported to a
temporary folder) and of this tree, in child processes taken in turns (base, new, new, base,
...) or with ``--together`` both at once, so a machine whose load changes affects both
alike (with ``--together`` only the learner figures start at the same time: the bare
world runs after them); the report gives every pair's speed-up and their median. The steps
are the same in both (same seeds), and the benchmark checks that both trees give the same
discrete states (a hash of them).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("VSLEARN_QUIET", "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def measure(models_dir: Path, role: str, steps: int, warmup: int = 300) -> dict:
    """steps/s of the learner's step and of the bare world, and a hash of the states seen."""
    from vslearn.rl.discretise import fit_discretiser
    from vslearn.rl.envs import SimEnv
    from vslearn.rl.estimator import load_models
    from vslearn.world import SoccerWorld

    models = load_models(models_dir)
    env = SimEnv(role, models)
    keys = sorted(env.estimators)
    rng = np.random.default_rng(0)
    samples: dict[str, list] = {k: [] for k in keys}
    states = env.reset("pass_shoot", 0)
    for _ in range(warmup):
        res = env.step(int(rng.integers(7)))
        for k in keys:
            s = res.states[k]
            samples[k].append(np.full(4, np.nan) if s is None else s[:4])
        if res.done:
            env.reset("pass_shoot", int(rng.integers(1 << 30)))
    disc = fit_discretiser({k: np.array(v) for k, v in samples.items()}, keys, 2, 5, lost_codes=3)
    digest = hashlib.sha256()
    states = env.reset("pass_shoot", 1)
    t0 = time.perf_counter()
    for _ in range(steps):
        res = env.step(int(rng.integers(7)))
        idx = disc.index_one(res.states)
        env.outputs()
        digest.update(idx.to_bytes(4, "little"))
        if res.done:
            states = env.reset("pass_shoot", int(rng.integers(1 << 30)))
            digest.update(disc.index_one(states).to_bytes(4, "little"))
    learner = steps / (time.perf_counter() - t0)

    world = SoccerWorld("sim", seed=0)
    world.reset(scenario="pass_shoot", seed=0)
    t0 = time.perf_counter()
    for _ in range(steps):
        st = world.step({"passer": int(rng.integers(7)), "shooter": int(rng.integers(7))})
        if st.done:
            world.reset(scenario="pass_shoot", seed=int(rng.integers(1 << 30)))
    bare = steps / (time.perf_counter() - t0)
    return {"steps_per_s": learner, "bare_world_steps_per_s": bare, "states": digest.hexdigest()}


def _start(tree: Path, args) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(tree), "VSLEARN_QUIET": "1"}
    cmd = [sys.executable, str(Path(__file__).resolve()), "--models", str(args.models)]
    cmd += ["--role", args.role, "--steps", str(args.steps), "--json"]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, text=True, cwd=tree)


def _result(proc: subprocess.Popen) -> dict:
    out, _ = proc.communicate()
    if proc.returncode:
        raise RuntimeError(f"benchmark child failed ({proc.returncode})")
    return json.loads(out.strip().splitlines()[-1])


def _pair(base: Path, args, rep: int) -> tuple[dict, dict]:
    """One run of each tree: at the same time (``--together``: both see the same load), or
    one after the other (the order alternating between repetitions)."""
    trees = [("base", base), ("new", ROOT)]
    if rep % 2:
        trees.reverse()
    if args.together:
        procs = {name: _start(tree, args) for name, tree in trees}
        res = {name: _result(p) for name, p in procs.items()}
    else:
        res = {name: _result(_start(tree, args)) for name, tree in trees}
    return res["base"], res["new"]


def compare(args) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp) / "base"
        base.mkdir()
        archive = subprocess.run(
            ["git", "-C", str(ROOT), "archive", args.baseline, "vslearn"],
            check=True,
            capture_output=True,
        ).stdout
        subprocess.run(["tar", "-x", "-C", str(base)], input=archive, check=True)
        runs: dict[str, list[dict]] = {"base": [], "new": []}
        for rep in range(args.reps):
            b, n = _pair(base, args, rep)
            runs["base"].append(b)
            runs["new"].append(n)
    ratios = [
        n["steps_per_s"] / b["steps_per_s"] for b, n in zip(runs["base"], runs["new"], strict=True)
    ]
    bare = [
        n["bare_world_steps_per_s"] / b["bare_world_steps_per_s"]
        for b, n in zip(runs["base"], runs["new"], strict=True)
    ]
    hashes = {r["states"] for rs in runs.values() for r in rs}
    return {
        "baseline": args.baseline,
        "role": args.role,
        "steps": args.steps,
        "together": bool(args.together),
        "base_steps_per_s": [round(r["steps_per_s"], 1) for r in runs["base"]],
        "new_steps_per_s": [round(r["steps_per_s"], 1) for r in runs["new"]],
        "speedup": [round(r, 3) for r in ratios],
        "median_speedup": round(statistics.median(ratios), 3),
        "base_bare_world_steps_per_s": [
            round(r["bare_world_steps_per_s"], 1) for r in runs["base"]
        ],
        "new_bare_world_steps_per_s": [round(r["bare_world_steps_per_s"], 1) for r in runs["new"]],
        "median_bare_world_speedup": round(statistics.median(bare), 3),
        "same_states": len(hashes) == 1,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--models", type=Path, required=True, help="a model folder (identify)")
    ap.add_argument("--role", default="passer", choices=("passer", "shooter"))
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--baseline", help="a git revision to compare with (child processes)")
    ap.add_argument("--reps", type=int, default=5, help="pairs of runs with --baseline")
    ap.add_argument(
        "--together",
        action="store_true",
        help="with --baseline: run each pair at the same time (a machine whose load changes)",
    )
    ap.add_argument("--json", action="store_true", help="one JSON line (for --baseline)")
    args = ap.parse_args(argv)
    result = compare(args) if args.baseline else measure(args.models, args.role, args.steps)
    print(json.dumps(result) if args.json else json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
