"""The features mode out of core (vslearn.sysid.feature_stream): feature tables read in
chunks of rows give the in-memory path's models, whatever the chunk size and wherever the
boundaries fall (interleaved observers, several logs, episodes and files, step gaps,
invisible targets, unknown inputs); a table whose rows are out of order is read into
memory, with the same models."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vslearn.logs.tables import FEATURE_SCHEMA, TARGET_FEATURES, columns_to_table, feature_schema
from vslearn.stages import identify as identify_stage
from vslearn.sysid import CVASearch
from vslearn.sysid.cva import prepare
from vslearn.sysid.feature_stream import search_carry, stream_features
from vslearn.sysid.series import feature_series
from vslearn.sysid.synthetic import random_system, simulate_system

SEARCH = CVASearch(lmax=3, nmax=3)
COMMANDS = ["cmd_a", "cmd_b"]


def feature_table(
    steps: int = 60,
    seed: int = 0,
    commands: bool = False,
    gaps: tuple[int, ...] = (17, 18, 50),
    hidden_every: int = 23,
    unknown: tuple[int, ...] = (33, 61),
):
    """Two logs of two episodes each, the shooter's and the passer's rows interleaved step by
    step; the steps ``gaps`` missing (a step gap), the ball hidden every ``hidden_every``
    steps, the goal for a stretch; with ``commands``, the inputs are the declared columns
    cmd_a, cmd_b, unknown (NaN) on the steps ``unknown``."""
    rng = np.random.default_rng(seed)
    schema = feature_schema(COMMANDS) if commands else FEATURE_SCHEMA
    cols: dict[str, list] = {c: [] for c in schema.names}
    step = np.array([s for s in range(steps) if s not in gaps])
    n = step.size
    per_role = {}
    for role_i, role in enumerate(("shooter", "passer")):
        for log in ("run0", "run1"):
            for ep in (0, 1):
                u = rng.integers(-1, 2, size=(n, 2)).astype(float)
                block = {"u": u}
                for j, (group, names) in enumerate(TARGET_FEATURES.items()):
                    system = random_system(
                        2, 2, len(names), 10 * role_i + j, eigenvalues=[0.8, -0.3]
                    )
                    _, y = simulate_system(system, n, int(rng.integers(1 << 30)), 0.3, 0.3, u=u)
                    vis = {
                        "ball": step % hidden_every != 5,
                        "goal": (step < 40) | (step > 46),
                        "robot": step % 31 != 7,
                    }[group]
                    block[group] = (20.0 * y + 80.0, vis)
                per_role[role, log, ep] = block
    for log in ("run0", "run1"):
        for ep in (0, 1):
            for i in range(n):  # interleaved: one row per observer and step
                for role in ("shooter", "passer"):
                    block = per_role[role, log, ep]
                    u = block["u"][i]
                    for group, names in TARGET_FEATURES.items():
                        y, vis = block[group]
                        for k, c in enumerate(names):
                            cols[c].append(y[i, k] if vis[i] else np.nan)
                        cols[f"{group}_visible"].append(bool(vis[i]))
                    cols["log"].append(log)
                    cols["observer"].append(role)
                    cols["event"].append("")
                    cols["episode"].append(ep)
                    cols["step"].append(int(step[i]))
                    cols["t"].append(step[i] * 0.1)
                    cols["u_v"].append(int(u[0]))
                    cols["u_phi"].append(int(u[1]))
                    cols["reward"].append(0.0)
                    cols["done"].append(False)
                    if commands:
                        known = step[i] not in unknown
                        cols["cmd_a"].append(u[0] if known else np.nan)
                        cols["cmd_b"].append(u[1] if known else np.nan)
    arrays = {
        k: np.asarray(v) if k not in ("log", "observer", "event") else v for k, v in cols.items()
    }
    for k in ("u_v", "u_phi"):
        arrays[k] = arrays[k].astype(np.int8)
    table = columns_to_table(arrays, schema)
    return table.replace_schema_metadata(schema.metadata) if schema.metadata else table


def write(table, path: Path, row_group: int = 16) -> Path:
    pq.write_table(table, path, row_group_size=row_group)
    return path


def in_memory(paths, targets, model_inputs):
    loaded = identify_stage.read_tables([(p, str(p)) for p in paths])
    return feature_series(loaded, targets, True, model_inputs, strict=True)


def streamed(paths, targets, model_inputs, chunk_rows, search=SEARCH, **kw):
    named = [(p, str(p)) for p in paths]
    return stream_features(
        named, targets, model_inputs, search_carry(search), chunk_rows=chunk_rows, **kw
    )


def fit(series, search=SEARCH):
    return CVASearch(**search.get_params()).fit(
        series.u, series.y, series.episodes, input_names=series.inputs, output_names=series.outputs
    )


def assert_same_search(a: CVASearch, b: CVASearch):
    """The same search and model, to rounding (a mean that is 0 in one may be 1e-18 in the
    other: the sums over chunks are added in another order)."""
    assert (a.best_l_, a.best_n_, a.stop_reason_) == (b.best_l_, b.best_n_, b.stop_reason_)
    for name in ("A_", "B_", "C_", "D_", "R_", "state_projection_", "past_mean_"):
        np.testing.assert_allclose(getattr(a.best_, name), getattr(b.best_, name), atol=1e-10)
    for name in ("input_mean_", "input_scale_", "output_mean_", "output_scale_"):
        np.testing.assert_allclose(
            getattr(a.best_, name), getattr(b.best_, name), rtol=1e-12, atol=1e-14
        )
    for name in ("n_windows_", "n_windows_dropped_", "n_samples_"):
        assert getattr(a.best_, name) == getattr(b.best_, name)
    assert [(r["l"], r["n"], r["n_windows"], r["n_windows_dropped"]) for r in a.table_] == [
        (r["l"], r["n"], r["n_windows"], r["n_windows_dropped"]) for r in b.table_
    ]
    np.testing.assert_allclose(
        [r["aic"] for r in a.table_], [r["aic"] for r in b.table_], rtol=1e-10, atol=1e-8
    )


def assert_same_series_models(ref, got, search=SEARCH):
    assert [(s.observer, s.target, s.inputs, s.outputs, s.dropped) for s in ref] == [
        (s.observer, s.target, s.inputs, s.outputs, s.dropped) for s in got
    ]
    for a, b in zip(ref, got, strict=True):
        assert b.n_rows == a.u.shape[0]
        assert_same_search(fit(a, search), CVASearch(**search.get_params()).fit_data(b))


TARGETS = {"shooter": ["ball", "goal"], "passer": ["shooter"]}
INPUTS = ("u_v", "u_phi", "u_turn")


@pytest.fixture(scope="module")
def own(tmp_path_factory):
    root = tmp_path_factory.mktemp("own")
    return write(feature_table(), root / "a.parquet", 64), write(
        feature_table(seed=3, gaps=(4,)), root / "b.parquet", 50
    )


@pytest.mark.parametrize("chunk_rows", [9, 37, 1000])
def test_every_chunk_size_gives_the_in_memory_models(own, chunk_rows):
    """Interleaved observers, two files, logs, episodes, step gaps and hidden targets; a
    u_turn input (from the soccer command) beside u_v and u_phi."""
    ref = in_memory(list(own), TARGETS, INPUTS)
    got = streamed(list(own), TARGETS, INPUTS, chunk_rows)
    assert_same_series_models(ref, got)


def test_carried_rows_far_back_in_the_file(own, tmp_path, monkeypatch):
    """Each episode's shooter rows, then its passer rows: a chunk's carried rows lie before
    the other observer's, read as row ranges of their own (RANGE_GAP 3: one per row)."""
    from vslearn.sysid import feature_stream

    monkeypatch.setattr(feature_stream, "RANGE_GAP", 3)
    table = pq.read_table(own[0])
    block = np.array(
        [
            f"{a}/{b}"
            for a, b in zip(table["log"].to_pylist(), table["episode"].to_pylist(), strict=True)
        ]
    )
    observer = np.array(table["observer"].to_pylist())
    order = np.lexsort((np.arange(table.num_rows), observer == "passer", block))
    path = write(table.take(order), tmp_path / "blocks.parquet")
    assert_same_series_models(
        in_memory([own[0]], TARGETS, INPUTS), streamed([path], TARGETS, INPUTS, 11)
    )


def test_unknown_inputs_and_every_target_seen_often_enough(tmp_path):
    """Declared command columns with NaN steps: the observers are foreign, so every target
    seen in enough frames is modelled (none named), and an unknown input breaks the runs."""
    path = write(feature_table(commands=True), tmp_path / "c.parquet", 20)
    ref = in_memory([path], None, tuple(COMMANDS))
    got = streamed([path], None, tuple(COMMANDS), 11)
    assert len(ref) == 6
    assert_same_series_models(ref, got)


def test_a_dropped_constant_column_is_dropped_the_same(tmp_path):
    table = feature_table()
    col = table.column("ball_r").to_numpy(zero_copy_only=False)
    table = table.set_column(
        table.column_names.index("ball_r"), "ball_r", pa.array(np.where(np.isnan(col), np.nan, 6.0))
    )
    path = write(table, tmp_path / "k.parquet")
    ref = in_memory([path], {"shooter": ["ball"]}, INPUTS)
    got = streamed([path], {"shooter": ["ball"]}, INPUTS, 9)
    assert got[0].dropped == ["ball_r"]
    assert_same_series_models(ref, got)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    chunk_rows=st.integers(5, 120),
    row_group=st.integers(8, 60),
    gaps=st.sets(st.integers(0, 39), max_size=6),
    hidden_every=st.integers(2, 30),
    unknown=st.sets(st.integers(0, 39), max_size=4),
    horizon=st.sampled_from([(1, 1), (2, 3), (3, 3)]),
)
def test_streamed_window_statistics_equal_the_in_memory_ones(
    chunk_rows, row_group, gaps, hidden_every, unknown, horizon
):
    table = feature_table(40, 1, True, tuple(gaps), hidden_every, tuple(unknown))
    targets = {"*": ["ball"]}
    with tempfile.TemporaryDirectory() as tmp:
        path = write(table, Path(tmp) / "h.parquet", row_group)
        (ref,) = [s for s in in_memory([path], targets, tuple(COMMANDS)) if s.observer == "passer"]
        got = streamed([path], targets, tuple(COMMANDS), chunk_rows, CVASearch(ls=[3], k=3))
        got = [s for s in got if s.observer == "passer"][0]
        l, k = horizon  # noqa: E741
        want = prepare(ref.u, ref.y, ref.episodes).window_stats(l, k)
        have = got.window_stats(l, k)
    assert (have.used, have.possible) == (want.used, want.possible)
    np.testing.assert_allclose(have.total, want.total, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(have.gram, want.gram, rtol=1e-9, atol=1e-9)


def test_rows_out_of_order_are_read_into_memory(own, tmp_path):
    a, _ = own
    table = pq.read_table(a)
    shuffled = table.take(np.random.default_rng(0).permutation(table.num_rows))
    path = write(shuffled, tmp_path / "s.parquet")
    assert streamed([path], TARGETS, INPUTS, 16) is None
    # the in-memory path sorts the rows: the model of the ordered table
    ref = in_memory([a], TARGETS, INPUTS)
    assert_same_series_models(
        in_memory([path], TARGETS, INPUTS), streamed([a], TARGETS, INPUTS, 16)
    )
    assert [s.target for s in ref] == ["ball", "goal", "shooter"]


# ------------------------------------------------------------------------------ the CLI


def _identify(cli, path, out, *extra):
    code, stdout, stderr = cli(
        "identify",
        path,
        "--out",
        out,
        "--lmax",
        "3",
        "--json",
        "--targets",
        "shooter:ball,goal",
        *extra,
    )
    assert code == 0, stderr
    return stderr


def test_cli_streams_the_table_and_falls_back_on_an_unordered_one(cli, own, tmp_path, monkeypatch):
    monkeypatch.delenv("VSLEARN_QUIET", raising=False)
    monkeypatch.setattr(identify_stage, "STREAM_CHUNK_ROWS", 13)
    a, _ = own
    table = pq.read_table(a)
    shuffled = write(
        table.take(np.random.default_rng(1).permutation(table.num_rows)), tmp_path / "s.parquet"
    )
    err = _identify(cli, a, tmp_path / "streamed", "--workers", "2")
    assert "rows read in chunks" in err and "not in (log, episode, step) order" not in err
    err = _identify(cli, shuffled, tmp_path / "memory")
    assert (
        "identify: the rows of observer shooter are not in (log, episode, step) order: the "
        "tables are read into memory (sort them to read them out of core)"
    ) in err
    for name in ("shooter_ball.json", "shooter_goal.json"):
        got = json.loads((tmp_path / "streamed" / name).read_text())
        ref = json.loads((tmp_path / "memory" / name).read_text())
        assert (got["l"], got["n"], got["n_windows"], got["n_windows_dropped"]) == (
            ref["l"],
            ref["n"],
            ref["n_windows"],
            ref["n_windows_dropped"],
        )
        for key in ("A", "B", "C", "D", "state_projection", "output_scale", "aic", "log_det_R"):
            np.testing.assert_allclose(got[key], ref[key], rtol=1e-9, atol=1e-10)


def test_cli_bad_values_in_a_later_chunk_are_one_line(cli, own, tmp_path, monkeypatch):
    monkeypatch.setattr(identify_stage, "STREAM_CHUNK_ROWS", 13)
    a, _ = own
    table = pq.read_table(a)
    values = table.column("ball_cx").to_numpy(zero_copy_only=False).copy()
    values[300] = np.inf
    bad = write(
        table.set_column(table.column_names.index("ball_cx"), "ball_cx", pa.array(values)),
        tmp_path / "i.parquet",
    )
    code, _, stderr = cli("identify", bad, "--out", tmp_path / "o")
    assert code == 2
    assert stderr.strip().splitlines() == [
        f"vslearn: error: {bad}: column ball_cx: 1 infinite value(s), expected finite numbers "
        "(NaN where not visible)"
    ]
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------------------ CSV (generic)


def _generic_table(rows=400, seed=0):
    system = random_system(2, 1, 2, seed, eigenvalues=[0.7, -0.4])
    u, y = simulate_system(system, rows, seed + 1, state_noise=0.2, output_noise=0.2)
    y[[50, 51, 200]] = np.nan
    return pa.table({"u1": u[:, 0], "y1": y[:, 0], "y2": y[:, 1], "ep": np.arange(rows) // 130})


def _generic(cli, path, out):
    args = ["identify", path, "--inputs", "u1", "--outputs", "y1,y2", "--episode-column", "ep"]
    code, _, stderr = cli(*args, "--out", out, "--lmax", "3", "--json")
    assert code == 0, stderr
    return json.loads((out / "model.json").read_text()), stderr


def _in_memory_generic(path):
    from vslearn.sysid.series import load_generic

    s = load_generic([path], ["u1"], ["y1", "y2"], "ep", "m")
    return CVASearch(lmax=3).fit(s.u, s.y, s.episodes, input_names=s.inputs, output_names=s.outputs)


def test_cli_csv_is_streamed_block_by_block_with_the_in_memory_model(cli, tmp_path, monkeypatch):
    """Blocks of 1 kB (a few dozen rows each) and chunks of 17 rows: the CSV's model is
    the one of the whole file read into memory."""
    import pyarrow.csv as pcsv

    from vslearn.sysid import csv_stream

    monkeypatch.delenv("VSLEARN_QUIET", raising=False)
    monkeypatch.setattr(csv_stream, "BLOCK_BYTES", 1024)
    monkeypatch.setattr(identify_stage, "STREAM_CHUNK_ROWS", 17)
    path = tmp_path / "s.csv"
    pcsv.write_csv(_generic_table(), path)
    got, stderr = _generic(cli, path, tmp_path / "o")
    assert f"identify: {path}: copied into a Parquet file, block by block" in stderr
    assert "chunk(s)" in stderr and "read into memory" not in stderr
    ref = _in_memory_generic(path)
    assert (got["l"], got["n"]) == (ref.best_l_, ref.best_n_)
    assert (got["n_windows"], got["n_windows_dropped"]) == (
        ref.best_.n_windows_,
        ref.best_.n_windows_dropped_,
    )
    for key, attr in (("A", "A_"), ("C", "C_"), ("output_scale", "output_scale_")):
        np.testing.assert_allclose(got[key], getattr(ref.best_, attr), rtol=1e-9, atol=1e-10)


def test_cli_csv_the_streaming_reader_cannot_convert_is_read_into_memory(
    cli, tmp_path, monkeypatch
):
    """An episode column of integers that turns to text after the first block: the
    streaming reader refuses it, the in-memory one reads the column as text; same model."""
    from vslearn.sysid import csv_stream

    monkeypatch.delenv("VSLEARN_QUIET", raising=False)
    monkeypatch.setattr(csv_stream, "BLOCK_BYTES", 1024)
    table = _generic_table()
    labels = [str(v) for v in table.column("ep").to_pylist()]
    labels[-130:] = ["last"] * 130
    path = tmp_path / "t.csv"
    import pyarrow.csv as pcsv

    pcsv.write_csv(table.set_column(3, "ep", pa.array(labels)), path)
    got, stderr = _generic(cli, path, tmp_path / "o")
    assert f"identify: {path}: read into memory (the CSV cannot be streamed)" in stderr
    ref = _in_memory_generic(path)
    assert (got["l"], got["n"], got["n_windows"]) == (
        ref.best_l_,
        ref.best_n_,
        ref.best_.n_windows_,
    )
    np.testing.assert_allclose(got["A"], ref.best_.A_, rtol=1e-12, atol=1e-12)


def test_cli_csv_errors_name_the_csv(cli, tmp_path):
    import pyarrow.csv as pcsv

    table = _generic_table()
    path = tmp_path / "k.csv"
    pcsv.write_csv(table.set_column(2, "y2", pa.array(np.full(table.num_rows, 2.5))), path)
    args = ["identify", path, "--inputs", "u1", "--outputs", "y1,y2", "--out", tmp_path / "o"]
    code, _, stderr = cli(*args)
    assert code == 2
    assert stderr.strip().splitlines() == [
        f"vslearn: error: {path}: output column 'y2' is constant"
    ]
    assert not (tmp_path / "o").exists()


def test_cli_logs_are_extracted_into_a_table_that_is_streamed(cli, tmp_path, monkeypatch):
    """extract writes each observer's rows in order: the logs' table is read out of core,
    with the models of the whole table read into memory."""
    code, _, stderr = cli(
        "collect", "--out", tmp_path / "logs", "--episodes", "3", "--no-images", "--seed", "4"
    )
    assert code == 0, stderr
    monkeypatch.delenv("VSLEARN_QUIET", raising=False)
    args = ["--targets", "shooter:ball;passer:ball", "--lmax", "2", "--workers", "1"]
    code, _, memory = cli("identify", tmp_path / "logs", "--out", tmp_path / "m", *args)
    assert code == 0, memory
    assert "read in chunks" not in memory
    monkeypatch.setattr(identify_stage, "STREAM_CHUNK_ROWS", 40)
    code, _, stderr = cli("identify", tmp_path / "logs", "--out", tmp_path / "s", *args)
    assert code == 0, stderr
    assert "rows read in chunks" in stderr and "read into memory" not in stderr
    for name in ("shooter_ball.json", "passer_ball.json"):
        got = json.loads((tmp_path / "s" / name).read_text())
        ref = json.loads((tmp_path / "m" / name).read_text())
        assert (got["l"], got["n"], got["n_windows"]) == (ref["l"], ref["n"], ref["n_windows"])
        np.testing.assert_allclose(got["A"], ref["A"], rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(got["C"], ref["C"], rtol=1e-9, atol=1e-10)
