"""The human report of ``vslearn evaluate``: report.md with the success table and PNG figures."""

from __future__ import annotations

import shutil
from pathlib import Path

from vslearn.logs.artifacts import write_bytes_atomic
from vslearn.report.figures import (
    camera_strip,
    evenly_spaced,
    save_png,
    save_top_view,
    success_bars,
)
from vslearn.report.markdown import md_table, rate

IMG = "img"


def write_report(out: Path, rows: list[dict], summary: dict, training: list) -> Path:
    """report.md plus img/*.png in ``out``; filmed trials carry '_film' in their row."""
    img = out / IMG
    img.mkdir(exist_ok=True)
    n = summary["trials"]
    lines = [
        f"# Evaluation: {summary['scenario']} in world `{summary['world']}`",
        "",
        f"{n} trials, seed {summary['seed']}. Passer: `{summary['agents']['passer']}`; "
        f"shooter: `{summary['agents']['shooter']}`.",
        "",
        md_table(
            [
                {"": "pass", "success": rate(summary["pass_success"], n)},
                {"": "shoot", "success": rate(summary["shoot_success"], n)},
                {"": "collisions (total)", "success": summary["collisions"]},
            ]
        ),
        "",
    ]
    success_bars(
        [(summary["world"], summary["pass_rate"], summary["shoot_rate"])], img / "success.png"
    )
    lines += [f"![success rates]({IMG}/success.png)", ""]
    for row in rows:
        film = row.pop("_film", None)
        if film is None:
            continue
        t = row["trial"]
        outcome = ", ".join(k for k in ("passed", "scored") if row[k]) or "no pass, no goal"
        lines += [f"## Trial {t} ({outcome}, {row['steps']} steps)", ""]
        save_top_view(img / f"trial{t}_top.png", film["top_view"])
        lines += [f"![top view of trial {t}]({IMG}/trial{t}_top.png)", ""]
        for role, frames in film["frames"].items():
            picks = evenly_spaced(len(frames))
            save_png(img / f"trial{t}_{role}.png", camera_strip(frames, picks))
            lines += [
                f"{role} camera:",
                "",
                f"![{role} camera, trial {t}]({IMG}/trial{t}_{role}.png)",
                "",
            ]
    for folder in training:
        folder = Path(folder)
        curves = folder / "curves.png"
        if curves.is_file():
            name = f"curves_{folder.name}.png"
            shutil.copyfile(curves, img / name)
            lines += [
                f"## Learning curves: `{folder}`",
                "",
                f"![learning curves]({IMG}/{name})",
                "",
            ]
    return write_bytes_atomic(out / "report.md", "\n".join(lines).encode())
