"""The docs' tables of options state the code's defaults (read from the configs)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from vslearn.config import settings_table
from vslearn.rl.config import TrainConfig
from vslearn.stages.collect import CollectConfig
from vslearn.stages.evaluate import EvaluateConfig
from vslearn.stages.extract import ExtractConfig
from vslearn.stages.pipeline import PipelineConfig
from vslearn.stages.transfer import TransferConfig
from vslearn.sysid.config import IdentifyConfig

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def option_tables(text: str) -> list[dict[str, str]]:
    """Every ``| option | default | ... |`` table of a page, as flag -> default cell."""
    tables, current = [], None
    for line in text.splitlines():
        cells = (
            [c.strip() for c in line.strip().strip("|").split("|")] if line.startswith("|") else []
        )
        if cells[:2] == ["option", "default"]:
            current = {}
            tables.append(current)
        elif current is not None and cells and not set(cells[0]) <= set("-: "):
            current[cells[0].strip("`").split("/")[0]] = cells[1].strip("`")
        elif not cells:
            current = None
    return tables


def same_default(doc: str, code: str) -> bool:
    try:
        return float(doc) == float(code)
    except ValueError:
        return doc == code


@pytest.mark.parametrize(
    "page, config",
    [
        ("learning.md", TrainConfig),
        ("identify.md", IdentifyConfig),
        ("evaluate.md", TransferConfig),
        ("evaluate.md", EvaluateConfig),
        ("world.md", CollectConfig),
        ("extract.md", ExtractConfig),
        ("pipeline.md", PipelineConfig),
    ],
)
def test_the_docs_table_of_options_gives_every_setting_with_its_default(page, config):
    rows = settings_table(config)
    tables = option_tables((DOCS / page).read_text())
    table = next((t for t in tables if all(r["flag"] in t for r in rows)), None)
    missing = [r["flag"] for r in rows if not any(r["flag"] in t for t in tables)]
    assert table is not None, (
        f"docs/{page} has no table of every {config.__name__} option: {missing}"
    )
    wrong = {
        r["flag"]: (table[r["flag"]], r["default"])
        for r in rows
        if not same_default(table[r["flag"]], r["default"])
    }
    assert not wrong, f"docs/{page}: (documented, code) defaults differ: {wrong}"


def test_option_tables_are_read_as_written():
    text = "| option | default | meaning |\n|---|---|---|\n| `--a/--no-a` | `2,5` | x |\n\nafter"
    assert option_tables(text) == [{"--a": "2,5"}]
    assert re.fullmatch(r"\d", "3") and same_default("0", "0.0") and not same_default("2", "2,5")


def vslearn_lines(text: str) -> list[list[str]]:
    """The ``vslearn ...`` command lines of a shell script or a Markdown page (continuations
    joined, shell variables and comments replaced), as argv lists without ``vslearn``."""
    import shlex

    text = text.replace("\\\n", " ")
    lines = []
    for line in text.splitlines():
        line = line.strip().lstrip("$ ").split(" # ")[0]
        if not line.startswith("vslearn ") or "..." in line:
            continue
        line = re.sub(r"\$\{\w+:-([^}]*)\}", r"\1", line)  # ${VAR:-default}: the default
        line = re.sub(r"\$\{?(\w+)\}?", r"X_\1", line)
        words = shlex.split(line)
        while words:  # a pipe: each side that is a vslearn command is a line of its own
            end = words.index("|") if "|" in words else len(words)
            if words[0] == "vslearn":
                lines.append(words[1:end])
            words = words[end + 1 :]
    return lines


def test_shell_examples_and_readme_commands_use_existing_options():
    """Every vslearn line of examples/*.sh and of the README parses with the command's own
    options: a renamed option fails here, not in a user's shell."""
    import typer

    from vslearn.cli import app

    commands = typer.main.get_command(app).commands
    examples = ROOT / "examples"
    sources = sorted(examples.glob("*.sh")) + [examples / "README.md", ROOT / "README.md"]
    checked = 0
    for source in sources:
        for argv in vslearn_lines(source.read_text()):
            if argv[0].startswith("-"):
                continue  # vslearn --version
            assert argv[0] in commands, f"{source.name}: no command {argv[0]!r}"
            try:
                commands[argv[0]].make_context(argv[0], argv[1:])
            except Exception as exc:  # click's usage errors
                raise AssertionError(f"{source.name}: vslearn {' '.join(argv)}: {exc}") from exc
            checked += 1
    assert checked >= 10


def test_the_command_contract_of_formats_md_parses():
    """The invocations of docs/formats.md's "Commands (contract)" work as written: each
    line's options, with a placeholder value, are options of its command."""
    import typer

    from vslearn.cli import app

    commands = typer.main.get_command(app).commands
    text = (DOCS / "formats.md").read_text().split("## Commands (contract)", 1)[1]
    block = text.split("```", 2)[1]
    current = None
    for line in block.splitlines():
        words = line.split()
        if words[:1] == ["vslearn"]:
            current = commands[words[1]]
            assert current is not None, line
        if current is None:
            continue
        options = {o for p in current.params for o in (*p.opts, *p.secondary_opts)}
        for flag in re.findall(r"--[a-z][a-z-]*", line):
            assert flag in options, f"formats.md: {flag} is not an option of {current.name}"
