"""The transfer's tables and report: Table 1 (models, sim and target world, beside the
paper's), Table 2 (success before and after re-learning, beside the paper's) and the model
swap of section 6.2, as Parquet and Markdown."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa

from vslearn.logs.artifacts import write_bytes_atomic
from vslearn.logs.tables import write_table_atomic
from vslearn.report.markdown import TABLE1_UNITS, md_table, rate

#: the paper's Table 1 and Table 2, for the report
PAPER_TABLE1 = [
    ("sim", "shooter", "ball", 2, 4, 0.23, 138),
    ("sim", "shooter", "goal", 1, 2, -0.01, 121),
    ("sim", "shooter", "passer", 3, 6, 1.22, 210),
    ("sim", "passer", "ball", 2, 4, 0.78, 142),
    ("sim", "passer", "shooter", 3, 5, 0.85, 198),
    ("real", "shooter", "ball", 4, 4, 1.88, 284),
    ("real", "shooter", "goal", 1, 3, -1.73, -817),
    ("real", "shooter", "passer", 5, 4, 3.43, 329),
    ("real", "passer", "ball", 4, 4, 1.36, 173),
    ("real", "passer", "shooter", 5, 4, 2.17, 284),
]
PAPER_TABLE2 = {"shoot": ((57, 100), (32, 50)), "pass": ((30, 100), (22, 50))}
SWAPS = (  # (observer whose data is predicted, target columns, own model, swapped model)
    ("shooter", "ball", "shooter_ball.json", "passer_ball.json"),
    ("passer", "ball", "passer_ball.json", "shooter_ball.json"),
    ("shooter", "passer", "shooter_passer.json", "passer_shooter.json"),
    ("passer", "shooter", "passer_shooter.json", "shooter_passer.json"),
)


#: each robot's own task: (task, scenario, role, success key); the other robot stands still
OWN_TASKS = (
    ("shoot", "shoot", "shooter", "shoot_success"),
    ("pass", "pass", "passer", "pass_success"),
)


def after_label(summary: dict) -> str:
    """Which policies played the "after" trials."""
    kept = summary.get("selection", {}).get("kept")
    if not kept or all(v == "relearned" for v in kept.values()):
        return "the re-learned policies"
    return ", ".join(f"the {v} {role}" for role, v in kept.items()) + " (chosen, see selection)"


def table1(sim_models: list[dict], real_models: list[dict]) -> list[dict]:
    """Estimated l, n, log|R|, AIC (and the windows N_w) per observer and target, sim and real
    (from the model files' contents)."""
    rows = []
    for world, docs in (("sim", sim_models), ("real", real_models)):
        for data in docs:
            rows.append(
                {
                    "world": world,
                    "observer": data["observer"],
                    "target": data["target"],
                    "l": int(data["l"]),
                    "n": int(data["n"]),
                    "log_det_R": float(data["log_det_R"]),
                    "aic": float(data["aic"]),
                    "windows": int(data["n_windows"]) if "n_windows" in data else None,
                }
            )
    return rows


def model_swap(models: Path, features: Path) -> list[dict]:
    """Section 6.2: one-step errors of each observer's own model and of the other robot's."""
    from vslearn.logs.tables import read_feature_table
    from vslearn.sysid.model_file import load_model
    from vslearn.sysid.series import feature_series
    from vslearn.sysid.validate import validate

    targets: dict[str, list[str]] = {}
    for observer, target, own, other in SWAPS:
        if (models / own).is_file() and (models / other).is_file():
            targets.setdefault(observer, []).append(target)
    if not targets:
        return []
    loaded = [(features, read_feature_table(features))]
    series = {
        (s.observer, s.target): s for s in feature_series(loaded, targets, screen_columns=False)
    }
    rows = []
    for observer, target, own, other in SWAPS:
        s = series.get((observer, target))
        if s is None or not (models / own).is_file() or not (models / other).is_file():
            continue
        row = {"observer": observer, "target": target}
        for label, file in (("own", own), ("swapped", other)):
            model = load_model(models / file)
            try:
                cols_u = [s.inputs.index(c) for c in model.inputs_]
                cols_y = [s.outputs.index(c) for c in model.outputs_]
            except ValueError:
                continue
            report, _, _ = validate(model, s.u[:, cols_u], s.y[:, cols_y], s.episodes)
            row[f"{label}_model"] = file
            row[f"{label}_nrmse"] = float(np.nanmean(report["one_step_nrmse"]))
            row[f"{label}_fit"] = float(np.nanmean(report["one_step_fit"]))
        if "own_nrmse" in row and "swapped_nrmse" in row:
            row["ratio"] = row["swapped_nrmse"] / max(row["own_nrmse"], 1e-12)
            rows.append(row)
    return rows


def table2(summary: dict) -> list[dict]:
    """Rows per task and measure: ``play`` (the paper's schedule: the data-collection trials
    before, the greedy trials after, in the collection scenario) and, when played, ``own
    task`` (each robot alone in its task's scenario, simulation policy against deployed)."""
    rows = []
    b, a = summary["before"], summary["after"]
    scenario = summary["config"]["scenario"]
    for task, _, _, key in OWN_TASKS:
        (pb, pbn), (pa_, pan) = PAPER_TABLE2[task]
        paper = {
            "paper_before": pb,
            "paper_before_trials": pbn,
            "paper_after": pa_,
            "paper_after_trials": pan,
        }
        rows.append(
            {
                "task": task,
                "measure": "play",
                "scenario": scenario,
                "before": int(b[key]),
                "before_trials": int(b["trials"]),
                "after": int(a[key]),
                "after_trials": int(a["trials"]),
                **paper,
            }
        )
        own = summary.get("tasks", {}).get(task)
        if own:
            rows.append(
                {
                    "task": task,
                    "measure": "own task",
                    "scenario": own["scenario"],
                    "before": own["before"],
                    "before_trials": own["trials"],
                    "after": own["after"],
                    "after_trials": own["trials"],
                    **paper,
                }
            )
    return rows


#: the evaluation folders transfer writes (relative to its --out), with what they hold
EVALUATIONS = (
    ("evaluate", "Table 2's after: the deployed policies, greedy"),
    ("select/shoot/simulation", "the guard (--select-trials): the simulation shooter alone"),
    ("select/shoot/relearned", "the guard (--select-trials): the re-learned shooter alone"),
    ("select/pass/simulation", "the guard (--select-trials): the simulation passer alone"),
    ("select/pass/relearned", "the guard (--select-trials): the re-learned passer alone"),
    ("tasks/shoot/before", "the shooter alone in shoot, simulation policy"),
    ("tasks/shoot/after", "the shooter alone in shoot, deployed policy"),
    ("tasks/pass/before", "the passer alone in pass, simulation policy"),
    ("tasks/pass/after", "the passer alone in pass, deployed policy"),
)


def evaluation_lines(out: Path) -> list[str]:
    """Links to the evaluation folders of ``out`` that exist, and the pictures (top view,
    camera strips) of the filmed trials of the "after" evaluation."""
    found = [(f, what) for f, what in EVALUATIONS if (out / f / "report.md").is_file()]
    if not found:
        return []
    lines = ["## Evaluations", ""]
    lines += [
        f"- [`{f}/`]({f}/report.md): {what} (`{f}/summary.json`, `{f}/results.parquet`)"
        for f, what in found
    ]
    lines.append("")
    img = out / "evaluate" / "img"
    for top in sorted(img.glob("trial*_top.png"), key=lambda p: int(p.stem[5:-4] or 0)):
        t = top.stem[5:-4]
        lines += [
            f"### Trial {t} of the evaluation ([report](evaluate/report.md))",
            "",
            f"![top view of trial {t}](evaluate/img/{top.name})",
            "",
        ]
        for role in ("passer", "shooter"):
            strip = img / f"trial{t}_{role}.png"
            if strip.is_file():
                lines += [
                    f"{role} camera:",
                    "",
                    f"![{role} camera, trial {t}](evaluate/img/{strip.name})",
                    "",
                ]
    return lines


def selection_lines(summary: dict) -> list[str]:
    """The guard (--select-trials): per robot both policies' successes alone at its task on
    the same trials, the discordant counts b and c, the one-sided exact McNemar p-value,
    alpha and the decision."""
    sel = summary.get("selection") or {}
    robots = sel.get("robots")
    if not robots:
        return []
    n, alpha = sel["trials"], sel["alpha"]
    rows = [
        {
            "robot": role,
            "task": r["task"],
            "simulation policy": rate(r["simulation"], n),
            "re-learned policy": rate(r["relearned"], n),
            "b (only re-learned)": r["b"],
            "c (only simulation)": r["c"],
            "p": f"{r['p_value']:.3g}",
            "alpha": alpha,
            "deployed": r["decision"],
            f"power at +{r['power']['gain']:.2f}": "-"
            if r["power"]["power"] is None
            else f"{r['power']['power']:.2f} ({r['power']['trials_needed']} trials for 0.8)",
        }
        for role, r in robots.items()
    ]
    return [
        "## The guard: simulation or re-learned policy",
        "",
        f"Each robot played {n} greedy trials of its own task alone (the other standing) with "
        "its simulation and its re-learned policy, on the same starts; it keeps the re-learned "
        f"one only if p = P(Binomial(b + c, 1/2) >= b) < {alpha} (one-sided exact McNemar "
        "test). "
        "The power assumes the two outcomes of a trial independent.",
        "",
        md_table(rows),
        "",
    ]


def write_tables(out: Path, rows1: list[dict], summary: dict, swap: list[dict]) -> None:
    """table1/table2 (.parquet, .md), model_swap.parquet and report.md."""
    rows2 = table2(summary) if summary.get("before") and summary.get("after") else []
    if rows1:
        write_table_atomic(pa.Table.from_pylist(rows1), out / "table1.parquet")
    if rows2:
        write_table_atomic(pa.Table.from_pylist(rows2), out / "table2.parquet")
    if swap:
        write_table_atomic(pa.Table.from_pylist(swap), out / "model_swap.parquet")
    paper = {(w, o, t): rest for w, o, t, *rest in PAPER_TABLE1}
    t1 = []
    for r in rows1:
        p = paper.get((r["world"], r["observer"], r["target"]))
        t1.append(
            {
                **r,
                "paper l": p[0] if p else "",
                "paper n": p[1] if p else "",
                "paper log|R|": p[2] if p else "",
                "paper AIC": p[3] if p else "",
            }
        )
    text = [
        "# Transfer from simulation",
        "",
        "## Table 1: estimated dimensions",
        "",
        md_table(t1),
        TABLE1_UNITS,
        "",
    ]
    write_bytes_atomic(out / "table1.md", (md_table(t1) + "\n" + TABLE1_UNITS + "\n").encode())
    if rows2:
        t2 = [
            {
                "task": r["task"],
                "measured in": r["scenario"] + (" (alone)" if r["measure"] == "own task" else ""),
                "before learning": rate(r["before"], r["before_trials"]),
                "after learning": rate(r["after"], r["after_trials"]),
                "paper before": rate(r["paper_before"], r["paper_before_trials"]),
                "paper after": rate(r["paper_after"], r["paper_after_trials"]),
            }
            for r in rows2
        ]
        write_bytes_atomic(out / "table2.md", md_table(t2).encode())
        text += [
            "## Table 2: success in the target world",
            "",
            f"Before: the {summary['before']['trials']} data-collection trials "
            f"({1 - summary['before']['epsilon']:.0%} greedy, {summary['before']['epsilon']:.0%} random); "
            f"after: {summary['after']['trials']} greedy trials of "
            + after_label(summary)
            + "."
            + (
                " Rows measured alone: each robot in its own task's scenario with the other "
                "standing still, greedy, before with its simulation policy, after with the "
                "deployed one (not in the paper)."
                if summary.get("tasks")
                else ""
            ),
            "",
            md_table(t2),
            "",
        ]
    else:
        text += ["Table 2 needs a world to play in; the target was a folder of logs.", ""]
    text += evaluation_lines(out)
    text += selection_lines(summary)
    if summary.get("relearn"):
        text += ["## Re-learning", ""]
        for role, plan in summary["relearn"].items():
            orders = ", ".join(
                f"{k} n {o['sim_n']} -> {o['real_n']}" for k, o in plan["orders"].items()
            )
            how = (
                f"order grew for {', '.join(plan['grew'])}: the new models in the simulation "
                "state's basis, the simulation policy (bins, Q) went on learning on them"
                if plan["mode"] == "rebase"
                else "no order grew: the simulation policy (models, bins, Q) went on learning"
            )
            text.append(f"- {role}: {how} ({orders})")
        text.append("")
    if swap:
        text += [
            "## Model swap (section 6.2)",
            "",
            "One-step NRMSE (mean over outputs) of each robot's own model and of the other robot's "
            "model for the same target, on the target-world data:",
            "",
            md_table(
                [
                    {k: r[k] for k in ("observer", "target", "own_nrmse", "swapped_nrmse", "ratio")}
                    for r in swap
                ]
            ),
            "",
        ]
    write_bytes_atomic(out / "report.md", "\n".join(text).encode())
