"""Fixtures shared across the folders: the CLI runner, the real recordings in tests/data, and a
folder of synthetic role models."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("VSLEARN_QUIET", "1")

#: real recordings shipped with the tests (tests/data/README.md: sources and licences)
DATA = Path(__file__).resolve().parent / "data"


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
def real_data() -> Path:
    """The folder of real recordings (robocup-msl/, rosbag1/)."""
    return DATA


@pytest.fixture
def models(tmp_path):
    """A model folder with every model the passer (l = 2) and the shooter (l = 1) read."""
    from tests.helpers.rl import write_role_models

    folder = tmp_path / "models"
    write_role_models(folder, "passer", l=2)
    write_role_models(folder, "shooter", l=1)
    return folder
