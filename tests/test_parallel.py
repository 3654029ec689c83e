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


def _refuse_odd(item):
    from vslearn.errors import BadInput

    if item % 2:
        raise BadInput(f"logs/{item}.mcap", "corrupted: CRC mismatch")
    return item


def test_bad_input_raised_in_a_worker_process_reaches_the_caller_whole():
    from vslearn.errors import BadInput

    with pytest.raises(BadInput) as exc:
        get_executor("local", workers=2).map(_refuse_odd, [0, 1, 2], "checking")
    assert (exc.value.path, exc.value.problem) == ("logs/1.mcap", "corrupted: CRC mismatch")
    assert str(exc.value) == "logs/1.mcap: corrupted: CRC mismatch"
