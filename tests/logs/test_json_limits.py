"""read_json's resource limits (docs/formats.md, *Limits*): at the bound read, past it refused."""

from __future__ import annotations

import pytest

from vslearn.errors import BadInput
from vslearn.logs.artifacts import MAX_JSON_DEPTH, MAX_JSON_INT_DIGITS, read_json


def _nested(depth: int) -> str:
    return "[" * depth + "]" * depth


@pytest.mark.parametrize(
    "text, value",
    [
        (_nested(MAX_JSON_DEPTH), None),
        ("[" + "9" * MAX_JSON_INT_DIGITS + "]", [int("9" * MAX_JSON_INT_DIGITS)]),
        ('{"a": 1.7976931348623157e308, "s": "1e999 [[[["}', None),
        ('"[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[["', "[" * 44),
    ],
)
def test_within_the_limits_is_read(tmp_path, text, value):
    path = tmp_path / "x.json"
    path.write_text(text)
    data = read_json(path)
    assert value is None or data == value


@pytest.mark.parametrize(
    "text, problem",
    [
        (_nested(MAX_JSON_DEPTH + 1), "nested more than 32 deep"),
        ('{"a": ' + _nested(10**5) + "}", "nested more than 32 deep"),
        ("[" + "9" * (MAX_JSON_INT_DIGITS + 1) + "]", "more than 40 digits"),
        ("-" + "9" * 10**4, "more than 40 digits"),
        ('{"a": [1e999]}', "out of range"),
        ('{"a": -1e400}', "out of range"),
        ('{"a": NaN}', "NaN is not a JSON number"),
        ("Infinity", "Infinity is not a JSON number"),
    ],
)
def test_past_the_limits_is_bad_input(tmp_path, text, problem):
    path = tmp_path / "x.json"
    path.write_text(text)
    with pytest.raises(BadInput, match=problem) as info:
        read_json(path)
    assert info.value.path == str(path)
