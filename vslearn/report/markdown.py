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
