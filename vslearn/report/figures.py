"""PNG figures: camera strips (like the paper's Fig. 7), top views, success bars."""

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
    ax.set_ylim(0, 1)
    ax.set_ylabel("success rate")
    ax.legend(loc="upper left", frameon=False)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return Path(path)
