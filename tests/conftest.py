"""Fixtures shared across the folders: the CLI runner, the real data in ../shared/data, and a
folder of synthetic role models."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("VSLEARN_QUIET", "1")

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture
def cli(capsys):
    """Run the vslearn CLI in-process: returns (exit code, stdout, stderr)."""
    from vslearn.cli import run

    def _run(*args: str):
        capsys.readouterr()
        code = run([str(a) for a in args])
        out, err = capsys.readouterr()
        return code, out, err

    return _run


@pytest.fixture
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.fail(f"the shared real data is missing at {SHARED_DATA}")
    return SHARED_DATA


@pytest.fixture
def models(tmp_path):
    """A model folder with every model the passer (l = 2) and the shooter (l = 1) read."""
    from tests.helpers.rl import write_role_models

    folder = tmp_path / "models"
    write_role_models(folder, "passer", l=2)
    write_role_models(folder, "shooter", l=1)
    return folder
