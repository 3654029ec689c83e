"""Every ``--option`` that vslearn's messages name is an option of a vslearn command, and one
named after a command (``vslearn extract --skip-bad``) is an option of that command.

The messages are read from the source: every string literal of vslearn/ (an f-string or a
``"..." + ...`` sum read as one text, its values as ``{}``), so the raise and log lines and
the help texts alike. The commands' options come from the typer app itself."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

import vslearn

OPTION = re.compile(r"(?<![\w-])--[a-z][a-z0-9-]*")
SOURCE = Path(vslearn.__file__).resolve().parent


def commands() -> dict[str, set[str]]:
    """{command: its options}; "" holds the group's own (--help, --version)."""
    import typer

    from vslearn.cli import app

    group = typer.main.get_command(app)
    out = {"": {o for p in group.params for o in (*p.opts, *p.secondary_opts)} | {"--help"}}
    for name, cmd in group.commands.items():
        out[name] = {o for p in cmd.params for o in (*p.opts, *p.secondary_opts)} | {"--help"}
    return out


def _render(node: ast.AST) -> str | None:
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return node.value
    if isinstance(node, ast.JoinedStr):
        return "".join(_render(v) if isinstance(v, ast.Constant) else "{}" for v in node.values)
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add):
        left, right = _render(node.left), _render(node.right)
        if left is None and right is None:
            return None
        return (left if left is not None else "{}") + (right if right is not None else "{}")
    return None


def texts() -> list[tuple[str, str, bool]]:
    """(where, text, in a message: a raise or a log/echo call) of every string in vslearn/."""
    out = []
    for path in sorted(SOURCE.rglob("*.py")):
        tree = ast.parse(path.read_text())
        in_message: set[int] = set()
        for node in ast.walk(tree):
            calls = []
            if isinstance(node, ast.Raise) and node.exc is not None:
                calls.append(node.exc)
            if isinstance(node, ast.Call):
                name = getattr(node.func, "id", getattr(node.func, "attr", ""))
                if name in ("log", "echo", "warn", "warning"):
                    calls.append(node)
            for call in calls:
                in_message |= {id(n) for n in ast.walk(call)}
        for node in ast.walk(tree):
            text = _render(node)
            if text and OPTION.search(text):
                where = f"{path.relative_to(SOURCE.parent)}:{node.lineno}"
                out.append((where, text, id(node) in in_message))
    return out


def problems(text: str, known: dict[str, set[str]], command: str | None = None) -> list[str]:
    """The options of ``text`` that no command has, or that the command named before them
    (`vslearn CMD ... --opt`, up to the closing backtick or the end of the clause) lacks;
    with ``command``, the options outside such a span must be that command's."""
    every = set().union(*known.values())
    bad = []
    spans = []
    for m in re.finditer(r"vslearn ([a-z]+)\b", text):
        name = m.group(1)
        if name not in known or name == "":
            continue
        end = re.search(r"[`;)]|$", text[m.end() :])
        spans.append((m.start(), m.end() + end.start(), name))
    for m in OPTION.finditer(text):
        option = m.group(0)
        owner = next((n for a, b, n in spans if a <= m.start() < b), None)
        if option not in every:
            bad.append(f"{option} (no command has it)")
        elif owner is not None and option not in known[owner]:
            bad.append(f"{option} (not an option of vslearn {owner})")
        elif owner is None and command is not None and option not in known[command] | known[""]:
            bad.append(f"{option} (not an option of vslearn {command})")
    return bad


def test_every_option_a_message_names_exists_on_the_command_it_names():
    known = commands()
    found = texts()
    messages = [t for _, t, m in found if m]
    # the collector sees the raise and log lines (a few that are known to be there)
    assert any(t.startswith("--camera-topic {}: expected TOPIC=OBSERVER") for t in messages)
    assert any(t.startswith("--targets: expected OBSERVER:T1,T2") for t in messages)
    assert any("`vslearn extract --skip-bad` processes the rest" in t for _, t, _ in found)
    assert len(messages) > 40, len(messages)
    wrong = {where: problems(text, known) for where, text, _ in found}
    wrong = {where: p for where, p in wrong.items() if p}
    assert not wrong, wrong


def test_a_commands_own_messages_name_its_own_options():
    """The messages of vslearn/stages/CMD.py and vslearn/cli/CMD.py (and identify's
    settings, vslearn/sysid/config.py) reach the user of `vslearn CMD`: an option they name
    outside a `vslearn OTHER ...` span is an option of CMD."""
    known = commands()
    own = {"vslearn/sysid/config.py": "identify", "vslearn/rl/config.py": "train"}
    wrong = {}
    for where, text, in_message in texts():
        path = where.split(":")[0]
        parts = path.split("/")
        command = own.get(path)
        if command is None and len(parts) == 3 and parts[1] in ("stages", "cli"):
            command = parts[2].removesuffix(".py")
        if in_message and command in known:
            bad = problems(text, known, command)
            if bad:
                wrong[where] = bad
    assert not wrong, wrong


@pytest.mark.parametrize(
    "text, bad",
    [
        ("use --skip-bad", []),
        ("use --no-such-flag", ["--no-such-flag (no command has it)"]),
        ("run `vslearn train --skip-bad` first", ["--skip-bad (not an option of vslearn train)"]),
        ("run `vslearn extract --skip-bad` first", []),
        ("(choose with --episodes)", []),
    ],
)
def test_the_check_itself(text, bad):
    assert problems(text, commands()) == bad


def test_an_extract_option_identify_lacks_is_named_with_the_extract_command(cli, tmp_path):
    """identify runs the extraction of logs itself: an extract problem whose cure is an option
    identify does not have says to run `vslearn extract` with it."""
    from tests.helpers.foreign_bags import write_foreign_bag

    folder = tmp_path / "bags"
    folder.mkdir()
    write_foreign_bag(folder / "a.bag", "ros1", seconds=2.0)
    code, _, err = cli(
        "identify",
        folder,
        "--camera-topic",
        "/my/cam=robot",
        "--command-topic",
        "/my/reward",  # Float32: not a command type vslearn knows
        "--out",
        tmp_path / "m",
    )
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "name its numeric fields with `vslearn extract --command-fields`" in err
    assert problems(err, commands(), "identify") == []
