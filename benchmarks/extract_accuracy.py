"""Accuracy of `vslearn extract` (the vision) against the logged geometry of `vslearn collect` logs.

    python benchmarks/extract_accuracy.py [--episodes 30] [--worlds sim,real,real-clean]
                                          [--colors sim] [--logs DIR ...] [--seed 11]

For each world it runs ``vslearn collect`` (random behaviour, images on) into a temporary
folder, then ``extract`` with ``source="images"`` and ``source="features"`` on the same logs,
joins the two tables on (log, observer, step) and prints per target: visibility agreement,
median (and 90th percentile) centre error in pixels, median relative area error, and the
median error of the shape features (ball radius, goal corners, robot height/width).

``real-clean`` is the ``real`` world with ``feature_sigma = 0``: the ``real`` profile adds
Gaussian noise (0.7 px) to the *logged* features, so only the clean variant measures the
vision alone on noisy, blurred, colour-shifted images.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from vslearn.logs.tables import read_feature_table
from vslearn.stages.extract import ExtractConfig, extract

CLEAN_REAL = 'name = "real-clean"\nbase = "real"\n\n[noise]\nfeature_sigma = 0.0\n'


def collect(world: str, out: Path, episodes: int, seed: int) -> None:
    cmd = [
        sys.executable,
        "-m",
        "vslearn",
        "collect",
        "--out",
        str(out),
        "--episodes",
        str(episodes),
        "--world",
        world,
        "--seed",
        str(seed),
        "--behaviour",
        "random",
        "--images",
    ]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)


def _key(table) -> dict:
    cols = {c: table.column(c).to_numpy(zero_copy_only=False) for c in table.column_names}
    keys = [
        f"{a}|{b}|{c}|{d}"
        for a, b, c, d in zip(
            cols["log"], cols["episode"], cols["observer"], cols["step"], strict=True
        )
    ]
    return {k: i for i, k in enumerate(keys)}, cols


def compare(img_path: Path, feat_path: Path) -> dict:
    img_idx, img = _key(read_feature_table(img_path))
    ref_idx, ref = _key(read_feature_table(feat_path))
    common = [k for k in ref_idx if k in img_idx]
    a = np.array([img_idx[k] for k in common])
    b = np.array([ref_idx[k] for k in common])
    out = {"frames": len(common)}
    shapes = {
        "ball": [("r",)],
        "goal": [(f"x{i}", f"y{i}") for i in range(1, 5)],
        "robot": [("h",), ("w",)],
    }
    for target in ("ball", "goal", "robot"):
        va, vb = img[f"{target}_visible"][a].astype(bool), ref[f"{target}_visible"][b].astype(bool)
        both = va & vb
        ex, ey = (
            img[f"{target}_cx"][a][both] - ref[f"{target}_cx"][b][both],
            img[f"{target}_cy"][a][both] - ref[f"{target}_cy"][b][both],
        )
        centre = np.hypot(ex, ey)
        area_ref = ref[f"{target}_area"][b][both]
        with np.errstate(divide="ignore", invalid="ignore"):  # noisy logged areas can be ~0
            area = np.abs(img[f"{target}_area"][a][both] - area_ref) / area_ref
        shape = []
        for keys in shapes[target]:
            if len(keys) == 1:
                shape.append(
                    np.abs(
                        img[f"{target}_{keys[0]}"][a][both] - ref[f"{target}_{keys[0]}"][b][both]
                    )
                )
            else:
                dx = img[f"{target}_{keys[0]}"][a][both] - ref[f"{target}_{keys[0]}"][b][both]
                dy = img[f"{target}_{keys[1]}"][a][both] - ref[f"{target}_{keys[1]}"][b][both]
                shape.append(np.hypot(dx, dy))
        shape_err = np.concatenate(shape) if shape else np.array([])
        out[target] = {
            "visible_ref": int(vb.sum()),
            "visibility_agreement": float((va == vb).mean()),
            "only_vision": int((va & ~vb).sum()),
            "only_geometry": int((~va & vb).sum()),
            "centre_median_px": float(np.median(centre)) if centre.size else float("nan"),
            "centre_p90_px": float(np.percentile(centre, 90)) if centre.size else float("nan"),
            "area_median_rel": float(np.median(area)) if area.size else float("nan"),
            "shape_median_px": float(np.median(shape_err)) if shape_err.size else float("nan"),
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--worlds", default="sim,real,real-clean")
    parser.add_argument(
        "--colors", default=None, help="colour profile (default: sim for sim, real otherwise)"
    )
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--logs", nargs="*", help="use these collect folders instead (one world)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        runs = []
        if args.logs:
            runs.append(("given", [Path(p) for p in args.logs], args.colors or "sim"))
        else:
            for world in args.worlds.split(","):
                spec = world
                if world == "real-clean":
                    spec = str(tmp / "real-clean.toml")
                    Path(spec).write_text(CLEAN_REAL)
                logs = tmp / f"logs-{world}"
                collect(spec, logs, args.episodes, args.seed)
                runs.append((world, [logs], args.colors or ("sim" if world == "sim" else "real")))
        for world, logs, colors in runs:
            img, feat = tmp / f"{world}-img.parquet", tmp / f"{world}-feat.parquet"
            s = extract(ExtractConfig(source="images", colors=colors), logs, img)
            extract(ExtractConfig(source="features"), logs, feat)
            res = compare(img, feat)
            print(
                f"\n== world {world}, colours {colors}: {res['frames']} frames "
                f"({s['frames_per_second']} frames/s end to end)"
            )
            print(
                f"{'target':<7}{'vis.ref':>8}{'agree':>9}{'+vis':>6}{'-vis':>6}{'centre med':>12}{'p90':>8}"
                f"{'area med':>10}{'shape med':>11}"
            )
            for target in ("ball", "goal", "robot"):
                r = res[target]
                print(
                    f"{target:<7}{r['visible_ref']:>8}{r['visibility_agreement']:>9.4f}{r['only_vision']:>6}"
                    f"{r['only_geometry']:>6}{r['centre_median_px']:>12.3f}{r['centre_p90_px']:>8.3f}"
                    f"{r['area_median_rel']:>10.4f}{r['shape_median_px']:>11.3f}"
                )


if __name__ == "__main__":
    main()
