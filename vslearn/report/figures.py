"""PNG figures: camera strips (like the paper's Fig. 7), top views with their legend,
success bars."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from vslearn.logs.artifacts import atomic_path


def save_png(path: str | Path, rgb: np.ndarray) -> Path:
    """Write an RGB uint8 image as PNG, atomically."""
    import cv2

    ok, data = cv2.imencode(".png", np.ascontiguousarray(rgb[:, :, ::-1]))
    if not ok:  # pragma: no cover - cv2 failure
        raise RuntimeError(f"could not encode {path}")
    with atomic_path(path) as tmp:
        tmp.write_bytes(data.tobytes())
    return Path(path)


def camera_strip(
    frames: Sequence[np.ndarray],
    picks: Sequence[int],
    scale: int = 2,
    labels: Sequence[str] | None = None,
    dt: float = 0.1,
) -> np.ndarray:
    """Frames ``picks`` side by side, enlarged ``scale`` times, each labelled (default: its time)."""
    import cv2

    tiles = []
    for j, i in enumerate(picks):
        img = cv2.resize(frames[i], None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
        label = labels[j] if labels else f"t={i * dt:.1f}s"
        cv2.putText(
            img, label, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA
        )
        tiles.append(img)
        tiles.append(np.full((img.shape[0], 4, 3), 255, np.uint8))
    return np.hstack(tiles[:-1])


def evenly_spaced(n: int, count: int = 6) -> list[int]:
    """``count`` frame indices spread over ``n`` frames, first and last included."""
    return np.linspace(0, max(n - 1, 0), min(count, max(n, 1))).round().astype(int).tolist()


def _hex(rgb: Sequence[int]) -> str:
    return "#{:02x}{:02x}{:02x}".format(*(int(v) for v in rgb))


def top_view_legend() -> list:
    """Legend handles of a top view (vslearn.world.render.top_view): what each colour and
    mark means."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    from vslearn.contract_colors import CONTRACT_RGB as C
    from vslearn.world.render import FOV_PX, TRAIL_PX

    def path(name: str) -> Line2D:
        return Line2D([], [], color=_hex(C[name]), lw=TRAIL_PX, label=f"{name}'s path")

    return [
        Patch(facecolor=_hex(C["passer"]), edgecolor="black", label="passer (black line: heading)"),
        Patch(
            facecolor=_hex(C["shooter"]), edgecolor="black", label="shooter (black line: heading)"
        ),
        Line2D([], [], ls="", marker="o", ms=8, color=_hex(C["ball"]), mec="none", label="ball"),
        Patch(facecolor=_hex(C["goal"]), label="goal"),
        path("passer"),
        path("shooter"),
        path("ball"),
        Line2D([], [], color="#606060", lw=FOV_PX * 0.8, label="camera's view (thin, its colour)"),
    ]


def top_view_figure(rgb: np.ndarray, title: str = ""):
    """A matplotlib Figure of a top view image with its legend below (the caller closes it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h, w = rgb.shape[:2]
    fig, ax = plt.subplots(figsize=(max(w / 100, 6.0), h / 100 + 0.75), dpi=100)
    ax.imshow(rgb, interpolation="nearest")
    ax.set_axis_off()
    if title:
        ax.set_title(title, fontsize=9)
    ax.legend(
        handles=top_view_legend(),
        loc="upper center",
        bbox_to_anchor=(0.5, 0.0),
        ncol=3,
        fontsize=7,
        frameon=False,
        handlelength=1.6,
        columnspacing=1.0,
    )
    fig.subplots_adjust(
        left=0.01, right=0.99, top=0.99 if not title else 0.93, bottom=0.75 / (h / 100 + 0.75)
    )
    return fig


def save_top_view(path: str | Path, rgb: np.ndarray, title: str = "") -> Path:
    """A top view with its legend as PNG, atomically."""
    import matplotlib.pyplot as plt

    fig = top_view_figure(rgb, title)
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)
    return Path(path)


def success_bars(
    groups: Sequence[tuple[str, float, float]], path: str | Path, title: str = ""
) -> Path:
    """Grouped bars of pass and shoot success rates, one group per label."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [g[0] for g in groups]
    x = np.arange(len(groups))
    fig, ax = plt.subplots(figsize=(1.8 + 1.6 * len(groups), 3.2), dpi=100)
    ax.bar(x - 0.18, [g[1] for g in groups], 0.36, label="pass", color="#00b4b4")
    ax.bar(x + 0.18, [g[2] for g in groups], 0.36, label="shoot", color="#c000c0")
    ax.set_xticks(x, labels)
    ax.set_ylim(0, 1.15)  # room for the legend above a rate of 1
    ax.set_yticks(np.linspace(0, 1, 6))
    ax.set_ylabel("success rate")
    ax.legend(loc="upper center", ncol=2, frameon=False)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return Path(path)
