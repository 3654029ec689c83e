"""Task files (vslearn/rl/task.py): the condition evaluator against a per-row reference, the
whitelist, ``frames`` and ``done``, and train --task on the foreign-bag chain."""

from __future__ import annotations

import json
import math
import operator
import re

import numpy as np
import pyarrow as pa
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.helpers.foreign_bags import GAIN_X, GAIN_Y, write_foreign_bag
from vslearn.errors import BadInput
from vslearn.rl.task import evaluate, load_task, parse_condition, task_rewards

NAMES = ("a", "b", "v")
CMP = {"<": operator.lt, "<=": operator.le, ">": operator.gt, ">=": operator.ge}
CMP.update({"==": operator.eq, "!=": operator.ne})
BIN = {"+": operator.add, "-": operator.sub, "*": operator.mul, "/": None}

# --- a reference: random trees rendered to text and evaluated per row in plain Python ---

leaves = st.one_of(
    st.sampled_from(NAMES).map(lambda n: ("col", n)),
    st.floats(-50, 50, allow_nan=False).map(lambda x: ("const", x)),
    st.integers(-5, 5).map(lambda x: ("const", x)),
    st.booleans().map(lambda x: ("const", x)),
)


def _extend(children):
    return st.one_of(
        st.tuples(st.just("unary"), st.sampled_from(["-", "+", "not"]), children),
        st.tuples(st.just("bin"), st.sampled_from(list(BIN)), children, children),
        st.tuples(
            st.just("cmp"),
            st.lists(st.sampled_from(list(CMP)), min_size=1, max_size=2),
            st.lists(children, min_size=3, max_size=3),
        ),
        st.tuples(
            st.just("bool"),
            st.sampled_from(["and", "or"]),
            st.lists(children, min_size=2, max_size=3),
        ),
        st.tuples(st.just("call"), st.just("abs"), st.lists(children, min_size=1, max_size=1)),
        st.tuples(
            st.just("call"),
            st.sampled_from(["min", "max"]),
            st.lists(children, min_size=1, max_size=3),
        ),
    )


trees = st.recursive(leaves, _extend, max_leaves=12)


def render(t) -> str:
    kind = t[0]
    if kind == "col":
        return t[1]
    if kind == "const":
        return repr(t[1])
    if kind == "unary":
        return f"({t[1]} {render(t[2])})" if t[1] == "not" else f"({t[1]}{render(t[2])})"
    if kind == "bin":
        return f"({render(t[2])} {t[1]} {render(t[3])})"
    if kind == "cmp":
        ops, parts = t[1], t[2][: len(t[1]) + 1]
        text = render(parts[0])
        for op, p in zip(ops, parts[1:], strict=True):
            text += f" {op} {render(p)}"
        return f"({text})"
    if kind == "bool":
        return "(" + f" {t[1]} ".join(render(p) for p in t[2]) + ")"
    return f"{t[1]}(" + ", ".join(render(p) for p in t[2]) + ")"


def _true(x: float) -> bool:
    return not math.isnan(x) and x != 0


def _divide(x: float, y: float) -> float:
    if y != 0:
        return x / y
    if x == 0 or math.isnan(x):
        return math.nan
    return math.copysign(math.inf, x) * math.copysign(1.0, y)


def reference(t, row: dict) -> float:
    """One row's value in plain Python, NaN compares False, truth = neither NaN nor 0."""
    kind = t[0]
    if kind == "col":
        return row[t[1]]
    if kind == "const":
        return float(t[1])
    if kind == "unary":
        x = reference(t[2], row)
        return float(not _true(x)) if t[1] == "not" else (-x if t[1] == "-" else x)
    if kind == "bin":
        x, y = reference(t[2], row), reference(t[3], row)
        return _divide(x, y) if t[1] == "/" else BIN[t[1]](x, y)
    if kind == "cmp":
        ops, parts = t[1], [reference(p, row) for p in t[2][: len(t[1]) + 1]]
        ok = all(
            not math.isnan(x) and not math.isnan(y) and CMP[op](x, y)
            for op, x, y in zip(ops, parts, parts[1:], strict=False)
        )
        return float(ok)
    if kind == "bool":
        values = [_true(reference(p, row)) for p in t[2]]
        return float(all(values) if t[1] == "and" else any(values))
    args = [reference(p, row) for p in t[2]]
    if t[1] == "abs":
        return abs(args[0])
    if any(math.isnan(x) for x in args):
        return math.nan
    return float(min(args) if t[1] == "min" else max(args))


column = st.lists(
    st.one_of(
        st.just(math.nan), st.floats(-100, 100, allow_nan=False), st.sampled_from([0.0, 1.0])
    ),
    min_size=6,
    max_size=6,
)


@settings(max_examples=200, deadline=None)
@given(
    tree=trees,
    a=column,
    b=column,
    v=st.lists(st.sampled_from([0.0, 1.0, math.nan]), min_size=6, max_size=6),
)
def test_the_vectorised_evaluator_is_the_per_row_reference(tree, a, b, v):
    columns = {"a": np.array(a), "b": np.array(b), "v": np.array(v)}
    text = render(tree)
    got = evaluate(parse_condition(text), columns, 6)
    with np.errstate(all="ignore"):
        want = [reference(tree, {k: float(c[i]) for k, c in columns.items()}) for i in range(6)]
    np.testing.assert_array_equal(got, np.array(want), err_msg=text)


# --- the whitelist ---

GOOD = '[[reward]]\nwhen = "ball_visible and abs(ball_cx - 80) < 10"\nvalue = 1.0\n'


def _task(tmp_path, when: str, extra: str = "value = 2\n"):
    path = tmp_path / "task.toml"
    path.write_text(GOOD + f"[[reward]]\nwhen = {json.dumps(when)}\n{extra}")
    return path


@pytest.mark.parametrize(
    "when, problem",
    [
        ("__import__('os')", "call"),
        ("ball_cx.real", "attribute"),
        ("open('x')", "call"),
        ("[1][0]", "subscript"),
        ("'a' == 'a'", "constant"),
        ("(lambda: 1)()", "call"),
        ("ball_cx ** 2", "Pow"),
        ("ball_cx if ball_visible else 0", "IfExp"),
        ("ball_cx in (1, 2)", "In"),
        ("min(ball_cx, key=abs)", "positional"),
        ("abs(ball_cx, 1)", "abs()"),
        ("ball_cx <", "not a valid expression"),
        ("(x := 1)", "NamedExpr"),
    ],
)
def test_unsafe_expressions_are_refused_naming_the_file_and_the_rule(tmp_path, when, problem):
    path = _task(tmp_path, when)
    with pytest.raises(BadInput) as info:
        load_task(path)
    message = str(info.value)
    assert str(path) in message and "rule 2" in message and problem in message, message


def _table(**columns):
    return pa.table(columns)


def test_unknown_and_non_numeric_columns_are_refused_with_the_rule(tmp_path):
    table = _table(ball_cx=[1.0, 2.0], ball_visible=[True, False], log=["x", "y"])
    ep, st_ = np.zeros(2, np.int64), np.arange(2)
    for when, problem in [("ball_cy > 3", "unknown column 'ball_cy'"), ("log > 1", "string")]:
        task = load_task(_task(tmp_path, when))
        with pytest.raises(BadInput) as info:
            task_rewards(task, table, ep, st_)
        message = str(info.value)
        assert "task.toml" in message and "rule 2" in message and problem in message, message
    for bad, problem in [
        ("value = 'x'", "'value' must be a number"),
        ("frames = 0", "'frames' must be an integer >= 1"),
        ("done = 1", "'done' must be true or false"),
        ("colour = 1", "unknown key(s) colour"),
    ]:
        with pytest.raises(BadInput, match=re.escape(problem)):
            extra = bad + "\n" + ("" if bad.startswith("value") else "value = 2\n")
            load_task(_task(tmp_path, "ball_cx > 1", extra))


# --- frames and done on a hand table ---


def test_frames_counts_consecutive_frames_of_one_episode_and_done_ends_it(tmp_path):
    from vslearn.rl.envs import _row_rewards

    path = tmp_path / "t.toml"
    path.write_text(
        '[[reward]]\nwhen = "x > 0"\nframes = 3\nvalue = 1.0\ndone = true\n'
        '[[reward]]\nwhen = "not v"\nvalue = -0.25\n'
    )
    task = load_task(path)
    x = [1, 1, 1, 1, 0, 1, 1, 1, 1, 1, None]
    v = [True, None, True, False, True, True, True, True, True, True, True]
    episode = np.array([0, 0, 0, 0, 0, 1, 1, 2, 2, 2, 2])
    step = np.array([0, 1, 2, 3, 4, 0, 1, 0, 1, 3, 4])  # episode 2 has a gap between 1 and 3
    table = _table(x=pa.array(x, pa.float64()), v=pa.array(v, pa.bool_()))
    reward, done = task_rewards(task, table, episode, step)
    # rule 1 fires where x > 0 held on 3 consecutive frames: rows 2 and 3 (episode 0); the
    # gap in episode 2 restarts the count; rule 2 where v is false or null (rows 1, 3)
    np.testing.assert_array_equal(done, [0, 0, 1, 1, 0, 0, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(reward, [0, -0.25, 1, 0.75, 0, 0, 0, 0, 0, 0, 0])
    row_done = np.zeros(len(x), bool)
    rewards, after = _row_rewards(path, table, task, episode, step, row_done)
    # the episode ends at the first firing: row 2 is done, rows 3 and 4 are not used
    np.testing.assert_array_equal(row_done, [0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(after, [0, 0, 0, 1, 1, 0, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(rewards, reward)


# --- train --task on the foreign-bag chain ---

BANDS = 14  # reward -k where the L1 distance of the ball to the image centre is >= 10 k


def test_train_task_rewards_learn_the_known_law(tmp_path, cli):
    from vslearn.logs.tables import read_feature_table
    from vslearn.rl.envs import logged_transitions
    from vslearn.rl.policy import Policy, greedy_batch

    truth = write_foreign_bag(tmp_path / "f.bag", "ros1", seconds=40.0, seed=1)
    table = tmp_path / "t.parquet"
    code, _, err = cli(
        "extract", truth["path"], "--camera-topic", "/my/cam=robot", "--command-topic",
        "/my/cmd_vel", "--reward-topic", "/my/reward", "--out", table,
    )  # fmt: skip
    assert code == 0, err
    models = tmp_path / "models"
    assert cli("identify", table, "--out", models)[0] == 0
    task = tmp_path / "centre.toml"
    rules = "".join(
        f'[[reward]]\nwhen = "abs(ball_cx - 80) + abs(ball_cy - 60) >= {10 * k}"\nvalue = -1\n'
        for k in range(1, BANDS + 1)
    )
    task.write_text(rules)
    policy = tmp_path / "pol"
    code, _, err = cli(
        "train", "--models", models, "--role", "robot", "--env", "log", "--data", table,
        "--out", policy, "--bins", "5", "--task", task,
    )  # fmt: skip
    assert code == 0, err
    doc = json.loads((policy / "policy.json").read_text())
    assert doc["reward"]["source"] == "task" and doc["reward"]["task"] == str(task)
    assert doc["reward"]["text"] == rules and len(doc["reward"]["rules"]) == BANDS
    assert doc["config"]["task"] == str(task)
    pol = Policy.load(policy)
    vectors = np.asarray(doc["actions"]["vectors"])
    data = logged_transitions(table, "robot", pol.models, actions=pol.actions)
    chosen, _, _ = greedy_batch(pol.controller, data.states)
    t = read_feature_table(table)
    cx = np.asarray([np.nan if c is None else c for c in t.column("ball_cx").to_pylist()])
    cy = np.asarray([np.nan if c is None else c for c in t.column("ball_cy").to_pylist()])
    nxt_x = cx[:, None] + GAIN_X * vectors[None, :, 0]
    nxt_y = cy[:, None] + GAIN_Y * vectors[None, :, 1]
    optimal = np.argmin(np.abs(nxt_x - 80) + np.abs(nxt_y - 60), axis=1)
    agreement = float(np.mean(chosen == optimal))
    assert agreement > 2.5 / len(vectors), agreement  # measured: 0.55 (chance 0.2)
    # --task is your own robot's: the soccer roles keep their rewards (one line, exit 2)
    code, _, err = cli("train", "--models", models, "--role", "shooter", "--task", task,
                       "--out", tmp_path / "p2")  # fmt: skip
    assert code == 2 and "--task" in err and len(err.strip().splitlines()) == 1
    # a bad task file or a missing reward column: one line naming the file, exit 2
    bad = tmp_path / "bad.toml"
    bad.write_text('[[reward]]\nwhen = "ball_cx.real > 1"\nvalue = 1\n')
    for option, value, names in [
        ("--task", bad, ["bad.toml", "rule 1", "attribute"]),
        ("--reward-column", "nope", ["t.parquet", "'nope'"]),
    ]:
        code, _, err = cli(
            "train", "--models", models, "--role", "robot", "--env", "log", "--data", table,
            "--out", tmp_path / "p3", option, value,
        )  # fmt: skip
        assert code == 2 and all(n in err for n in names), err
        assert len(err.strip().splitlines()) == 1


@given(st.lists(st.tuples(st.booleans(), st.booleans()), max_size=40))
def test_run_length_counts_the_rows_a_condition_has_held(rows):
    """The vectorised run length against a row-by-row count (a row not contiguous with the
    one before restarts it)."""
    from vslearn.rl.task import run_length

    holds = np.array([h for h, _ in rows], dtype=bool)
    contiguous = np.array([c for _, c in rows], dtype=bool)
    expected, count = [], 0
    for h, c in rows:
        count = (count + 1 if c else 1) if h else 0
        expected.append(count)
    assert run_length(holds, contiguous).tolist() == expected
