"""Broken policy folders: info, evaluate, act and train --init-policy refuse each with one line
naming the file at fault, exit 2, and write nothing; damaged bytes of policy.json or policy.npz
are refused or read exactly as written."""

from __future__ import annotations

import json
import os
import shutil
import tracemalloc

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.helpers.bad_artifacts import BOMB_BYTES, POLICY_CASES, policy_cases
from tests.helpers.rl import write_feature_table, write_role_models
from vslearn.errors import BadInput
from vslearn.rl.policy import controller_arrays, load_policy

CASES = sorted(POLICY_CASES)


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """(table, models, policy, corpus by name): a shooter policy from ``vslearn train``."""
    from vslearn.cli import run

    root = tmp_path_factory.mktemp("bad_policies")
    table = write_feature_table(root / "f.parquet", "shooter")
    models = write_role_models(root / "models", "shooter")
    policy = root / "policy"
    args = ["train", "--models", str(models), "--role", "shooter", "--env", "log"]
    assert run([*args, "--data", str(table), "--episodes", "5", "--out", str(policy)]) == 0
    cases = {c.name: c for c in policy_cases(policy, root / "cases")}
    return table, models, policy, cases


def _case(made, name):
    case = made[3][name]
    if name == "policy_json_unreadable" and os.access(case.blamed, os.R_OK):
        pytest.skip("this user reads files without read permission (root)")
    return case


def _refused(code, err, blamed, out=None):
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"vslearn: error: {blamed}: "), lines[0]
    assert out is None or not os.path.lexists(out)


def test_the_corpus_starts_from_a_valid_policy(made, cli):
    assert set(made[3]) == set(CASES)
    assert load_policy(made[2]).role == "shooter"
    code, _, err = cli("info", made[2])
    assert code == 0, err


@pytest.mark.parametrize("name", CASES)
def test_info_refuses_the_broken_policy(made, cli, name):
    case = _case(made, name)
    code, _, err = cli("info", case.path)
    _refused(code, err, case.blamed)


@pytest.mark.parametrize("name", CASES)
def test_evaluate_refuses_the_broken_policy(made, cli, tmp_path, name):
    case = _case(made, name)
    out = tmp_path / "ev"
    code, _, err = cli("evaluate", "--shooter", case.path, "--trials", "1", "--out", out)
    _refused(code, err, case.blamed, out)


@pytest.mark.parametrize("name", CASES)
def test_act_refuses_the_broken_policy(made, cli, tmp_path, name):
    case = _case(made, name)
    out = tmp_path / "act.parquet"
    code, _, err = cli("act", made[0], "--policy", case.path, "--out", out)
    _refused(code, err, case.blamed, out)
    assert not out.with_suffix(".png").exists()


@pytest.mark.parametrize("name", CASES)
def test_train_init_policy_refuses_the_broken_policy(made, cli, tmp_path, name):
    table, models, _, _ = made
    case = _case(made, name)
    out = tmp_path / "pol"
    args = ["train", "--models", models, "--role", "shooter", "--env", "log", "--data", table]
    code, _, err = cli(*args, "--episodes", "2", "--init-policy", case.path, "--out", out)
    _refused(code, err, case.blamed, out)


def test_the_zip_bomb_is_refused_without_inflating_it(made):
    """The unused member would inflate to BOMB_BYTES: refused from the zip directory."""
    case = made[3]["npz_zip_bomb_member"]
    assert case.blamed.stat().st_size < BOMB_BYTES // 100
    tracemalloc.start()
    with pytest.raises(BadInput, match="'bomb' that policy.json does not declare"):
        load_policy(case.path)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < BOMB_BYTES // 8


def _arrays(policy):
    with np.load(policy / "policy.npz") as data:
        return {k: data[k] for k in data.files}


_edits = st.lists(
    st.tuples(st.floats(0, 1, exclude_max=True), st.integers(0, 255)), min_size=1, max_size=3
)


def _damage(path, edits, cut):
    raw = bytearray(path.read_bytes())
    for where, byte in edits:
        raw[int(where * len(raw))] = byte
    if cut is not None:
        raw = raw[: int(cut * len(raw))]
    path.write_bytes(bytes(raw))
    return bytes(raw)


_hypo = settings(
    max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


@_hypo
@given(edits=_edits, cut=st.one_of(st.none(), st.floats(0, 1)))
def test_damaged_npz_bytes_are_refused_or_read_identically(made, tmp_path, edits, cut):
    """policy.npz has CRCs and a directory: any damage is BadInput, or (bytes the zip does not
    read, e.g. a timestamp) the very same arrays."""
    folder = tmp_path / "p"
    shutil.rmtree(folder, ignore_errors=True)
    shutil.copytree(made[2], folder)
    _damage(folder / "policy.npz", edits, cut)
    try:
        policy = load_policy(folder)
    except BadInput as exc:
        assert exc.path.startswith(str(folder))
        return
    loaded = policy.controller.modules[0].q.q
    original = _arrays(made[2])
    np.testing.assert_array_equal(loaded, original["q__shoot"])
    arrays = controller_arrays(policy.controller)
    assert sorted(arrays) == sorted(original)
    for name, value in arrays.items():
        assert value.dtype == original[name].dtype
        np.testing.assert_array_equal(value, original[name], err_msg=name)


@_hypo
@given(edits=_edits, cut=st.one_of(st.none(), st.floats(0, 1)))
def test_damaged_policy_json_is_refused_or_read_as_written(made, tmp_path, edits, cut):
    """policy.json has no checksum: damage is BadInput, or the policy read holds exactly
    what the damaged document says (its meta is the document) over the same arrays."""
    folder = tmp_path / "p"
    shutil.rmtree(folder, ignore_errors=True)
    shutil.copytree(made[2], folder)
    raw = _damage(folder / "policy.json", edits, cut)
    try:
        policy = load_policy(folder)
    except BadInput as exc:
        assert exc.path.startswith(str(folder))
        return
    doc = json.loads(raw.decode("utf-8"))
    assert policy.meta == doc
    assert policy.role == doc["role"]
    assert [m.spec.name for m in policy.controller.modules] == [m["name"] for m in doc["modules"]]
    assert sorted(policy.models) == sorted(e["key"] for e in doc["models"])
    for kernel, entry in zip(policy.controller.kernels or [], doc["modules"], strict=False):
        record = entry["kernel"]
        assert (kernel.coverage, kernel.count, list(kernel.blocks)) == (
            record["coverage"],
            record["count"],
            record["blocks"],
        )
        assert kernel.gate == record.get("gate", 0.0)
    original = _arrays(made[2])
    for name, value in controller_arrays(policy.controller).items():
        np.testing.assert_array_equal(value, original[name], err_msg=name)


@pytest.mark.parametrize("name", CASES)
def test_collect_refuses_the_broken_policy(made, cli, tmp_path, name):
    case = _case(made, name)
    out = tmp_path / "logs"
    code, _, err = cli("collect", "--policy", case.path, "--episodes", "1", "--out", out)
    _refused(code, err, case.blamed, out)


@pytest.mark.parametrize("name", CASES)
def test_transfer_refuses_the_broken_policy(made, cli, tmp_path, name):
    _, models, policy, _ = made
    case = _case(made, name)
    out = tmp_path / "tr"
    args = ["transfer", "--models", models, "--passer", policy, "--shooter", case.path]
    code, _, err = cli(*args, "--trials", "1", "--eval-trials", "1", "--out", out)
    _refused(code, err, case.blamed, out)
