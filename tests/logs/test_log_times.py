"""Readers do not depend on log times starting at 0: the same episodes logged from 1970 and
from the default start extract to the same table but for ``t``."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq

from vslearn.stages.collect import DEFAULT_START, start_time_ns


def test_extract_gives_the_same_rows_whatever_the_start_time(cli, tmp_path):
    tables = {}
    for name, start in (("zero", "1970-01-01T00:00:00Z"), ("default", DEFAULT_START)):
        logs, out = tmp_path / name, tmp_path / f"{name}.parquet"
        code, _, err = cli(
            "collect", "--out", logs, "--episodes", "2", "--steps", "15", "--seed", "1",
            "--no-images", "--workers", "1", "--start-time", start,
        )  # fmt: skip
        assert code == 0, err
        code, _, err = cli("extract", logs, "--source", "features", "--out", out, "--workers", "1")
        assert code == 0, err
        tables[name] = pq.read_table(out)
    zero, default = tables["zero"], tables["default"]
    assert zero.num_rows == default.num_rows > 0
    for column in zero.column_names:
        if column in ("t", "log"):
            continue
        a, b = (t.column(column).to_numpy(zero_copy_only=False) for t in (zero, default))
        if a.dtype.kind == "f":
            assert np.array_equal(a, b, equal_nan=True), column
        else:
            assert list(a) == list(b), column
    shift = start_time_ns(DEFAULT_START) / 1e9
    episode_length = (15 + 1) * 0.1
    expected = zero.column("t").to_numpy() + shift
    episodes = zero.column("episode").to_numpy()
    np.testing.assert_allclose(default.column("t").to_numpy(), expected, atol=1e-6)
    assert zero.column("t").to_numpy()[episodes == 1].min() == episode_length
