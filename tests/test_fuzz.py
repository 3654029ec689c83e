"""Fuzz of the readers: a damaged MCAP, feature table, model or policy is read as exactly the
original or refused with exit 2 and one line naming the file; never changed data, exit 1 or a
hang (benchmarks/fuzz_readers.py runs 10,000 cases)."""

from __future__ import annotations

import pytest

from tests.helpers.mutations import OK, TARGETS, mutate, run_cases

CASES = 60


@pytest.mark.parametrize("target", sorted(TARGETS))
def test_damaged_files_are_read_unchanged_or_refused(target, tmp_path):
    findings, counts = run_cases(target, tmp_path, CASES, seed=1)
    assert sum(counts.values()) == CASES
    assert not findings, "\n".join(
        f"{c.kind} #{c.index}: {c.outcome}: {c.detail}" for c in findings
    )
    assert counts["refused"] > 0  # the damage is real: some of it must be caught


def test_mutations_are_seeded_and_change_the_bytes():
    import numpy as np

    data = bytes(range(256)) * 4
    a = [mutate(data, np.random.default_rng(5)) for _ in range(3)]
    b = [mutate(data, np.random.default_rng(5)) for _ in range(3)]
    assert a == b
    rng = np.random.default_rng(0)
    changed = [mutate(data, rng)[1] != data for _ in range(200)]
    assert sum(changed) >= 190  # only a flip of a byte back or an empty zeroing can be a no-op
    assert set(OK) == {"same", "refused"}
