"""Markdown tables from dict rows (the reports of evaluate and transfer)."""

from __future__ import annotations

from collections.abc import Sequence


def _cell(value) -> str:
    if isinstance(value, float):
        return f"{value:.3g}" if abs(value) < 100 else f"{value:.0f}"
    if value is None:
        return ""
    return str(value).replace("|", "\\|")


def md_table(rows: Sequence[dict], columns: Sequence[str] | None = None) -> str:
    """A GitHub-flavoured Markdown table; columns default to the first row's keys."""
    if not rows:
        return "(no rows)\n"
    columns = list(columns or rows[0].keys())
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(_cell(r.get(c)) for c in columns) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def rate(count: int, total: int) -> str:
    """'22/50 (0.44)'"""
    return f"{count}/{total} ({count / total:.2f})" if total else "0/0"


#: the note under every Table 1 (identify's, transfer's): what the units of log|R| and AIC are
TABLE1_UNITS = (
    "Units: log|R| is the log-determinant of the one-step prediction error covariance R in "
    "the outputs' own units (image pixels here, squared pixels for areas), summed over the q "
    "outputs of the target (4 for the ball, 5 for a robot, 11 for the goal): scaling the "
    "outputs by s shifts it by 2·q·log(s), so values in the tens here and near 0 in the paper "
    "say nothing about which model predicts better. AIC = N_w log|R| + 2λ(n) grows with the "
    "number of windows N_w (`windows`), so it only ranks the (l, n) tried on one data set. "
    "Compare differences within a column for one observer and target (sim against real: "
    "same outputs, same units), not the absolute values against the paper's, whose units "
    "and N_w are not given."
)
