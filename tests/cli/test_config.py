"""Settings from --config TOML files and the command line; the grouped help."""

from __future__ import annotations

import re

import pytest

from vslearn.config import load_config
from vslearn.errors import BadInput, VslearnError
from vslearn.rl.config import TrainConfig
from vslearn.sysid.config import IdentifyConfig


def test_a_config_file_fills_settings_and_the_command_line_overrides_it(tmp_path):
    path = tmp_path / "vslearn.toml"
    path.write_text(
        "[train]\nrole = 'shooter'\nlearner = 'paper'\nepisodes = 40\nbins = '3,4'\neval_episodes = 7\n"
        "[train.schedule]\ngamma = 0.9\n"
        "[identify.search]\nlmax = 4\n"
    )
    config = load_config(TrainConfig, path, {("episodes",): 12, ("schedule", "epsilon0"): 0.1})
    assert (config.role, config.episodes, config.bins, config.eval_episodes) == (
        "shooter",
        12,
        [3, 4],
        7,
    )
    assert (config.schedule.gamma, config.schedule.epsilon0, config.schedule.shaping) == (
        0.9,
        0.1,
        0.3,
    )
    ident = load_config(IdentifyConfig, path)
    # model_inputs None: the table's inputs (its cmd_ columns, else u_v, u_phi)
    assert (ident.search.lmax, ident.search.nmax, ident.model_inputs) == (4, 10, None)


def test_the_defaults_are_the_same_from_the_library_and_from_an_empty_command_line():
    assert load_config(TrainConfig, None, {("role",): "passer"}) == TrainConfig(role="passer")


@pytest.mark.parametrize(
    "text, message",
    [
        ("[train]\nrole = 'passer'\nbogus = 1\n", "unknown setting"),
        ("[train]\nrole = 'passer'\nepisodes = 0\n", "--episodes must be >= 1"),
        ("[train\n", "not a readable TOML file"),
        ("[train]\nrole = 'passer'\nschedule = 3\n", "must be a table"),
    ],
)
def test_a_bad_config_file_is_one_line_naming_the_file(tmp_path, cli, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises((BadInput, VslearnError), match=message):
        load_config(TrainConfig, path)
    code, out, err = cli("train", "--models", tmp_path, "--out", tmp_path / "p", "--config", path)
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1 and message in err


def test_train_help_shows_at_most_ten_options_outside_the_advanced_panels(cli, monkeypatch):
    monkeypatch.setenv("COLUMNS", "200")
    code, out, _ = cli("train", "--help")
    assert code == 0
    panels = re.split(r"╭─ ", out)[1:]
    outside = 0
    for panel in panels:
        name = panel.split(" ─")[0]
        flags = re.findall(r"^│\s+(?:\*\s+)?(--[\w-]+)", panel, flags=re.M)
        if not name.startswith("Advanced") and name != "Options":  # Options: --help alone
            outside += len(flags)
        if name == "Options":
            assert flags == ["--help"]
    assert 0 < outside <= 10
    flat = re.sub(r"[\s│]+", " ", out)
    assert re.search(r"--area-min-spread .*?\[default: 0\.5\]", flat)
