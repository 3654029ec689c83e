"""Local and Dask executors return the same results in input order."""

from __future__ import annotations

import pytest

from vslearn.errors import VslearnError
from vslearn.parallel import get_executor


def _square_plus_seed(item):
    import numpy as np

    seed, x = item
    return x * x + float(np.random.default_rng(seed).random())


TASKS = [(i, i) for i in range(12)]


def test_local_executor_in_order():
    with get_executor("local", workers=2) as ex:
        results = ex.map(_square_plus_seed, TASKS)
    with get_executor("local", workers=1) as ex:
        serial = ex.map(_square_plus_seed, TASKS)
    assert results == serial
    assert [int(r) for r in results] == [i * i for i in range(12)]


def test_dask_executor_matches_local():
    pytest.importorskip("dask.distributed")
    with get_executor("local", workers=1) as ex:
        local = ex.map(_square_plus_seed, TASKS)
    with get_executor("dask", workers=2) as ex:
        assert len(ex.client.scheduler_info()["workers"]) == 2
        dask_results = ex.map(_square_plus_seed, TASKS)
    assert dask_results == local


def test_bad_executor_choices():
    with pytest.raises(VslearnError, match="unknown executor"):
        get_executor("threads")
    with pytest.raises(VslearnError, match="--scheduler goes with --executor dask"):
        get_executor("local", scheduler="tcp://127.0.0.1:1")


def test_bad_input_survives_the_trip_back_from_a_worker():
    import pickle

    from vslearn.errors import BadInput

    err = pickle.loads(pickle.dumps(BadInput("logs/a.mcap", "corrupted: CRC mismatch")))
    assert isinstance(err, BadInput)
    assert (err.path, err.problem) == ("logs/a.mcap", "corrupted: CRC mismatch")
    assert str(err) == "logs/a.mcap: corrupted: CRC mismatch"
