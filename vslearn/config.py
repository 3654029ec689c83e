"""Settings declared once: a dataclass field carries its default, its help and its flag.

A stage's config is a dataclass that checks itself in ``__post_init__``. Its fields declared
with :func:`setting` become the command's options (:func:`config_options`), TOML files
(``--config FILE``) fill any field by name (:func:`load_config`), and the docs' tables of
defaults are checked against the same fields. So a setting is written in one place.

A setting whose default depends on other inputs (a warm start's own bins, the role's budget)
has ``None`` as its default and says what it means in ``default_text``; the config resolves
it.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import math
import tomllib
import typing
from collections.abc import Callable
from dataclasses import MISSING, dataclass
from pathlib import Path
from typing import Any

from vslearn.errors import BadInput, VslearnError

#: the help panel of the options a user needs to run a command; every other panel's name
#: starts with ADVANCED
RUN_PANEL = "Run"
ADVANCED = "Advanced"


@dataclass(frozen=True)
class Cli:
    """How a setting appears on the command line."""

    flag: str  # "--bins", or "--images/--no-images" for a switch
    help: str
    panel: str = RUN_PANEL
    type: Any = None  # what typer parses when the field's own type is not one it reads
    parse: Callable[[Any], Any] | None = None  # the command line's or TOML's value -> field
    default_text: str | None = None  # the default as the help shows it (None: the field's)
    fallback: Any = None  # what a None default stands for when nothing else fills it


def setting(
    default: Any = MISSING,
    help: str = "",
    *,
    flag: str,
    panel: str = RUN_PANEL,
    type: Any = None,
    parse: Callable[[Any], Any] | None = None,
    default_text: str | None = None,
    fallback: Any = None,
    default_factory: Callable[[], Any] | Any = MISSING,
) -> Any:
    """A dataclass field that is also a command-line option (see :class:`Cli`)."""
    meta = {"cli": Cli(flag, help, panel, type, parse, default_text, fallback)}
    if default_factory is not MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def seed_setting() -> Any:
    """``--seed``, the same on every command."""
    return setting(0, "random seed: same inputs and seed, same outputs", flag="--seed")


def scenario_setting(panel: str = RUN_PANEL) -> Any:
    """``--scenario``: which of the world's scenarios the episodes play."""
    return setting("pass_shoot", "pass, shoot or pass_shoot", flag="--scenario", panel=panel)


def nested(factory: Callable[[], Any]) -> Any:
    """A field holding another config dataclass whose settings are options too."""
    return dataclasses.field(default_factory=factory, metadata={"nested": True})


@dataclass(frozen=True)
class Option:
    """One option of a config: where it sits (``path``), its field and its :class:`Cli`."""

    path: tuple[str, ...]
    field: dataclasses.Field
    cli: Cli
    annotation: Any

    @property
    def name(self) -> str:
        return "__".join(self.path)

    @property
    def default(self) -> Any:
        if self.field.default is not MISSING:
            return self.field.default
        if self.field.default_factory is not MISSING:
            return self.field.default_factory()
        return MISSING

    @property
    def default_text(self) -> str:
        """The default as the help describes it."""
        if self.cli.default_text is not None:
            return self.cli.default_text
        return format_value(self.effective_default)

    @property
    def effective_default(self) -> Any:
        """The value used when the option is not given and nothing else fills it."""
        return self.cli.fallback if self.default is None else self.default


def format_value(value: Any) -> str:
    """A value as a user types it: ``2,5``, ``true``, ``-inf``, ``none``."""
    if value is None:
        return "none"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, list | tuple):
        return ",".join(format_value(v) for v in value) if value else "none"
    if isinstance(value, float) and math.isinf(value):
        return "-inf" if value < 0 else "inf"
    return str(value)


def config_options(cls: type, prefix: tuple[str, ...] = ()) -> list[Option]:
    """Every setting of ``cls`` and of its nested configs, in declaration order."""
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        if f.metadata.get("nested"):
            out.extend(config_options(hints[f.name], (*prefix, f.name)))
        elif "cli" in f.metadata:
            cli: Cli = f.metadata["cli"]
            out.append(Option((*prefix, f.name), f, cli, cli.type or _plain(hints[f.name])))
    return out


def _plain(annotation: Any) -> Any:
    """``int | None`` -> ``int``: every option's command-line default is None (not given)."""
    args = [a for a in typing.get_args(annotation) if a is not type(None)]
    if typing.get_origin(annotation) in (typing.Union, __import__("types").UnionType):
        return args[0] if len(args) == 1 else str
    return annotation


def read_config_file(path: Path, section: str) -> dict:
    """A TOML file's settings for ``section``: its ``[section]`` table, or the whole file if it
    has no such table (so one file can hold every stage's settings, or one stage's)."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise BadInput(path, "config file not found") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise BadInput(path, f"not a readable TOML file ({exc})") from None
    table = data.get(section, data)
    if not isinstance(table, dict):
        raise BadInput(path, f"[{section}] must be a table")
    return table


def load_config(
    cls: type, file: Path | None = None, given: dict[tuple[str, ...], Any] | None = None, **fixed
) -> Any:
    """``cls`` from its defaults, then a TOML ``file``'s values, then ``given`` (the options
    typed on the command line, by path) and ``fixed`` (top-level fields), each over the last."""
    section = getattr(cls, "SECTION", cls.__name__.lower())
    values = read_config_file(file, section) if file is not None else {}
    source = file if file is not None else "command line"
    values = _merge(values, _unflatten(given or {}))
    values.update(fixed)
    return build(cls, values, source)


def _unflatten(given: dict[tuple[str, ...], Any]) -> dict:
    out: dict = {}
    for path, value in given.items():
        node = out
        for part in path[:-1]:
            node = node.setdefault(part, {})
        node[path[-1]] = value
    return out


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def build(cls: type, values: dict, source: Any = "config") -> Any:
    """``cls(**values)`` with nested configs built too, each setting parsed by its ``Cli``;
    an unknown name is bad input naming it."""
    kw = _parsed(cls, values, source)
    try:
        return cls(**kw)
    except TypeError as exc:  # a value of the wrong kind in a TOML file
        raise BadInput(source, str(exc)) from None


def _parsed(cls: type, values: dict, source: Any) -> dict:
    """The keyword arguments of ``cls`` from ``values`` (nested configs built)."""
    hints = typing.get_type_hints(cls)
    by_name = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(values) - set(by_name))
    if unknown:
        raise BadInput(
            source,
            f"unknown setting(s) {', '.join(unknown)} for {cls.__name__} "
            f"(known: {', '.join(sorted(by_name))})",
        )
    kw = {}
    for name, value in values.items():
        f = by_name[name]
        if f.metadata.get("nested"):
            if not isinstance(value, dict):
                raise BadInput(source, f"{name} must be a table of settings")
            base = f.default_factory()  # the parent's own default, with the given values over it
            kw[name] = dataclasses.replace(base, **_parsed(hints[name], value, source))
            continue
        cli = f.metadata.get("cli")
        kw[name] = (
            cli.parse(value) if cli is not None and cli.parse and value is not None else value
        )
    return kw


def metavar(annotation: Any) -> str:
    """What the help shows in place of a type label: the kind of value to type, nothing for a
    switch."""
    if annotation is bool:
        return ""
    if typing.get_origin(annotation) is list:
        return metavar(typing.get_args(annotation)[0]) + "..."
    return {int: "N", float: "X", Path: "PATH"}.get(annotation, "TEXT")


def _help(opt: Option) -> str:
    # rich markup would read "[default: 2]" as a tag: escape the bracket
    note = "required" if opt.cli.default_text == "required" else f"default: {opt.default_text}"
    return f"{opt.cli.help} \\[{note}]"


def with_config(cls: type, *, param: str = "config", first: tuple[str, ...] = ()) -> Callable:
    """Decorate a typer command so that ``cls``'s settings are its options (with their help,
    defaults and panels) plus ``--config FILE``; the command receives the built config as
    ``param``. Options not typed on the command line keep the file's or the default value.
    The help lists the run panel first, its options in the order of the flags in ``first``."""

    options = config_options(cls)

    def decorate(fn: Callable) -> Callable:
        import typer

        sig = inspect.signature(fn)
        own = [p.replace(kind=inspect.Parameter.KEYWORD_ONLY) for p in sig.parameters.values()]
        own = [p for p in own if p.name != param]
        hints = typing.get_type_hints(fn)
        for p in own:  # the command's own options show a value's kind, not a type label
            if isinstance(p.default, typer.models.OptionInfo) and p.default.metavar is None:
                p.default.metavar = metavar(_plain(hints.get(p.name, str)))
        generated = [
            inspect.Parameter(
                f"cfg__{opt.name}",
                inspect.Parameter.KEYWORD_ONLY,
                annotation=opt.annotation | None,
                default=typer.Option(
                    None,
                    *opt.cli.flag.split(" "),
                    help=_help(opt),
                    rich_help_panel=opt.cli.panel,
                    show_default=False,
                    metavar=metavar(opt.annotation),
                ),
            )
            for opt in options
        ]
        config_file = inspect.Parameter(
            "cfg_file",
            inspect.Parameter.KEYWORD_ONLY,
            annotation=Path | None,
            default=typer.Option(
                None,
                "--config",
                help="TOML file of settings (its \\["
                + getattr(cls, "SECTION", cls.__name__.lower())
                + "] table, or the whole file); options typed here override it",
                rich_help_panel=RUN_PANEL,
                metavar="FILE",
            ),
        )

        @functools.wraps(fn)
        def command(**kw: Any) -> Any:
            given = {}
            for opt in options:
                value = kw.pop(f"cfg__{opt.name}")
                if value is not None:
                    given[opt.path] = value
            kw[param] = load_config(cls, kw.pop("cfg_file"), given)
            return fn(**kw)

        params = [*own, *generated, config_file]
        command.__signature__ = sig.replace(parameters=sorted(params, key=_rank(first)))
        return command

    return decorate


def _rank(first: tuple[str, ...]) -> Callable:
    """Sort key of a command's parameters: the run panel first, in the order of ``first``."""

    def key(p: inspect.Parameter) -> tuple:
        info = p.default
        flags = getattr(info, "param_decls", None) or ()
        panel = getattr(info, "rich_help_panel", None)
        flag = next((f.split("/")[0] for f in flags if f.startswith("--")), "")
        place = first.index(flag) if flag in first else len(first)
        return (panel != RUN_PANEL, place)

    return key


def fallback(cls: type, name: str) -> Any:
    """The value a setting's None default stands for (declared with the setting)."""
    return next(f for f in dataclasses.fields(cls) if f.name == name).metadata["cli"].fallback


def settings_table(cls: type) -> list[dict[str, str]]:
    """The options of ``cls`` as rows (flag, default as typed, panel, help): for the docs'
    tables and the test that keeps them true."""
    return [
        {
            "flag": opt.cli.flag.split("/")[0],
            "default": "required"
            if opt.cli.default_text == "required"
            else format_value(opt.effective_default),
            "panel": opt.cli.panel,
            "help": opt.cli.help,
        }
        for opt in config_options(cls)
    ]


def check_choice(value: Any, choices: tuple, flag: str) -> None:
    """One line for a value outside its choices, naming the option."""
    if value not in choices:
        raise VslearnError(f"{flag} must be {' or '.join(map(str, choices))}, got {value!r}")
