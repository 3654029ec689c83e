"""Learning curves: return and success per window of episodes, as Parquet and PNG."""

from __future__ import annotations

from pathlib import Path

import numpy as np

CURVE_COLUMNS = (
    "kind",
    "phase",
    "window",
    "first_episode",
    "last_episode",
    "episodes",
    "mean_return",
    "success_rate",
    "mean_steps",
    "relearn_fraction",
)


def windows(rows: list[dict], per_phase: int = 40) -> dict[str, list]:
    """Aggregate per-episode rows into about ``per_phase`` windows per phase."""
    out: dict[str, list] = {c: [] for c in CURVE_COLUMNS}
    phases = list(dict.fromkeys(r["phase"] for r in rows))
    for phase in phases:
        sel = [r for r in rows if r["phase"] == phase]
        size = max(1, int(np.ceil(len(sel) / per_phase)))
        for w, start in enumerate(range(0, len(sel), size)):
            chunk = sel[start : start + size]
            out["kind"].append("training")
            out["phase"].append(phase)
            out["window"].append(w)
            out["first_episode"].append(int(chunk[0]["episode"]))
            out["last_episode"].append(int(chunk[-1]["episode"]))
            out["episodes"].append(len(chunk))
            out["mean_return"].append(float(np.mean([r["return"] for r in chunk])))
            out["success_rate"].append(float(np.mean([bool(r["success"]) for r in chunk])))
            out["mean_steps"].append(float(np.mean([r["steps"] for r in chunk])))
            out["relearn_fraction"].append(
                float(np.mean([r.get("relearn_fraction", 0.0) for r in chunk]))
            )
    return out


def add_evaluations(data: dict[str, list], rows: list[dict], evals: list[dict]) -> None:
    """Append the greedy evaluations made during training (kind "greedy") to ``data``."""
    offset = {}
    for r in rows:
        offset.setdefault(r["phase"], int(r["episode"]) - int(r["phase_episode"]))
    for i, e in enumerate(evals):
        ep = offset.get(e["phase"], 0) + int(e["phase_episode"]) - 1
        for c, v in (
            ("kind", "greedy"),
            ("phase", e["phase"]),
            ("window", i),
            ("first_episode", ep),
            ("last_episode", ep),
            ("episodes", 0),
            ("mean_return", float("nan")),
            ("success_rate", float(e["success_rate"])),
            ("mean_steps", float("nan")),
            ("relearn_fraction", float("nan")),
        ):
            data[c].append(v)


def write_curves(
    rows: list[dict], folder: str | Path, title: str = "", evals: list[dict] | None = None
) -> tuple[Path, Path]:
    """curves.parquet and curves.png in ``folder`` (both atomic): training windows (kind
    "training") and the greedy evaluations of the kept-snapshot rule (kind "greedy")."""
    import pyarrow as pa

    from vslearn.logs.artifacts import atomic_path
    from vslearn.logs.tables import write_table_atomic

    folder = Path(folder)
    data = windows(rows)
    add_evaluations(data, rows, evals or [])
    table = pa.table({c: data[c] for c in CURVE_COLUMNS})
    parquet = write_table_atomic(table, folder / "curves.parquet")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    for phase in dict.fromkeys(data["phase"]):
        idx = [
            i for i, p in enumerate(data["phase"]) if p == phase and data["kind"][i] == "training"
        ]
        x = [data["last_episode"][i] + 1 for i in idx]
        line = axes[0].plot(x, [data["mean_return"][i] for i in idx], label=phase)[0]
        axes[1].plot(x, [data["success_rate"][i] for i in idx], color=line.get_color())
        g = [i for i, p in enumerate(data["phase"]) if p == phase and data["kind"][i] == "greedy"]
        if g:
            axes[1].plot(
                [data["last_episode"][i] + 1 for i in g],
                [data["success_rate"][i] for i in g],
                "o",
                color=line.get_color(),
                label=f"{phase}: greedy evaluation",
            )
    if any(k == "greedy" for k in data["kind"]):
        axes[1].legend(loc="best", fontsize=7)
    axes[0].set_ylabel("mean return")
    axes[1].set_ylabel("success rate")
    axes[1].set_xlabel("episode (sweep for --env log)")
    axes[1].set_ylim(-0.02, 1.02)
    axes[0].legend(loc="best", fontsize=8)
    axes[0].set_title(title or "learning curves")
    fig.tight_layout()
    png = folder / "curves.png"
    with atomic_path(png) as tmp:
        fig.savefig(tmp, format="png", dpi=90)
    plt.close(fig)
    return parquet, png
