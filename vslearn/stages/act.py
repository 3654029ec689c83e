"""``vslearn act --policy DIR TABLE``: a learned policy's action on every frame of a feature
table, beside the command that was logged there.

The frames are the rows of the policy's observer (its role); their states are computed as
``train --env log`` computes them (every row at once, from the logged commands and
features), and the policy's greedy action of each row is the one its controller would take
there (exact ties broken with the policy's seeded generator, as :class:`Policy` does). The
logged command of a row maps to its nearest action (the soccer robots: their own mapping of
(u_v, u_phi)), and the two are compared: the agreement rate is the share of the rows with a
logged command on which they are the same action (chance: 1 / the number of actions).

Writes a per-frame Parquet and a PNG of the chosen and the logged action over time. For a
robot's control loop, the same policy one frame at a time is
``Policy.load(dir).command(features_row)`` (:mod:`vslearn.rl.policy`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vslearn.errors import BadInput
from vslearn.logs.artifacts import atomic_path
from vslearn.logs.outputs import locks_output
from vslearn.logs.tables import write_table_atomic

#: the per-frame table's columns before the command columns
ACT_COLUMNS = (
    "log",
    "episode",
    "step",
    "t",
    "observer",
    "action",
    "action_name",
    "logged_action",
    "logged_action_name",
    "agree",
    "known",
)


def default_out(table: Path) -> Path:
    """``<table stem>.act.parquet`` beside the table."""
    return table.with_name(f"{table.stem}.act.parquet")


@locks_output("act", lambda a: default_out(Path(a["table"])) if a["out"] is None else a["out"])
def act(policy_dir, table, out=None, plot=None) -> dict:
    """Run the policy in folder ``policy_dir`` on every frame of the feature table ``table``;
    write the per-frame Parquet ``out`` (default :func:`default_out`) and the plot ``plot``
    (default: ``out`` with .png). Returns the summary (agreement, counts, files)."""
    import pyarrow as pa
    import pyarrow.compute as pc

    from vslearn.logs.tables import read_feature_table
    from vslearn.rl.envs import logged_transitions
    from vslearn.rl.policy import greedy_batch, load_tabular_policy

    table = Path(table)
    if not table.is_file() or table.suffix.lower() != ".parquet":
        raise BadInput(
            table,
            "not a feature table (.parquet): run `vslearn extract LOG --out TABLE.parquet "
            "--camera-topic TOPIC=OBSERVER --command-topic TOPIC` first (the topic options "
            "for your own robot's logs)",
        )
    policy = load_tabular_policy(policy_dir, "act (its replay of logged rows)")
    out = default_out(table) if out is None else Path(out)
    plot = out.with_suffix(".png") if plot is None else Path(plot)
    data = logged_transitions(
        table, policy.role, policy.models, actions=policy.actions, carry=policy.carry
    )
    rng = np.random.default_rng(int(policy.meta.get("seed", 0) or 0))
    chosen, _, known = greedy_batch(policy.controller, data.states, rng)
    logged = data.actions
    has_logged = logged >= 0
    agree = has_logged & (chosen == logged)
    names = np.asarray(policy.actions.names, dtype=object)

    rows = read_feature_table(table)
    rows = rows.filter(pc.equal(rows.column("observer"), policy.role))
    rows = rows.take(pa.array(data.extra["rows"]))
    columns = policy.actions.columns
    cols = {
        "log": rows.column("log"),
        "episode": rows.column("episode"),
        "step": rows.column("step"),
        "t": rows.column("t"),
        "observer": rows.column("observer"),
        "action": pa.array(chosen, pa.int64()),
        "action_name": pa.array(names[chosen].tolist(), pa.string()),
        "logged_action": pa.array(logged, pa.int64()),
        "logged_action_name": pa.array([names[a] if a >= 0 else None for a in logged], pa.string()),
        "agree": pa.array(agree.tolist(), mask=~has_logged),
        "known": pa.array(known.tolist()),
    }
    command = policy.actions.vectors[chosen]
    for j, c in enumerate(columns):
        cols[f"action_{c}"] = pa.array(command[:, j])
        cols[f"logged_{c}"] = pa.array(data.U[:, j])
    write_table_atomic(pa.table(cols), out)
    n_logged = int(has_logged.sum())
    k = len(policy.actions)
    summary = {
        "policy": str(policy_dir),
        "table": str(table),
        "observer": policy.role,
        "frames": int(data.n),
        "frames_with_logged_command": n_logged,
        "agreement": float(agree.sum() / n_logged) if n_logged else None,
        "chance": 1.0 / k,
        "actions": list(policy.actions.names),
        "action_counts": np.bincount(chosen, minlength=k).tolist(),
        "logged_action_counts": np.bincount(logged[has_logged], minlength=k).tolist(),
        "known_fraction": float(known.mean()) if len(known) else 0.0,
        "out": str(out),
        "plot": str(plot),
    }
    _plot(plot, chosen, logged, data.episode, policy.actions, summary)
    return summary


def _plot(path: Path, chosen, logged, episode, actions, summary: dict) -> None:
    """The chosen and the logged action per frame (frames in table order; a gap line
    between episodes), disagreements marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    frame = np.arange(len(chosen))
    fig, ax = plt.subplots(figsize=(9, 3.2))
    has = logged >= 0
    ax.step(frame, chosen, where="post", color="tab:blue", label="policy", lw=1.2)
    ax.plot(frame[has], logged[has], ".", color="tab:orange", ms=3, label="logged (nearest)")
    off = has & (chosen != logged)
    ax.plot(frame[off], chosen[off], "x", color="tab:red", ms=3, label="disagree")
    for b in np.flatnonzero(np.diff(episode) != 0):
        ax.axvline(b + 0.5, color="0.7", lw=0.8)
    ax.set_yticks(range(len(actions)))
    ax.set_yticklabels(actions.names, fontsize=7)
    ax.set_xlabel("frame")
    rate = summary["agreement"]
    ax.set_title(
        f"{summary['observer']}: policy vs logged action, agreement "
        + ("n/a" if rate is None else f"{rate:.2f}")
        + f" (chance {summary['chance']:.2f})",
        fontsize=9,
    )
    ax.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=90)
    plt.close(fig)
