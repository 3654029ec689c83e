"""The pipeline's one report: report.md and report.html in the pipeline's folder, built from
the stages' own reports (the transfer's Tables 1 and 2 first, then the simulation
evaluation, the learning curves and the command lines that made them). Images stay in the
stage folders and are linked relative to the report, so both files open in place."""

from __future__ import annotations

import re
from pathlib import Path

from vslearn.logs.artifacts import write_bytes_atomic
from vslearn.report.markdown import md_table

_LINK = re.compile(r"(!?\[[^\]]*\]\()(?!https?:|/|#)([^)\s]+)\)")
_HEADING = re.compile(r"^(#+) ", re.MULTILINE)

HTML_STYLE = """
body { font-family: system-ui, sans-serif; max-width: 70em; margin: 2em auto; padding: 0 1em;
       line-height: 1.4; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1em; }
th, td { border: 1px solid #ccc; padding: 0.2em 0.6em; text-align: right; }
th { background: #f3f3f3; }
img { max-width: 100%; }
code { background: #f3f3f3; padding: 0 0.2em; }
pre code { display: block; padding: 0.5em; overflow-x: auto; }
"""


def embed(markdown: str, folder: str) -> str:
    """A stage report's text inside the pipeline's: links made relative to the pipeline's
    folder, headings one level down, its own title dropped."""
    lines = markdown.splitlines()
    if lines and lines[0].startswith("# "):
        lines = lines[1:]
    text = "\n".join(lines).strip()
    text = _LINK.sub(lambda m: f"{m.group(1)}{folder}/{m.group(2)})", text)
    return _HEADING.sub(lambda m: "#" + m.group(1) + " ", text)


def _stage_report(out: Path, folder: str) -> str | None:
    path = out / folder / "report.md"
    return embed(path.read_text(), folder) if path.is_file() else None


def to_html(markdown: str, title: str) -> str:
    """The report as one self-contained HTML page (images linked, not embedded)."""
    from markdown_it import MarkdownIt

    body = MarkdownIt("commonmark", {"html": False}).enable("table").render(markdown)
    return (
        "<!DOCTYPE html>\n<html><head><meta charset='utf-8'>"
        f"<title>{title}</title><style>{HTML_STYLE}</style></head>\n<body>\n{body}</body></html>\n"
    )


def write_pipeline_report(out: Path, budget: str, steps: list, state: dict) -> Path:
    """report.md and report.html in ``out``; returns the Markdown's path."""
    title = f"vslearn pipeline: the paper's experiment (budget {budget})"
    lines = [f"# {title}", ""]
    transfer = _stage_report(out, "transfer")
    if transfer:
        lines += [
            "Tables 1 and 2 come from the transfer into the target world "
            "([transfer/report.md](transfer/report.md)); the simulation's evaluation follows "
            "([evaluate/report.md](evaluate/report.md)).",
            "",
            transfer,
            "",
        ]
    evaluation = _stage_report(out, "evaluate")
    if evaluation:
        lines += ["## In simulation: the learned policies' trials", "", evaluation, ""]
    lines += [
        "## How this was made",
        "",
        "Each step is a `vslearn` command; run by hand they give the same files. "
        "Their printed output is in `steps/`; `pipeline.json` records what a rerun may keep.",
        "",
        md_table(
            [
                {
                    "step": s.name,
                    "seconds": state.get(s.name, {}).get("seconds", ""),
                    "command": f"`{s.command}`",
                }
                for s in steps
            ]
        ),
        "",
    ]
    text = "\n".join(lines)
    write_bytes_atomic(out / "report.html", to_html(text, title).encode())
    return write_bytes_atomic(out / "report.md", text.encode())
