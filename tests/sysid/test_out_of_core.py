"""Out of core (vslearn.sysid.moments): the search on a Parquet table read in chunks of rows
gives the model of the in-memory path, whatever the chunk size and wherever the chunk
boundaries fall (episode breaks, inside gaps of missing samples)."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.csv as pcsv
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vslearn.parallel import get_executor
from vslearn.sysid import CVASearch
from vslearn.sysid.channels import ChannelMoments
from vslearn.sysid.moments import chunks_of, stream_generic
from vslearn.sysid.series import load_generic, value_changes
from vslearn.sysid.synthetic import random_system, simulate_system
from vslearn.sysid.windows import run_ids, window_stats

INPUTS, OUTPUTS = ["u1"], ["y1", "y2"]


def _table(n_rows, episode_rows, gaps, seed=0, m=1, q=2):
    """Columns of a simulated system: episodes of ``episode_rows`` rows (labels in no
    order), NaN outputs on the rows ``gaps`` (a target out of view)."""
    system = random_system(2, m, q, seed, eigenvalues=[0.7, -0.4])
    u, y = simulate_system(system, n_rows, seed + 1, state_noise=0.2, output_noise=0.2)
    y[list(gaps)] = np.nan
    labels = np.array([7, 2, 9, 4, 5, 1])[np.arange(n_rows) // episode_rows % 6]
    cols = {f"u{j + 1}": u[:, j] for j in range(m)}
    cols.update({f"y{j + 1}": y[:, j] for j in range(q)})
    cols["ep"] = labels
    return pa.table(cols)


def _write(table, path, row_group_size=17):
    pq.write_table(table, path, row_group_size=row_group_size)
    return path


def _in_memory(paths, search, inputs=INPUTS, outputs=OUTPUTS, episode="ep"):
    s = load_generic(paths, inputs, outputs, episode, "m")
    return search.fit(s.u, s.y, s.episodes, input_names=inputs, output_names=outputs)


def _streamed(paths, search, chunk_rows, inputs=INPUTS, outputs=OUTPUTS, episode="ep", **kw):
    data = stream_generic(paths, inputs, outputs, episode, "m", chunk_rows=chunk_rows, **kw)
    return CVASearch(**search.get_params()).fit_data(data)


def assert_same_search(a: CVASearch, b: CVASearch):
    assert (a.best_l_, a.best_n_) == (b.best_l_, b.best_n_)
    assert a.stop_reason_ == b.stop_reason_
    for name in ("A_", "B_", "C_", "D_", "R_", "state_projection_", "past_mean_"):
        np.testing.assert_allclose(getattr(a.best_, name), getattr(b.best_, name), atol=1e-9)
    for name in ("input_mean_", "input_scale_", "output_mean_", "output_scale_"):
        np.testing.assert_allclose(getattr(a.best_, name), getattr(b.best_, name), rtol=1e-12)
    assert a.best_.n_windows_ == b.best_.n_windows_
    assert a.best_.n_windows_dropped_ == b.best_.n_windows_dropped_
    assert a.best_.n_samples_ == b.best_.n_samples_
    assert a.best_.info_ == pytest.approx(b.best_.info_)
    assert [(r["l"], r["n"], r["n_windows"], r["n_windows_dropped"]) for r in a.table_] == [
        (r["l"], r["n"], r["n_windows"], r["n_windows_dropped"]) for r in b.table_
    ]
    np.testing.assert_allclose(
        [r["aic"] for r in a.table_], [r["aic"] for r in b.table_], rtol=1e-9, atol=1e-7
    )


def _small(path, row_group_size=17):
    """150 rows, episodes of 50, a gap of 4 rows across row 60 and single missing rows."""
    return _write(_table(150, 50, [58, 59, 60, 61, 99, 120]), path, row_group_size)


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    return _small(tmp_path_factory.mktemp("ooc") / "small.parquet")


SEARCH = CVASearch(lmax=2, nmax=3)


@pytest.mark.parametrize(
    "chunk_rows, row_group",
    # chunks of 1-7 rows; row groups of 50: chunk boundaries exactly at the episode
    # breaks; of 60: inside the gap 58..61; 40 of 17: several row groups per chunk
    [(1, 17), (2, 17), (3, 17), (5, 17), (7, 17), (50, 50), (60, 60), (40, 17), (1000, 17)],
)
def test_every_chunk_size_gives_the_in_memory_model(tmp_path, chunk_rows, row_group):
    path = _small(tmp_path / "t.parquet", row_group)
    assert_same_search(_in_memory([path], SEARCH), _streamed([path], SEARCH, chunk_rows))


@settings(max_examples=6, deadline=None)
@given(chunk_rows=st.integers(1, 160))
def test_chunk_size_never_changes_the_model(small, chunk_rows):
    assert_same_search(_in_memory([small], SEARCH), _streamed([small], SEARCH, chunk_rows))


@given(groups=st.lists(st.integers(0, 30), max_size=8), chunk_rows=st.integers(1, 25))
def test_chunks_cover_every_row_once_along_the_row_groups(groups, chunk_rows):
    chunks = chunks_of(None, groups, chunk_rows)
    assert [c.start for c in chunks] == [0, *(c.stop for c in chunks[:-1])][: len(chunks)]
    assert (chunks[-1].stop if chunks else 0) == sum(groups)
    assert all(0 < c.stop - c.start <= chunk_rows for c in chunks)
    for group_start, size in zip(np.cumsum([0, *groups]), groups, strict=False):
        if size <= chunk_rows:  # a row group that fits is read by one chunk
            inside = [c for c in chunks if c.start < group_start + size and c.stop > group_start]
            assert len(inside) <= 1


@settings(max_examples=25, deadline=None)
@given(
    n=st.integers(0, 80),
    cuts=st.lists(st.integers(0, 80), max_size=6),
    missing=st.lists(st.integers(0, 79), max_size=10),
    breaks_at=st.lists(st.integers(1, 79), max_size=4),
    before=st.integers(0, 3),
    after=st.integers(1, 3),
)
def test_window_stats_of_chunks_with_carry_sum_to_the_whole(
    n, cuts, missing, breaks_at, before, after
):
    """The carry-over rule itself: every window counted once, in the chunk of its last row."""
    rng = np.random.default_rng(n)
    x = rng.normal(size=(n, 2))
    valid = np.ones(n, dtype=bool)
    valid[[i for i in missing if i < n]] = False
    x[~valid] = 0.0
    brk = np.zeros(n, dtype=bool)
    brk[:1] = True
    brk[[i for i in breaks_at if i < n]] = True
    whole = window_stats(x, run_ids(valid, brk), brk, before, after)
    bounds = sorted({0, n, *(c for c in cuts if c < n)})
    parts = []
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        first = max(0, a - (before + after - 1))
        b_chunk = brk[first:b].copy()
        b_chunk[0] = True  # the chunk does not know the row before it
        v = valid[first:b]
        parts.append(
            window_stats(x[first:b], run_ids(v, b_chunk), b_chunk, before, after, a - first)
        )
    total = sum(parts[1:], parts[0]) if parts else whole
    assert (total.used, total.possible) == (whole.used, whole.possible)
    np.testing.assert_allclose(total.total, whole.total, atol=1e-9)
    np.testing.assert_allclose(total.gram, whole.gram, atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(
    n=st.integers(0, 40),
    cut=st.integers(0, 40),
    constant=st.floats(-1e6, 1e6, allow_nan=False),
)
def test_channel_moments_merge_like_one_pass(n, cut, constant):
    rng = np.random.default_rng(n)
    x = np.column_stack([rng.normal(size=n) * 3 + 100, np.full(n, constant)])
    cut = min(cut, n)
    merged = ChannelMoments.of(x[:cut]).merge(ChannelMoments.of(x[cut:]))
    whole = ChannelMoments.of(x)
    assert merged.n == whole.n == n
    np.testing.assert_allclose(merged.mean, whole.mean, rtol=1e-12)
    np.testing.assert_allclose(merged.m2, whole.m2, rtol=1e-9, atol=1e-6)
    # a constant column stays constant however the rows are split (no cancellation)
    assert [p.name for p in merged.screen(["a", "c"], "output")] == (["a", "c"] if n < 2 else ["c"])


def test_value_changes_treat_nan_and_null_labels_as_labels():
    got = value_changes(pa.array([1.0, 1.0, np.nan, np.nan, None, None, 2.0]))
    assert got.tolist() == [True, False, True, False, True, False, True]
    assert value_changes(pa.array(["a", "a", "b"]).dictionary_encode()).tolist() == [
        True,
        False,
        True,
    ]


def test_several_files_in_parallel_chunks_are_runs_of_their_own(tmp_path):
    """Four episodes over two files, m = 2 inputs, q = 4 outputs, chunks on two workers."""
    one = _write(_table(400, 100, [130, 131, 250], seed=3, m=2, q=4), tmp_path / "a.parquet")
    two = _write(_table(300, 150, [10, 290], seed=4, m=2, q=4), tmp_path / "b.parquet", 64)
    inputs, outputs = ["u1", "u2"], ["y1", "y2", "y3", "y4"]
    search = CVASearch(lmax=3, nmax=4)
    ref = _in_memory([one, two], search, inputs, outputs)
    with get_executor("local", workers=2) as pool:
        got = _streamed([one, two], search, 90, inputs, outputs, executor=pool)
    assert_same_search(ref, got)


def test_constant_output_is_the_same_bad_input(tmp_path):
    table = _table(100, 100, []).set_column(2, "y2", pa.array(np.full(100, 3.25)))
    path = _write(table, tmp_path / "c.parquet")
    with pytest.raises(Exception) as streamed:
        stream_generic([path], INPUTS, OUTPUTS, "ep", "m", chunk_rows=7)
    with pytest.raises(Exception) as in_memory:
        load_generic([path], INPUTS, OUTPUTS, "ep", "m")
    assert str(streamed.value) == str(in_memory.value)
    assert "'y2' is constant" in str(streamed.value)


def test_an_empty_file_among_others_is_no_chunk(small, tmp_path):
    empty = _write(_table(150, 50, []).slice(0, 0), tmp_path / "empty.parquet")
    ref = _in_memory([small, empty], SEARCH)
    assert_same_search(ref, _streamed([empty, small, empty], SEARCH, 4))


# ------------------------------------------------------------------------------ the CLI


def _identify(cli, path, out, *extra):
    args = ["identify", path, "--inputs", "u1", "--outputs", "y1,y2", "--episode-column", "ep"]
    code, stdout, stderr = cli(*args, "--out", out, "--lmax", "3", "--json", *extra)
    return code, stdout, stderr


def test_cli_parquet_out_of_core_equals_csv_in_memory(cli, tmp_path):
    table = _table(600, 150, [200, 201, 202, 450])
    parquet = _write(table, tmp_path / "d.parquet", row_group_size=50)
    csv = tmp_path / "d.csv"
    pcsv.write_csv(table, csv)
    code, _, stderr = _identify(cli, parquet, tmp_path / "p", "--workers", "2")
    assert code == 0, stderr
    code, _, stderr = _identify(cli, csv, tmp_path / "c")
    assert code == 0, stderr
    a = json.loads((tmp_path / "p" / "model.json").read_text())
    b = json.loads((tmp_path / "c" / "model.json").read_text())
    assert (a["l"], a["n"], a["n_windows"], a["n_windows_dropped"]) == (
        b["l"],
        b["n"],
        b["n_windows"],
        b["n_windows_dropped"],
    )
    for key in ("A", "B", "C", "D", "state_projection", "output_scale", "aic", "log_det_R"):
        np.testing.assert_allclose(a[key], b[key], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(
        [r["aic"] for r in a["search"]], [r["aic"] for r in b["search"]], rtol=1e-9
    )


def test_cli_out_of_core_bad_column_is_one_line(cli, small, tmp_path):
    args = ["identify", small, "--inputs", "u1", "--outputs", "y1,nope", "--out", tmp_path / "o"]
    code, _, stderr = cli(*args)
    assert code == 2
    assert stderr.strip().splitlines() == [
        f"vslearn: error: {small}: unknown column(s) nope (the file has: u1, y1, y2, ep)"
    ]
    assert not (tmp_path / "o").exists()


def test_cli_out_of_core_unreadable_parquet_is_one_line(cli, tmp_path):
    bad = tmp_path / "bad.parquet"
    bad.write_bytes(b"not parquet at all")
    code, _, stderr = cli("identify", bad, "--inputs", "u1", "--outputs", "y1", "--out", tmp_path)
    assert code == 2
    assert len(stderr.strip().splitlines()) == 1
    assert stderr.startswith(f"vslearn: error: {bad}: not a readable Parquet file")
