"""Task files: your own robot's rewards as conditions on the feature table's columns.

A task file (``train --task FILE.toml``) is a list of ``[[reward]]`` rules::

    [[reward]]
    when = "ball_visible and abs(ball_cx - 80) < 10"
    frames = 3      # the condition held on the last 3 consecutive frames of the episode
    value = 1.0
    done = true     # the episode ends at the rule's first firing

A row's reward is the sum of the ``value`` of the rules that fire on it. ``when`` is parsed
with :mod:`ast` (``mode="eval"``) and evaluated here, vectorised over the table's columns,
on a whitelist (:data:`ALLOWED`): ``and``/``or``/``not``, unary ``-``/``+``, comparisons
(chained too), ``+ - * /``, ``abs``/``min``/``max`` with positional arguments, column names
(bool or numeric columns) and number or bool constants. Nothing is ever passed to
``eval``/``exec``.

Semantics (the same as :func:`truth` per row): every value is a float64 (bools 0/1, nulls
NaN); arithmetic is IEEE (NaN propagates, x / 0 is ±inf or NaN); ``min``/``max`` are NaN if
an argument is; a comparison with a NaN side is False (``!=`` too); a value is true where
it is neither NaN nor 0 (so a null ``ball_visible`` is false and ``not ball_visible`` true);
``and``/``or``/``not`` give bools.
"""

from __future__ import annotations

import ast
import operator
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vslearn.errors import BadInput

RULE_KEYS = {"when", "value", "frames", "done"}
FUNCTIONS = {"abs", "min", "max"}
COMPARE = {
    ast.Lt: operator.lt,
    ast.LtE: operator.le,
    ast.Gt: operator.gt,
    ast.GtE: operator.ge,
    ast.Eq: operator.eq,
    ast.NotEq: operator.ne,
}
BINARY = {ast.Add: np.add, ast.Sub: np.subtract, ast.Mult: np.multiply, ast.Div: np.divide}
#: the node types a condition may contain (operators checked separately)
ALLOWED = (
    ast.Expression,
    ast.BoolOp,
    ast.UnaryOp,
    ast.Compare,
    ast.BinOp,
    ast.Call,
    ast.Name,
    ast.Constant,
    ast.Load,
    ast.And,
    ast.Or,
    ast.Not,
    ast.USub,
    ast.UAdd,
    *COMPARE,
    *BINARY,
)


class ConditionError(ValueError):
    """A condition outside the whitelist, or one naming a column the table lacks."""


def parse_condition(text: str) -> ast.Expression:
    """The checked tree of one ``when`` text (ConditionError: what is not allowed)."""
    if not isinstance(text, str):
        raise ConditionError(f"'when' must be a string, got {type(text).__name__}")
    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError as exc:
        raise ConditionError(f"not a valid expression: {exc.msg}") from None
    for node in ast.walk(tree):
        if not isinstance(node, ALLOWED):
            raise ConditionError(f"{_describe(node)} is not allowed")
        if isinstance(node, ast.Constant) and (
            isinstance(node.value, complex) or not isinstance(node.value, (int, float))
        ):
            raise ConditionError(f"the constant {node.value!r} is not allowed (numbers, bools)")
        if isinstance(node, ast.Call):
            if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS:
                raise ConditionError(
                    f"the call {ast.unparse(node.func)}(...) is not allowed (abs, min, max)"
                )
            if node.keywords or any(isinstance(a, ast.Starred) for a in node.args):
                raise ConditionError(f"{node.func.id}() takes positional arguments only")
            n = len(node.args)
            if (node.func.id == "abs" and n != 1) or n < 1:
                raise ConditionError(f"{node.func.id}() with {n} argument(s)")
    return tree


def _describe(node: ast.AST) -> str:
    names = {
        ast.Attribute: "an attribute",
        ast.Subscript: "a subscript",
        ast.Lambda: "a lambda",
        ast.List: "a list",
        ast.Tuple: "a tuple",
        ast.Starred: "a starred argument",
    }
    return names.get(type(node), f"{type(node).__name__!r}")


def names_of(tree: ast.AST) -> set[str]:
    """The column names a condition reads (the function names excepted)."""
    called = {id(n.func) for n in ast.walk(tree) if isinstance(n, ast.Call)}
    return {n.id for n in ast.walk(tree) if isinstance(n, ast.Name) and id(n) not in called}


def truth(values: np.ndarray) -> np.ndarray:
    """Where a value is true: neither NaN nor 0."""
    values = np.asarray(values, dtype=np.float64)
    return ~np.isnan(values) & (values != 0)


def evaluate(tree: ast.AST, columns: dict[str, np.ndarray], n: int) -> np.ndarray:
    """The condition's values (float64, n rows) over ``columns`` (name -> float64 array)."""
    with np.errstate(all="ignore"):
        return _eval(tree.body if isinstance(tree, ast.Expression) else tree, columns, n)


def _eval(node, columns, n) -> np.ndarray:
    if isinstance(node, ast.Constant):
        return np.full(n, float(node.value))
    if isinstance(node, ast.Name):
        if node.id not in columns:
            raise ConditionError(f"unknown column {node.id!r}")
        return columns[node.id]
    if isinstance(node, ast.UnaryOp):
        x = _eval(node.operand, columns, n)
        if isinstance(node.op, ast.Not):
            return (~truth(x)).astype(np.float64)
        return -x if isinstance(node.op, ast.USub) else +x
    if isinstance(node, ast.BinOp):
        return BINARY[type(node.op)](_eval(node.left, columns, n), _eval(node.right, columns, n))
    if isinstance(node, ast.BoolOp):
        parts = [truth(_eval(v, columns, n)) for v in node.values]
        combine = np.logical_and if isinstance(node.op, ast.And) else np.logical_or
        return combine.reduce(parts).astype(np.float64)
    if isinstance(node, ast.Compare):
        left = _eval(node.left, columns, n)
        result = np.ones(n, dtype=bool)
        for op, right_node in zip(node.ops, node.comparators, strict=True):
            right = _eval(right_node, columns, n)
            known = ~np.isnan(left) & ~np.isnan(right)
            result &= known & COMPARE[type(op)](left, right)
            left = right
        return result.astype(np.float64)
    if isinstance(node, ast.Call):
        args = [_eval(a, columns, n) for a in node.args]
        if node.func.id == "abs":
            return np.abs(args[0])
        reduce = np.minimum if node.func.id == "min" else np.maximum
        return reduce.reduce(args) if len(args) > 1 else args[0]
    raise ConditionError(f"{_describe(node)} is not allowed")  # parse_condition stops these


@dataclass
class Rule:
    when: str
    value: float
    frames: int
    done: bool
    tree: ast.Expression

    def to_json(self) -> dict:
        return {"when": self.when, "value": self.value, "frames": self.frames, "done": self.done}


@dataclass
class Task:
    """The rules of one task file (:func:`load_task`)."""

    path: str
    rules: list[Rule]
    text: str

    def columns(self) -> set[str]:
        return set().union(*(names_of(r.tree) for r in self.rules))

    def fires(self, columns: dict[str, np.ndarray], episode, step) -> list[np.ndarray]:
        """Per rule, where it fires: its condition held on this row and the ``frames`` - 1
        rows before it, contiguous steps of the same episode."""
        episode, step = np.asarray(episode), np.asarray(step)
        n = len(episode)
        contiguous = np.zeros(n, dtype=bool)
        contiguous[1:] = (episode[1:] == episode[:-1]) & (step[1:] == step[:-1] + 1)
        out = []
        for i, rule in enumerate(self.rules, 1):
            try:
                holds = truth(evaluate(rule.tree, columns, n))
            except ConditionError as exc:
                raise BadInput(self.path, f"rule {i} (when = {rule.when!r}): {exc}") from None
            out.append(run_length(holds, contiguous) >= rule.frames)
        return out

    def rewards(self, columns, episode, step) -> tuple[np.ndarray, np.ndarray]:
        """(reward per row: the sum of the firing rules' values, done per row: a ``done``
        rule fires there)."""
        fires = self.fires(columns, episode, step)
        n = len(np.asarray(episode))
        reward, done = np.zeros(n), np.zeros(n, dtype=bool)
        for rule, f in zip(self.rules, fires, strict=True):
            reward += np.where(f, rule.value, 0.0)
            if rule.done:
                done |= f
        return reward, done

    def to_json(self) -> dict:
        return {"task": self.path, "rules": [r.to_json() for r in self.rules]}


def run_length(holds: np.ndarray, contiguous: np.ndarray) -> np.ndarray:
    """How many consecutive rows up to each row ``holds`` has been true (0 where false);
    a row not ``contiguous`` with the one before starts a new run."""
    h = np.asarray(holds, dtype=bool)
    prev = np.zeros_like(h)
    prev[1:] = h[:-1]
    start = h & ~(np.asarray(contiguous, dtype=bool) & prev)  # a run begins here
    index = np.arange(len(h))
    first = np.maximum.accumulate(np.where(start, index, 0))  # the current run's first row
    return np.where(h, index - first + 1, 0).astype(np.int64)


def load_task(path: str | Path) -> Task:
    """Read and check a task file (BadInput naming the file, the rule and the problem)."""
    path = Path(path)
    try:
        text = path.read_text()
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise BadInput(path, f"not valid TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise BadInput(path, f"cannot read: {getattr(exc, 'strerror', None) or exc}") from None
    extra = set(data) - {"reward"}
    if extra:
        raise BadInput(path, f"unknown table(s) {', '.join(sorted(extra))}: only [[reward]]")
    raw = data.get("reward")
    if not isinstance(raw, list) or not raw:
        raise BadInput(path, "no [[reward]] rules")
    rules = []
    for i, r in enumerate(raw, 1):
        where = f"rule {i}"
        if not isinstance(r, dict):
            raise BadInput(path, f"{where}: not a table")
        unknown = set(r) - RULE_KEYS
        if unknown:
            raise BadInput(path, f"{where}: unknown key(s) {', '.join(sorted(unknown))}")
        if "when" not in r or "value" not in r:
            raise BadInput(path, f"{where}: needs 'when' and 'value'")
        try:
            tree = parse_condition(r["when"])
        except ConditionError as exc:
            raise BadInput(path, f"{where} (when = {r['when']!r}): {exc}") from None
        value, frames, done = r["value"], r.get("frames", 1), r.get("done", False)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise BadInput(path, f"{where}: 'value' must be a number, got {value!r}")
        if not np.isfinite(value):
            raise BadInput(path, f"{where}: 'value' must be finite, got {value!r}")
        if isinstance(frames, bool) or not isinstance(frames, int) or frames < 1:
            raise BadInput(path, f"{where}: 'frames' must be an integer >= 1, got {frames!r}")
        if not isinstance(done, bool):
            raise BadInput(path, f"{where}: 'done' must be true or false, got {done!r}")
        rules.append(Rule(r["when"], float(value), frames, done, tree))
    return Task(str(path), rules, text)


def table_columns(path, table, names) -> dict[str, np.ndarray]:
    """The named columns of a pyarrow table as float64 (bools 0/1, nulls NaN); a missing or
    non-numeric column is a BadInput naming it."""
    import pyarrow as pa

    from vslearn.logs.tables import table_to_numpy

    out = {}
    for name in sorted(names):
        if name not in table.column_names:
            raise ConditionError(f"unknown column {name!r}")
        col = table.column(name)
        t = col.type
        if not (pa.types.is_boolean(t) or pa.types.is_integer(t) or pa.types.is_floating(t)):
            raise ConditionError(f"column {name!r} is {t}, not a bool or number")
        out[name] = table_to_numpy(table, [name])[:, 0]
    return out


def task_rewards(task: Task, table, episode, step) -> tuple[np.ndarray, np.ndarray]:
    """(reward, done) per row of ``table`` (rows in episode, step order)."""
    columns = {}
    for i, rule in enumerate(task.rules, 1):
        try:
            columns.update(table_columns(task.path, table, names_of(rule.tree) - set(columns)))
        except ConditionError as exc:
            raise BadInput(task.path, f"rule {i} (when = {rule.when!r}): {exc}") from None
    return task.rewards(columns, episode, step)
