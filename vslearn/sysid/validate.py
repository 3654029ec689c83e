"""Validation figures: fit (%) and NRMSE per output, one-step and free run; PNG plots."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def nrmse(y: np.ndarray, y_hat: np.ndarray) -> np.ndarray:
    """Per output: RMS error / standard deviation of y, over rows where both are finite."""
    y = np.atleast_2d(np.asarray(y, dtype=float).T).T
    y_hat = np.atleast_2d(np.asarray(y_hat, dtype=float).T).T
    out = np.full(y.shape[1], np.nan)
    for j in range(y.shape[1]):
        ok = np.isfinite(y[:, j]) & np.isfinite(y_hat[:, j])
        if ok.sum() < 2:
            continue
        err = np.sqrt(np.mean((y[ok, j] - y_hat[ok, j]) ** 2))
        sd = np.std(y[ok, j])
        out[j] = err / sd if sd > 0 else np.inf
    return out


def fit_percent(y: np.ndarray, y_hat: np.ndarray) -> np.ndarray:
    """The usual 'fit' of system identification: 100 (1 - ||y - y_hat|| / ||y - mean y||)."""
    return 100.0 * (1.0 - nrmse(y, y_hat))


def validate(model, u, y, episodes=None) -> dict:
    """One-step and free-run fit/NRMSE per output on held-out data.

    Returns (report dict, one-step predictions, free-run outputs); the arrays feed the plots.
    """
    one = model.predict(u, y, episodes)
    free = model.simulate(u, y, episodes)
    return (
        {
            "outputs": list(model.outputs_),
            "one_step_fit": fit_percent(y, one).tolist(),
            "one_step_nrmse": nrmse(y, one).tolist(),
            "free_run_fit": fit_percent(y, free).tolist(),
            "free_run_nrmse": nrmse(y, free).tolist(),
            "n_rows": int(np.asarray(y).shape[0]),
            "n_predicted": int(np.isfinite(one).all(axis=1).sum()),
        },
        one,
        free,
    )


def plot_predictions(
    path: str | Path,
    y: np.ndarray,
    one: np.ndarray,
    free: np.ndarray,
    names: list[str],
    title: str,
    max_points: int = 2000,
) -> Path:
    """Measured vs one-step vs free-run, one panel per output (first max_points rows)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vslearn.logs.artifacts import atomic_path

    y = np.atleast_2d(np.asarray(y, dtype=float).T).T
    rows = slice(0, min(max_points, y.shape[0]))
    q = y.shape[1]
    fig, axes = plt.subplots(q, 1, figsize=(9, 1.8 * q + 0.8), sharex=True, squeeze=False)
    t = np.arange(y.shape[0])[rows]
    for j, ax in enumerate(axes[:, 0]):
        ax.plot(t, y[rows, j], color="black", lw=1.0, label="measured")
        ax.plot(t, one[rows, j], color="tab:blue", lw=0.8, label="one step")
        ax.plot(t, free[rows, j], color="tab:orange", lw=0.8, label="free run")
        ax.set_ylabel(names[j], fontsize=8)
    axes[0, 0].legend(fontsize=7, loc="upper right")
    axes[0, 0].set_title(title, fontsize=9)
    axes[-1, 0].set_xlabel("sample")
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=90)
    plt.close(fig)
    return path


def plot_search(path: str | Path, search: list[dict], title: str, criterion: str = "aic") -> Path:
    """The criterion against n, one line per l."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vslearn.logs.artifacts import atomic_path

    fig, ax = plt.subplots(figsize=(6, 4))
    for l in sorted({r["l"] for r in search}):  # noqa: E741
        rows = [r for r in search if r["l"] == l]
        ax.plot(
            [r["n"] for r in rows], [r[criterion] for r in rows], marker="o", ms=3, label=f"l={l}"
        )
    ax.set_xlabel("n")
    ax.set_ylabel(criterion.upper() + "(n)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=90)
    plt.close(fig)
    return path
