"""Broken model files: every reading command refuses each with one line naming the file, exit 2,
and writes nothing; a model file with damaged bytes is refused or read exactly as it says."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.helpers.bad_artifacts import MODEL_DOC_CASES, MODEL_TEXT_CASES, model_cases
from tests.helpers.rl import write_feature_table
from vslearn.errors import BadInput
from vslearn.sysid.model_file import load_model

CASES = sorted({**MODEL_DOC_CASES, **MODEL_TEXT_CASES})
MATRICES = ("input_mean", "input_scale", "output_mean", "output_scale", "past_mean")
MATRICES += ("state_projection", "A", "B", "C", "D")


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """(table, models, corpus by name) from ``vslearn identify`` on a small feature table."""
    from vslearn.cli import run

    root = tmp_path_factory.mktemp("bad_models")
    table = write_feature_table(root / "f.parquet", "shooter")
    models = root / "models"
    assert run(["identify", str(table), "--out", str(models)]) == 0
    cases = {c.name: c for c in model_cases(models, root / "cases")}
    return table, models, cases


def _refused(code, err, blamed, out=None):
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"vslearn: error: {blamed}: "), lines[0]
    assert out is None or not out.exists()


def test_the_corpus_starts_from_valid_models(made, cli):
    _, models, cases = made
    assert set(cases) == set(CASES)
    load_model(models / "shooter_ball.json")
    code, out, err = cli("info", models / "shooter_ball.json")
    assert code == 0, err


@pytest.mark.parametrize("name", CASES)
def test_info_refuses_the_broken_model(made, cli, name):
    case = made[2][name]
    code, _, err = cli("info", case.path)
    _refused(code, err, case.blamed)


@pytest.mark.parametrize("name", CASES)
def test_info_refuses_a_model_folder_holding_it(made, cli, name):
    case = made[2][name]
    code, _, err = cli("info", case.path.parent)
    _refused(code, err, case.blamed)


@pytest.mark.parametrize("name", CASES)
def test_train_refuses_the_broken_model(made, cli, tmp_path, name):
    table, _, cases = made
    case = cases[name]
    if name in ("format_missing", "format_number", "format_policy", "not_an_object"):
        pytest.skip("a JSON document of another kind: a model folder passes over it")
    out = tmp_path / "pol"
    args = ["train", "--models", case.path.parent, "--role", "shooter", "--env", "log"]
    code, _, err = cli(*args, "--data", table, "--episodes", "2", "--out", out)
    _refused(code, err, case.blamed, out)


def _matches(model, doc: dict) -> bool:
    """Whether a model holds exactly what its document says (no coercion: 2.7 is not 2)."""
    same = all(
        type(getattr(model, attr)) is type(doc[key]) and getattr(model, attr) == doc[key]
        for attr, key in (("l", "l"), ("k_", "k"), ("n_", "n"))
    )
    same &= model.inputs_ == doc["inputs"] and model.outputs_ == doc["outputs"]
    for key in MATRICES:
        value = np.asarray(doc[key], dtype=np.float64)
        mine = getattr(model, key + "_")
        same &= value.size == mine.size and np.array_equal(value.reshape(mine.shape), mine)
    return bool(same)


_edits = st.lists(
    st.tuples(st.floats(0, 1, exclude_max=True), st.integers(0, 255)), min_size=1, max_size=3
)


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(edits=_edits, cut=st.one_of(st.none(), st.floats(0, 1)))
def test_damaged_bytes_are_refused_or_read_as_written(made, tmp_path, edits, cut):
    """Replace 1-3 bytes (and maybe truncate): the reader raises BadInput, or gives the model
    the damaged document says, field for field (a JSON file has no checksum: a changed digit
    is a different valid model, never a silently different one)."""
    raw = bytearray((made[1] / "shooter_ball.json").read_bytes())
    for where, byte in edits:
        raw[int(where * len(raw))] = byte
    if cut is not None:
        raw = raw[: int(cut * len(raw))]
    path = tmp_path / "m.json"
    path.write_bytes(bytes(raw))
    try:
        model = load_model(path)
    except BadInput as exc:
        assert exc.path == str(path)
        return
    doc = json.loads(bytes(raw).decode("utf-8"))
    assert model.raw_ == doc
    assert _matches(model, doc)
