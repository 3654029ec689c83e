"""Table 1 across worlds: the l/AIC search on the same random play in sim, real and harsh.

For each world (and ``real`` without its vision noise, to split the physics from the camera):
collect random play (``--episodes`` per scenario, pass and shoot, seed 0, no images),
identify it with identify's defaults (l <= 10, n <= 10, the per-window AIC rule) and with
the pipeline's cap (``--lmax 4 --nmax 6``), then print each model's l, n and log|R| beside
two statistics of the other robot's features in the image (the model outputs): log det of
their spread, cov(y), and of their one-step change, cov(y(t+1) - y(t)), over steps where it
is visible in both frames. The one-step change is what a predictor cannot know from the past
when the other robot is moved by its own random commands, so it tracks log|R|.

    python benchmarks/table1_worlds.py --out DIR [--episodes 100]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import sys
from pathlib import Path

import numpy as np

os.environ.setdefault("VSLEARN_QUIET", "1")

from vslearn.cli import run  # noqa: E402

WORLDS = ("sim", "real", "real_quiet", "harsh")
ROWS = (
    ("shooter", "ball"),
    ("shooter", "goal"),
    ("shooter", "passer"),
    ("passer", "ball"),
    ("passer", "shooter"),
)
ROBOT_OUTPUTS = ["robot_area", "robot_cx", "robot_cy", "robot_h", "robot_w"]


def quiet_real(folder: Path) -> Path:
    """``real`` with its vision noise off: no dropped frames, no feature noise."""
    path = folder / "real_quiet.toml"
    path.write_text(
        'name = "real_quiet"\nbase = "real"\n[noise]\ndrop_prob = 0.0\nfeature_sigma = 0.0\n'
    )
    return path


def must(argv: list[str]) -> None:
    """Run one vslearn command, its console tables kept out of this script's output."""
    with contextlib.redirect_stdout(io.StringIO()):
        code = run(argv)
    if code != 0:
        sys.exit(f"vslearn {' '.join(argv)}: exit {code}")


def robot_motion(table: Path, observer: str) -> tuple[float, float, float]:
    """(visible share, log det cov(y), log det cov(dy)) of the other robot for ``observer``."""
    import pyarrow.parquet as pq

    names = ["log", "episode", "step", "observer", "robot_visible", *ROBOT_OUTPUTS]
    t = pq.read_table(table, columns=names)
    c = {k: t.column(k).to_numpy(zero_copy_only=False) for k in names}
    mine = c["observer"] == observer
    order = np.lexsort((c["step"][mine], c["episode"][mine], c["log"][mine]))
    col = {k: v[mine][order] for k, v in c.items()}
    Y = np.column_stack([col[k].astype(float) for k in ROBOT_OUTPUTS])
    seen = col["robot_visible"].astype(bool)
    next_of = (
        (col["log"][1:] == col["log"][:-1])
        & (col["episode"][1:] == col["episode"][:-1])
        & (col["step"][1:] == col["step"][:-1] + 1)
        & seen[1:]
        & seen[:-1]
    )
    dY = (Y[1:] - Y[:-1])[next_of]
    spread = np.linalg.slogdet(np.cov(Y[seen].T))[1]
    change = np.linalg.slogdet(np.cov(dY.T))[1]
    return float(seen.mean()), float(spread), float(change)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--episodes", type=int, default=100)
    a = p.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    results = {}
    for world in WORLDS:
        d = a.out / world
        profile = str(quiet_real(a.out)) if world == "real_quiet" else world
        for scenario in ("pass", "shoot"):
            if not (d / "logs" / scenario).exists():
                must(
                    ["collect", "--out", str(d / "logs" / scenario), "--episodes"]
                    + [str(a.episodes), "--behaviour", "random", "--scenario", scenario]
                    + ["--no-images", "--seed", "0", "--world", profile]
                )
        table = d / "features.parquet"
        if not table.exists():
            must(["extract", str(d / "logs"), "--source", "features", "--out", str(table)])
        rows = {}
        for label, flags in (("defaults", []), ("cap 4/6", ["--lmax", "4", "--nmax", "6"])):
            models = d / ("models" if not flags else "models_capped")
            if not models.exists():
                must(["identify", str(table), "--out", str(models), *flags])
            for obs, target in ROWS:
                m = json.loads((models / f"{obs}_{target}.json").read_text())
                rows.setdefault(f"{obs}/{target}", {})[label] = (m["l"], m["n"], m["log_det_R"])
        motion = {obs: robot_motion(table, obs) for obs in ("shooter", "passer")}
        results[world] = (rows, motion)

    print("Table 1 per world: l, n, log|R| with identify's defaults | with the cap 4/6")
    print(f"{'model':<18}" + "".join(f"{w:>26}" for w in WORLDS))
    for obs, target in ROWS:
        key = f"{obs}/{target}"
        cells = []
        for w in WORLDS:
            (l1, n1, r1), (l2, n2, r2) = (
                results[w][0][key]["defaults"],
                results[w][0][key]["cap 4/6"],
            )
            cells.append(f"{l1:>2},{n1:>2},{r1:6.2f} | {l2},{n2},{r2:6.2f}")
        print(f"{key:<18}" + "".join(f"{c:>26}" for c in cells))
    print()
    print("the other robot in the image: visible share, log det cov(y), log det cov(dy)")
    for obs in ("shooter", "passer"):
        cells = ["{:.3f} {:6.2f} {:6.2f}".format(*results[w][1][obs]) for w in WORLDS]
        print(f"{obs + ' sees it':<18}" + "".join(f"{c:>26}" for c in cells))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
