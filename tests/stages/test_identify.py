"""``vslearn identify``: features mode over a feature table, generic mode, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vslearn.logs.tables import (
    FEATURE_SCHEMA,
    ROLES,
    TARGET_FEATURES,
    columns_to_table,
    write_table_atomic,
)
from vslearn.sysid import load_model
from vslearn.sysid.synthetic import random_system, simulate_system

ORDERS = {"ball": 2, "goal": 1, "robot": 3}
EIGS = {"ball": [0.9, 0.6], "goal": [0.7], "robot": [0.85, -0.5, 0.4]}
STEPS = 400


def systems():
    out = {}
    for i, role in enumerate(ROLES):
        for j, group in enumerate(TARGET_FEATURES):
            q = len(TARGET_FEATURES[group])
            out[role, group] = random_system(
                ORDERS[group], 2, q, 10 * i + j, eigenvalues=EIGS[group]
            )
    return out


def hidden(step: np.ndarray, group: str) -> np.ndarray:
    """A fixed pattern of invisible steps per target."""
    return {"ball": step % 97 == 13, "goal": step % 151 == 40, "robot": (step // 50) % 5 == 4}[
        group
    ]


def feature_table(seed: int, episodes: int = 3):
    """Per observer and episode: random actions, a known linear system per target (pixel-like units)."""
    rng = np.random.default_rng(seed)
    sys_ = systems()
    cols: dict[str, list] = {c: [] for c in FEATURE_SCHEMA.names}
    for role in ROLES:
        for ep in range(episodes):
            u = rng.integers(-1, 2, size=(STEPS, 2)).astype(float)
            step = np.arange(STEPS)
            for group, names in TARGET_FEATURES.items():
                _, y = simulate_system(
                    sys_[role, group], STEPS, int(rng.integers(1 << 30)), 0.3, 0.3, u=u
                )
                y = 20.0 * y + 80.0
                vis = ~hidden(step, group)
                y[~vis] = np.nan
                for k, c in enumerate(names):
                    cols[c].append(y[:, k])
                cols[f"{group}_visible"].append(vis)
            cols["log"] += ["run0"] * STEPS
            cols["observer"] += [role] * STEPS
            cols["event"] += [""] * STEPS
            cols["episode"].append(np.full(STEPS, ep))
            cols["step"].append(step)
            cols["t"].append(step * 0.1)
            cols["u_v"].append(u[:, 0].astype(np.int8))
            cols["u_phi"].append(u[:, 1].astype(np.int8))
            cols["reward"].append(np.zeros(STEPS))
            cols["done"].append(step == STEPS - 1)
    flat = {
        k: (v if k in ("log", "observer", "event") else np.concatenate(v)) for k, v in cols.items()
    }
    return columns_to_table(flat)


@pytest.fixture(scope="module")
def tables(tmp_path_factory):
    root = tmp_path_factory.mktemp("features")
    train, held = root / "train.parquet", root / "held.parquet"
    write_table_atomic(feature_table(1), train)
    write_table_atomic(feature_table(2), held)
    return train, held


def test_features_mode_fits_table_1_and_writes_one_model_per_pair(cli, tables, tmp_path):
    train, held = tables
    out = tmp_path / "models"
    code, stdout, stderr = cli(
        "identify", train, "--out", out, "--lmax", "5", "--nmax", "6", "--validate", held
    )
    assert code == 0, stderr
    names = sorted(p.name for p in out.glob("*.json"))
    assert names == [
        "passer_ball.json",
        "passer_shooter.json",
        "shooter_ball.json",
        "shooter_goal.json",
        "shooter_passer.json",
        "validation.json",
    ]
    for header in ("observer", "target", "log|R|", "AIC"):
        assert header in stdout
    ball = load_model(out / "shooter_ball.json")
    assert ball.inputs_ == ["u_v", "u_phi"] and ball.outputs_ == TARGET_FEATURES["ball"]
    raw = json.loads((out / "passer_shooter.json").read_text())
    assert raw["observer"] == "passer" and raw["target"] == "shooter"
    assert raw["outputs"] == TARGET_FEATURES["robot"]
    # the windows used are exactly those inside one episode with the target visible
    l, k = raw["l"], raw["k"]  # noqa: E741
    vis = ~hidden(np.arange(STEPS), "robot")
    per_episode = sum(vis[t - l : t + k].all() for t in range(l, STEPS - k + 1))
    assert raw["n_windows"] == 3 * per_episode
    assert raw["n_windows_dropped"] == 3 * (STEPS - l - k + 1) - raw["n_windows"]
    # the held-out data come from the same systems: good one-step fits, and the plots exist
    report = json.loads((out / "validation.json").read_text())
    fits = {(m["observer"], m["target"]): m["one_step_fit"] for m in report["models"]}
    assert min(fits["shooter", "ball"]) > 50
    assert (out / "shooter_ball_validation.png").stat().st_size > 1000
    assert (out / "shooter_ball_search.png").stat().st_size > 1000


def test_features_mode_json_and_fixed_order(cli, tables, tmp_path):
    train, _ = tables
    code, stdout, stderr = cli(
        "identify", train, "--out", tmp_path, "--l", "2", "--n", "2", "--json", "--workers", "1"
    )
    assert code == 0, stderr
    result = json.loads(stdout)
    assert {(r["observer"], r["target"]) for r in result["models"]} == {
        ("shooter", "ball"),
        ("shooter", "goal"),
        ("shooter", "passer"),
        ("passer", "ball"),
        ("passer", "shooter"),
    }
    assert all((r["l"], r["n"]) == (2, 2) for r in result["models"])


def test_features_mode_recovers_the_known_orders(tables):
    from vslearn.stages.identify import fit_series, load_features
    from vslearn.sysid.search import CVASearch

    train, _ = tables
    options = CVASearch(lmax=6, nmax=6, logdet_stop=-np.inf)
    series = {(s.observer, s.target): s for s in load_features([train])}
    found = {key: fit_series(s, options).best_n_ for key, s in series.items()}
    assert found["shooter", "ball"] == 2 and found["passer", "ball"] == 2
    assert found["shooter", "passer"] == 3


def _csv(path, columns: dict[str, np.ndarray]):
    names = list(columns)
    rows = np.column_stack([columns[c] for c in names])
    path.write_text(
        ",".join(names) + "\n" + "\n".join(",".join(f"{v:.17g}" for v in r) for r in rows) + "\n"
    )
    return path


@pytest.fixture
def series_csv(tmp_path):
    system = random_system(2, 2, 2, 3, eigenvalues=[0.8, -0.5])
    u, y = simulate_system(system, 1200, 4, state_noise=0.1, output_noise=0.1)
    ep = np.repeat([0, 1, 2], 400)
    return _csv(
        tmp_path / "data.csv",
        {"u1": u[:, 0], "u2": u[:, 1], "y1": y[:, 0], "y2": y[:, 1], "ep": ep},
    )


def test_generic_mode_on_csv_and_parquet(cli, series_csv, tmp_path):
    import pyarrow.csv as pcsv

    out = tmp_path / "out"
    code, stdout, stderr = cli(
        "identify",
        series_csv,
        "--inputs",
        "u1,u2",
        "--outputs",
        "y1,y2",
        "--episode-column",
        "ep",
        "--out",
        out,
        "--lmax",
        "4",
        "--json",
    )
    assert code == 0, stderr
    model = json.loads((out / "model.json").read_text())
    assert model["format"] == "vslearn.cva/1" and model["inputs"] == ["u1", "u2"]
    assert model["n_windows"] == 3 * (400 - 2 * model["l"] + 1)
    pq_path = tmp_path / "data.parquet"
    write_table_atomic(pcsv.read_csv(series_csv), pq_path)
    code, _, stderr = cli(
        "identify",
        pq_path,
        "--inputs",
        "u1,u2",
        "--outputs",
        "y1,y2",
        "--out",
        out,
        "--name",
        "plant",
        "--l",
        "3",
        "--validate",
        pq_path,
    )
    assert code == 0, stderr
    assert (out / "plant.json").is_file() and (out / "plant_validation.png").is_file()


def test_nan_and_inf_outputs_drop_windows_and_report_them(cli, tmp_path):
    system = random_system(2, 2, 2, 5, eigenvalues=[0.8, -0.5])
    u, y = simulate_system(system, 1000, 6, state_noise=0.1, output_noise=0.1)
    y[200, 0], y[600, 1] = np.nan, np.inf
    path = _csv(tmp_path / "d.csv", {"u1": u[:, 0], "u2": u[:, 1], "y1": y[:, 0], "y2": y[:, 1]})
    code, stdout, stderr = cli(
        "identify",
        path,
        "--inputs",
        "u1,u2",
        "--outputs",
        "y1,y2",
        "--out",
        tmp_path / "o",
        "--l",
        "2",
        "--json",
    )
    assert code == 0, stderr
    row = json.loads(stdout)["models"][0]
    assert row["dropped"] == 2 * 4 and row["windows"] == 1000 - 3 - 8


@pytest.mark.parametrize(
    "args, message",
    [
        (["--inputs", "u1,nope", "--outputs", "y1"], "unknown column(s) nope"),
        (["--inputs", "u1,u2", "--outputs", "y1,c"], "'c' is constant"),
        (["--inputs", "u1,u2", "--outputs", "y1,d"], "'d' duplicates 'y1'"),
        (["--inputs", "u1,u2", "--outputs", "y1,y2", "--l", "90"], "l=90 needs at least"),
        (["--inputs", "u1,u2", "--outputs", "y1,y2", "--criterion", "xic"], "--criterion"),
        ([], "generic mode: give --inputs and --outputs"),
    ],
)
def test_bad_input_exits_2_and_writes_nothing(cli, series_csv, tmp_path, args, message):
    import pyarrow.csv as pcsv

    table = pcsv.read_csv(series_csv)
    cols = {c: table.column(c).to_numpy() for c in table.column_names}
    cols["c"] = np.full(table.num_rows, 5.0)
    cols["d"] = 3.0 * cols["y1"] - 1.0
    path = _csv(tmp_path / "bad.csv", cols)
    out = tmp_path / "never"
    code, stdout, stderr = cli("identify", path, "--out", out, *args)
    assert code == 2, (stdout, stderr)
    assert message in stderr and len(stderr.strip().splitlines()) == 1
    assert not out.exists() or not any(out.iterdir())


def test_logs_without_features_are_bad_input(cli, tmp_path):
    (tmp_path / "logs").mkdir()
    (tmp_path / "logs" / "junk.mcap").write_bytes(b"not an mcap file")
    code, _, stderr = cli("identify", tmp_path / "logs", "--out", tmp_path / "m")
    assert code == 2 and stderr.strip()
    assert not (tmp_path / "m").exists() or not any((tmp_path / "m").iterdir())


def test_features_mode_drops_constant_columns_with_a_warning(tables, tmp_path):
    import pyarrow as pa

    from tests.helpers.rl import identify_models
    from vslearn.logs.tables import read_feature_table
    from vslearn.sysid.search import CVASearch

    train, _ = tables
    table = read_feature_table(train)
    vis = table.column("goal_visible").to_numpy(zero_copy_only=False)
    pinned = np.where(vis, 0.0, np.nan)  # a goal corner clipped at the image border
    table = table.set_column(table.column_names.index("goal_x1"), "goal_x1", pa.array(pinned))
    path = tmp_path / "pinned.parquet"
    write_table_atomic(table, path)
    identify_models(
        [path],
        tmp_path / "m",
        search=CVASearch(ls=[2], orders=[2]),
        workers=1,
        targets={"shooter": ["goal"]},
    )
    raw = json.loads((tmp_path / "m" / "shooter_goal.json").read_text())
    assert "goal_x1" not in raw["outputs"] and raw["dropped_columns"] == ["goal_x1"]
    assert len(raw["outputs"]) == 10 and sorted(p.name for p in (tmp_path / "m").iterdir()) == [
        "shooter_goal.json"
    ]


def test_targets_option_parses_and_rejects_garbage(cli, tables, tmp_path):
    train, _ = tables
    code, stdout, _ = cli(
        "identify",
        train,
        "--out",
        tmp_path / "a",
        "--l",
        "1",
        "--json",
        "--targets",
        "passer:goal,ball",
        "--workers",
        "1",
    )
    assert code == 0
    assert [(r["observer"], r["target"]) for r in json.loads(stdout)["models"]] == [
        ("passer", "goal"),
        ("passer", "ball"),
    ]
    code, _, stderr = cli("identify", train, "--out", tmp_path / "b", "--targets", "passer")
    assert code == 2 and "--targets" in stderr
    code, _, stderr = cli(
        "identify", train, "--out", tmp_path / "c", "--targets", "shooter:shooter"
    )
    assert code == 2 and "unknown target" in stderr


def turning_table(seed: int = 5):
    """The shooter's view of a ball while it drives the 7 actions: the ball's image column moves
    by 12 px per step times v * phi (a steered robot turns at a rate proportional to v tan phi),
    plus a little noise; nothing else moves."""
    from vslearn.actions import ACTIONS

    table = feature_table(seed, episodes=2)
    cols = {c: table.column(c).to_numpy(zero_copy_only=False).copy() for c in table.column_names}
    rng = np.random.default_rng(seed)
    actions = ACTIONS[rng.integers(len(ACTIONS), size=len(cols["step"]))]
    cols["u_v"], cols["u_phi"] = actions[:, 0].copy(), actions[:, 1].copy()
    cx = np.empty(len(cols["step"]))
    for i, first in enumerate(cols["step"] == 0):
        turn = 0.0 if first else 12.0 * cols["u_v"][i - 1] * cols["u_phi"][i - 1]
        cx[i] = 160.0 if first else cx[i - 1] + turn + rng.normal(0.0, 1.0)
    cols["ball_cx"] = cx
    cols["ball_visible"] = np.ones(len(cx), dtype=bool)
    for c in ("ball_area", "ball_cy", "ball_r"):
        cols[c] = 50.0 + rng.normal(0.0, 1.0, len(cx))
    for c in ("log", "observer", "event"):
        cols[c] = [str(v) for v in cols[c]]
    return columns_to_table(cols)


def test_model_inputs_u_turn_lets_the_model_express_turning(cli, tmp_path):
    """A model linear in (v, phi) cannot tell forward-left from backward-left; with the
    yaw-rate input u_turn = v * phi the ball's image column is predicted (lower one-step
    error at the same l and n), and the run-time estimator takes the same commands."""
    from vslearn.rl.estimator import StateEstimator
    from vslearn.rl.estimator import load_model as load_rl_model

    data = write_table_atomic(turning_table(), tmp_path / "turning.parquet")
    log_det = {}
    for label, extra in (("plain", []), ("turn", ["--model-inputs", "u_v,u_phi,u_turn"])):
        out = tmp_path / label
        args = ["identify", data, "--out", out, "--l", "2", "--n", "2", "--workers", "1"]
        code, _, stderr = cli(*args, "--targets", "shooter:ball", *extra)
        assert code == 0, stderr
        raw = json.loads((out / "shooter_ball.json").read_text())
        log_det[label] = raw["log_det_R"]
        assert raw["inputs"] == (["u_v", "u_phi", "u_turn"] if extra else ["u_v", "u_phi"])
    assert log_det["turn"] < log_det["plain"] - 1.0
    # one step ahead from a frame of the log: forward-left and backward-left turn opposite ways
    rows = turning_table().slice(40, 3)
    Y = np.column_stack([rows.column(c).to_numpy() for c in TARGET_FEATURES["ball"]])
    U = np.column_stack([rows.column(c).to_numpy() for c in ("u_v", "u_phi")])
    spread = {}
    for label in log_det:
        est = StateEstimator(load_rl_model(tmp_path / label / "shooter_ball.json"))
        for t in range(3):
            est.update(U[t - 1] if t else None, Y[t])
        cx = Y[2, 1]
        left, back_left = est.predict_next([1, 1])[1] - cx, est.predict_next([-1, 1])[1] - cx
        spread[label] = left - back_left
    assert abs(spread["turn"] - 24.0) < 6.0, spread  # +12 px against -12 px
    assert abs(spread["plain"]) < 6.0, spread  # the same prediction for both


def test_model_inputs_must_follow_from_the_command(cli, tables, tmp_path):
    train, _ = tables
    code, _, stderr = cli("identify", train, "--out", tmp_path / "a", "--model-inputs", "u_x")
    assert code == 2 and "model inputs" in stderr and "u_turn" in stderr
    assert not (tmp_path / "a").exists()
    code, _, stderr = cli(
        "identify", train, "--out", tmp_path / "b", "--model-inputs", "u_v", "--outputs", "y"
    )
    assert code == 2 and "--model-inputs is for features mode" in stderr
    assert not (tmp_path / "b").exists()


def test_a_folder_of_logs_is_extracted_then_identified(cli, tmp_path):
    """The whole chain collect -> (extract) -> identify, through the contract invocations."""
    code, _, stderr = cli(
        "collect", "--out", tmp_path / "logs", "--episodes", "4", "--no-images", "--seed", "3"
    )
    assert code == 0, stderr
    out = tmp_path / "models"
    code, stdout, stderr = cli(
        "identify", tmp_path / "logs", "--out", out, "--l", "1", "--workers", "1", "--json"
    )
    assert code == 0, stderr
    rows = json.loads(stdout)["models"]
    assert len(rows) == 5 and all(r["windows"] > 0 for r in rows)
    assert sorted(p.name for p in out.iterdir()) == [
        "passer_ball.json",
        "passer_shooter.json",
        "shooter_ball.json",
        "shooter_goal.json",
        "shooter_passer.json",
    ]


def test_bad_logs_given_to_identify_are_named_with_an_option_that_exists(tmp_path, cli):
    """identify extracts logs itself; its error names the command that can skip bad ones."""
    folder = tmp_path / "logs"
    folder.mkdir()
    for name in ("a.mcap", "b.mcap"):
        (folder / name).write_bytes(b"not an mcap file at all")
    code, out, err = cli("identify", folder, "--out", tmp_path / "m")
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1
    assert "a.mcap" in err and "`vslearn extract --skip-bad` processes the rest" in err
    assert not (tmp_path / "m").exists()
