"""``identify --validate`` out of core (vslearn.sysid.validate_stream, validate_tables): the
held-out tables read chunk by chunk, each model's predictor and free run carried across
chunk boundaries, give the in-memory validation.json (to rounding) and plot the same
first rows, in generic mode (Parquet, CSV) and features mode (episodes spanning several
chunks, step gaps, invisible targets, unknown inputs)."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pcsv
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.helpers.rl import identify_models
from tests.stages.test_identify_streamed_features import COMMANDS, feature_table, write
from vslearn.stages import identify as identify_stage
from vslearn.sysid import CVASearch
from vslearn.sysid.cva import CVA
from vslearn.sysid.series import feature_series, load_generic, targets_of
from vslearn.sysid.synthetic import random_system, simulate_system
from vslearn.sysid.validate import validate
from vslearn.sysid.validate_stream import ErrorMoments, StreamedValidation

SEARCH = CVASearch(lmax=3, nmax=3)
REPORT = ("one_step_fit", "one_step_nrmse", "free_run_fit", "free_run_nrmse")


def generic_table(rows: int = 600, seed: int = 0, labels=(5, 7, 2)) -> pa.Table:
    """u1, u2 -> y1, y2 in three episodes (labels 5, 5, 7, 7, 2, ...), a few unknown rows."""
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(rows, 2))
    _, y = simulate_system(
        random_system(2, 2, 2, 3, eigenvalues=[0.8, -0.4]), rows, seed, 0.2, 0.2, u=u
    )
    y[rng.choice(rows, 8, replace=False), 1] = np.nan
    u[rng.choice(rows, 3, replace=False), 0] = np.nan
    ep = np.repeat(labels, -(-rows // 3))[:rows]
    return pa.table({"u1": u[:, 0], "u2": u[:, 1], "y1": y[:, 0], "y2": y[:, 1], "ep": ep})


def assert_same_report(got: dict, want: dict):
    for key in REPORT:
        np.testing.assert_allclose(got[key], want[key], rtol=1e-9, atol=1e-12)
    for key in ("outputs", "n_rows", "n_predicted", "observer", "target", "source"):
        assert got[key] == want[key], key


def in_memory_reports(models: list[dict], series_of) -> list[dict]:
    """What --validate computed before it streamed: the whole series, validate()."""
    out = []
    for model in models:
        s = series_of[model["observer"], model["target"]]
        cu = [s.inputs.index(c) for c in model["inputs"]]
        cy = [s.outputs.index(c) for c in model["outputs"]]
        report, one, free = validate(CVA.from_dict(model), s.u[:, cu], s.y[:, cy], s.episodes)
        report.update({"observer": model["observer"], "target": model["target"]})
        report.update({"source": s.source, "_arrays": (s.y[:, cy][:2000], one[:2000], free[:2000])})
        out.append(report)
    return out


@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
def test_generic_streamed_validation_equals_in_memory(tmp_path, monkeypatch, suffix):
    monkeypatch.setattr(identify_stage, "STREAM_CHUNK_ROWS", 37)
    train = tmp_path / "train.parquet"
    pq.write_table(generic_table(900, 1), train, row_group_size=40)
    # each file its own run, though the second starts with the label the first ends with
    held = [tmp_path / f"held{i}{suffix}" for i in (0, 1)]
    for path, table in zip(
        held, (generic_table(600, 2), generic_table(130, 4, (2, 2, 9))), strict=True
    ):
        if suffix == ".csv":
            pcsv.write_csv(table, path)
        else:
            pq.write_table(table, path, row_group_size=30)
    config = dict(input_columns=["u1", "u2"], output_columns=["y1", "y2"], episode_column="ep")
    out = tmp_path / "out"
    identify_models([train], out, SEARCH, validate=held, **config)
    model = json.loads((out / "model.json").read_text())
    (got,) = json.loads((out / "validation.json").read_text())["models"]
    series = load_generic(held, ["u1", "u2"], ["y1", "y2"], "ep", model["target"])
    (want,) = in_memory_reports([model], {(None, model["target"]): series})
    assert got["n_rows"] == 730 and got["n_predicted"] > 500
    assert_same_report(got, want)
    assert (out / "model_validation.png").stat().st_size > 0


def feature_config():
    return dict(
        targets={"shooter": ["ball", "goal"], "passer": ["ball"]}, model_inputs=list(COMMANDS)
    )


def streamed_features(monkeypatch) -> list:
    """The results of validate_features, recorded (None: validated in memory)."""
    from vslearn.sysid import validate_tables

    seen = []
    real = validate_tables.validate_features

    def spy(*args):
        seen.append(real(*args))
        return seen[-1]

    monkeypatch.setattr(validate_tables, "validate_features", spy)
    return seen


def test_feature_streamed_validation_equals_in_memory(tmp_path, monkeypatch):
    """Two observers interleaved, two logs of two episodes (each of many chunks), step
    gaps, a hidden ball and goal, unknown commands; two held-out files."""
    train = write(feature_table(60, 0, True), tmp_path / "train.parquet", 30)
    held = [
        write(feature_table(50, 4, True, (9, 30), 7, (12, 13, 40)), tmp_path / "a.parquet", 25),
        write(feature_table(45, 5, True, (3,), 11, (20,)), tmp_path / "b.parquet", 19),
    ]
    monkeypatch.setattr(identify_stage, "STREAM_CHUNK_ROWS", 29)
    seen = streamed_features(monkeypatch)
    out = tmp_path / "out"
    summary = identify_models([train], out, SEARCH, validate=held, **feature_config())
    got = json.loads((out / "validation.json").read_text())["models"]
    models = [
        json.loads((out / identify_stage.model_file_name(m["observer"], m["target"])).read_text())
        for m in summary["models"]
    ]
    loaded = identify_stage.read_tables([(p, str(p)) for p in held])
    series = feature_series(loaded, targets_of(models), False, tuple(COMMANDS))
    want = in_memory_reports(models, {(s.observer, s.target): s for s in series})
    assert len(got) == 3 and len(seen) == 1 and seen[0] is not None
    for g, w in zip(got, want, strict=True):
        assert_same_report(g, w)


def test_the_plot_arrays_are_the_in_memory_first_rows(tmp_path, monkeypatch):
    """run_validation's arrays for the plot: the first rows, as in memory."""
    held = [write(feature_table(50, 4, True, (9, 30), 7, (12, 13, 40)), tmp_path / "a.parquet", 25)]
    train = write(feature_table(60, 0, True), tmp_path / "train.parquet", 30)
    out = tmp_path / "out"
    identify_models([train], out, SEARCH, **feature_config())
    models = [json.loads(p.read_text()) for p in sorted(out.glob("*.json"))]
    config = identify_stage.IdentifyConfig(search=SEARCH, **feature_config())
    monkeypatch.setattr(identify_stage, "STREAM_CHUNK_ROWS", 1 << 30)
    want = identify_stage.run_validation(models, held, config)  # one chunk: in memory
    seen = streamed_features(monkeypatch)
    monkeypatch.setattr(identify_stage, "STREAM_CHUNK_ROWS", 7)
    got = identify_stage.run_validation(models, held, config)
    assert len(seen) == 1 and seen[0] is not None
    for g, w in zip(got, want, strict=True):
        assert_same_report(g, w)
        for a, b in zip(g["_arrays"], w["_arrays"], strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12)


def fitted_model(seed: int = 0) -> CVA:
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(800, 2))
    _, y = simulate_system(
        random_system(2, 2, 3, 1, eigenvalues=[0.8, -0.3]), 800, 1, 0.3, 0.3, u=u
    )
    return CVASearch(lmax=3, nmax=3).fit(u, y, np.repeat(np.arange(4), 200)).best_


MODEL = fitted_model()


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 1 << 16),
    cuts=st.lists(st.integers(1, 399), max_size=12),
    plot_rows=st.integers(0, 450),
)
def test_any_chunking_gives_validate_report_and_first_rows(seed, cuts, plot_rows):
    """Episodes of any length (some shorter than l), unknown inputs and outputs, cut into
    chunks anywhere: validate()'s report and first rows."""
    rng = np.random.default_rng(seed)
    rows = 400
    u = rng.normal(size=(rows, 2))
    y = rng.normal(size=(rows, 3))
    u[rng.random(rows) < 0.02] = np.nan
    y[rng.random((rows, 3)) < 0.05] = np.nan
    episodes = np.cumsum(rng.random(rows) < 0.03)
    want, one, free = validate(MODEL, u, y, episodes)
    breaks = np.r_[True, episodes[1:] != episodes[:-1]]
    run = StreamedValidation(MODEL, plot_rows)
    edges = [0, *sorted(set(cuts)), rows]
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        run.feed(u[a:b], y[a:b], breaks[a:b])
    got = run.report()
    for key in REPORT:
        np.testing.assert_allclose(got[key], want[key], rtol=1e-9, atol=1e-12)
    assert (got["n_rows"], got["n_predicted"]) == (want["n_rows"], want["n_predicted"])
    for a, b in zip(run.plot_arrays(), (y, one, free), strict=True):
        np.testing.assert_allclose(a, b[:plot_rows], rtol=1e-9, atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(
    data=st.lists(
        st.tuples(st.floats(-1e6, 1e6, allow_nan=False), st.floats(-1e6, 1e6, allow_nan=False)),
        min_size=0,
        max_size=60,
    ),
    cuts=st.lists(st.integers(0, 60), max_size=8),
    offset=st.sampled_from([0.0, 1e8]),
)
def test_the_moments_merge_equals_numpy_over_any_split(data, cuts, offset):
    """Chan's merge over any split: numpy's count, mean, variance and squared error (a
    large offset: the merge subtracts no large sums of squares)."""
    arr = np.array(data, dtype=float).reshape(-1, 2)
    y, y_hat = arr[:, :1] + offset, arr[:, 1:] + offset
    edges = [0, *sorted(c for c in set(cuts) if c < len(arr)), len(arr)]
    total = ErrorMoments.empty(1)
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        total = total.merge(ErrorMoments.of(y[a:b], y_hat[a:b]))
    assert total.n[0] == len(arr)
    if len(arr):
        scale = max(1.0, float(np.abs(y - offset).max()))
        np.testing.assert_allclose(total.mean, y.mean(axis=0), rtol=1e-12, atol=1e-9 * scale)
        np.testing.assert_allclose(
            total.m2, len(arr) * y.var(axis=0), rtol=1e-8, atol=1e-12 * len(arr) * scale**2
        )
        np.testing.assert_allclose(total.sse, ((y - y_hat) ** 2).sum(axis=0), rtol=1e-12)


def test_cli_validate_out_of_core(cli, tmp_path, monkeypatch):
    """Through the CLI, two held-out Parquet files in chunks, no episode column (each file
    its own run): the in-memory report; a missing file: one line, exit code 2."""
    monkeypatch.setattr(identify_stage, "STREAM_CHUNK_ROWS", 50)
    train, a, b = (tmp_path / f"{n}.parquet" for n in ("train", "a", "b"))
    pq.write_table(generic_table(900, 1), train, row_group_size=50)
    pq.write_table(generic_table(500, 3), a, row_group_size=25)
    pq.write_table(generic_table(120, 5), b, row_group_size=25)
    out = tmp_path / "out"
    args = ["--inputs", "u1,u2", "--outputs", "y1,y2", "--lmax", "3", "--out", out]
    code, _, stderr = cli("identify", train, *args, "--validate", a, "--validate", b)
    assert code == 0, stderr
    model = json.loads((out / "model.json").read_text())
    (got,) = json.loads((out / "validation.json").read_text())["models"]
    series = load_generic([a, b], ["u1", "u2"], ["y1", "y2"], None, model["target"])
    (want,) = in_memory_reports([model], {(None, model["target"]): series})
    assert_same_report(got, want)
    missing = tmp_path / "no.parquet"
    code, _, stderr = cli("identify", train, *args, "--validate", missing)
    assert code == 2 and stderr.strip() == f"vslearn: error: {missing}: no such file"


def test_rows_out_of_order_or_a_missing_observer_as_in_memory(tmp_path, monkeypatch):
    """Rows out of (log, episode, step) order: validated in memory, the same report; an
    observer the held-out tables lack: the in-memory message."""
    from vslearn.errors import BadInput

    train = write(feature_table(60, 0, True), tmp_path / "train.parquet", 30)
    out = tmp_path / "out"
    identify_models([train], out, SEARCH, **feature_config())
    models = [json.loads(p.read_text()) for p in sorted(out.glob("*.json"))]
    config = identify_stage.IdentifyConfig(search=SEARCH, **feature_config())
    table = feature_table(50, 4, True, (9, 30), 7, (12, 13, 40))
    held = [write(table, tmp_path / "a.parquet", 25)]
    shuffled = [write(table.take(np.arange(table.num_rows)[::-1]), tmp_path / "r.parquet", 25)]
    monkeypatch.setattr(identify_stage, "STREAM_CHUNK_ROWS", 1 << 30)
    want = identify_stage.run_validation(models, held, config)
    seen = streamed_features(monkeypatch)
    monkeypatch.setattr(identify_stage, "STREAM_CHUNK_ROWS", 11)
    got = identify_stage.run_validation(models, shuffled, config)
    assert seen == [None]
    for g, w in zip(got, want, strict=True):
        assert_same_report(g, {**w, "source": str(shuffled[0])})
    passer = table.filter(pc.equal(table.column("observer"), "passer"))
    only = [write(passer, tmp_path / "p.parquet", 25)]
    with pytest.raises(BadInput, match="no shooter/ball data to validate on"):
        identify_stage.run_validation(models, only, config)
