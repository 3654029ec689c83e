"""``vslearn train``: the policy folder, determinism per seed, resume == uninterrupted, bad input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.helpers.rl import chase_factory, train_role, write_feature_table, write_role_models
from vslearn.errors import BadInput, VslearnError
from vslearn.logs.artifacts import load_npz
from vslearn.rl.config import TrainConfig
from vslearn.rl.discretise import bins_for_column, bins_list
from vslearn.rl.policy import load_policy


def _arrays(folder):
    return load_npz(folder / "policy.npz")


def _same_policy(a, b):
    qa, qb = _arrays(a), _arrays(b)
    assert sorted(qa) == sorted(qb)
    for k in qa:
        np.testing.assert_array_equal(qa[k], qb[k], err_msg=k)


def test_cli_log_env_writes_the_policy_folder(cli, tmp_path, models):
    data = write_feature_table(tmp_path / "f.parquet", "shooter")
    out = tmp_path / "pol"
    code, stdout, err = cli(
        "train",
        "--models",
        models,
        "--role",
        "shooter",
        "--out",
        out,
        "--env",
        "log",
        "--data",
        data,
        "--episodes",
        "30",
        "--area-min-spread",
        "0.5",
        "--json",
    )
    assert code == 0, err
    summary = json.loads(stdout)
    assert summary["complete"] and summary["episodes"] == {
        "shoot": 30,
        "avoid": 30,
        "composite": 30,
    }
    doc = json.loads((out / "policy.json").read_text())
    assert doc["format"] == "vslearn.policy/1" and doc["role"] == "shooter" and doc["seed"] == 0
    assert [m["name"] for m in doc["modules"]] == ["shoot", "avoid"]
    assert {m["key"] for m in doc["models"]} == {"shooter/ball", "shooter/goal", "shooter/passer"}
    assert doc["discretisation"]["shoot"][0] == {
        "model": "shooter/ball",
        "dims": 2,
        "bins": [2, 5],
        "lost_codes": 3,
    }
    assert doc["composite"]["n_states"] == 13 * 13 * 13  # (2 x 5 bins + 3 lost codes) per target
    # the library's TrainConfig defaults to the same bins as the CLI (it once had 3)
    assert TrainConfig(role="shooter").bins == TrainConfig(role="passer").bins == [2, 5]
    gates = [m["kernel"]["gate"] for m in doc["modules"]]  # 0.5 x goal 1, x collision -0.3
    assert np.allclose(gates, [0.5, 0.15]) and doc["config"]["area_min_spread"] == 0.5
    for name in ("curves.parquet", "curves.png", "policy.npz", "models/shooter_ball.json"):
        assert (out / name).is_file(), name
    assert not (out / "checkpoint").exists()
    policy = load_policy(out)
    q = _arrays(out)["q__shoot"]
    assert np.abs(q).max() > 0  # learned from the logged goals
    # act() on features JSON, as the world's behaviours do
    features = {
        "ball": {"visible": True, "area": 9.0, "cx": 6.0, "cy": 6.1, "r": 6.2},
        "goal": {"visible": False},
        "robot": {"visible": False},
    }
    a = policy.act(features)
    assert 0 <= a < 7 and policy.last_area is not None


#: few greedy episodes for the restarts' selection and the split guard: the tests below go
#: through both (and resume across them) without paying the defaults' 200 episodes each
FEW_GREEDY = dict(select_episodes=8, split_episodes=8)


def test_training_is_deterministic_per_seed(tmp_path, models):
    kw = dict(
        episodes=120, env_factory=chase_factory, warmup_episodes=4, eval_episodes=5, **FEW_GREEDY
    )
    train_role(models, "shooter", tmp_path / "a", seed=3, **kw)
    train_role(models, "shooter", tmp_path / "b", seed=3, **kw)
    train_role(models, "shooter", tmp_path / "c", seed=4, **kw)
    _same_policy(tmp_path / "a", tmp_path / "b")
    qa, qc = _arrays(tmp_path / "a"), _arrays(tmp_path / "c")
    assert not np.array_equal(qa["q__shoot"], qc["q__shoot"])


@pytest.mark.parametrize(
    "role,stop", [("passer", 37), ("passer", 160), ("shooter", 55), ("shooter", 101)]
)
def test_resumed_run_ends_with_the_same_policy(tmp_path, models, role, stop):
    kw = dict(
        episodes=150,
        env_factory=chase_factory,
        warmup_episodes=4,
        seed=1,
        checkpoint_every=10,
        eval_episodes=5,
        **FEW_GREEDY,
    )
    train_role(models, role, tmp_path / "full", **kw)
    part = train_role(models, role, tmp_path / "cut", stop_after=stop, **kw)
    # the checkpoint is in the run's staging folder beside --out, which stays as it was
    checkpoint = Path(part["checkpoint"])
    assert not part["complete"] and (checkpoint / "state.json").is_file()
    assert checkpoint.parent.parent == tmp_path and checkpoint.parent.name.startswith(".cut.")
    assert not (tmp_path / "cut" / "policy.json").exists()
    done = train_role(models, role, tmp_path / "cut", resume=True, **kw)
    assert done["complete"]
    first = next(iter(done["phases"].values()))
    assert first["kept_snapshot"] is not None and len(done["greedy_evaluations"]) >= 10
    _same_policy(tmp_path / "full", tmp_path / "cut")
    full = json.loads((tmp_path / "full" / "policy.json").read_text())["training"]
    cut = json.loads((tmp_path / "cut" / "policy.json").read_text())["training"]
    assert full["steps"] == cut["steps"] and full["q_updates"] == cut["q_updates"]


def test_resume_refuses_other_settings(tmp_path, models):
    kw = dict(
        env_factory=chase_factory, warmup_episodes=3, seed=1, checkpoint_every=5, eval_episodes=5
    )
    train_role(models, "passer", tmp_path / "p", episodes=40, stop_after=12, **kw)
    with pytest.raises(VslearnError, match="other settings"):
        train_role(models, "passer", tmp_path / "p", episodes=50, resume=True, **kw)


def test_log_env_resume_and_model_env(tmp_path, models):
    data = write_feature_table(tmp_path / "f.parquet", "passer", episodes=30)
    kw = dict(env="log", data=data, episodes=20, checkpoint_every=3)
    train_role(models, "passer", tmp_path / "full", **kw)
    train_role(models, "passer", tmp_path / "cut", stop_after=7, **kw)
    train_role(models, "passer", tmp_path / "cut", resume=True, **kw)
    _same_policy(tmp_path / "full", tmp_path / "cut")
    s = train_role(
        models,
        "passer",
        tmp_path / "dyna",
        env="model",
        data=data,
        episodes=60,
        seed=2,
        eval_episodes=5,
        select_episodes=5,
    )
    assert s["complete"] and s["steps"] > 0
    s2 = train_role(
        models,
        "passer",
        tmp_path / "dyna2",
        env="model",
        data=data,
        episodes=60,
        seed=2,
        eval_episodes=5,
        select_episodes=5,
    )
    _same_policy(tmp_path / "dyna", tmp_path / "dyna2")
    assert s2["steps"] == s["steps"]


def test_bad_input_is_one_line_and_exit_2(cli, tmp_path, models):
    out = tmp_path / "out"
    code, _, err = cli("train", "--models", tmp_path / "nope", "--role", "passer", "--out", out)
    assert code == 2 and "nope: no such folder" in err and len(err.strip().splitlines()) == 1
    code, _, err = cli("train", "--models", models, "--role", "goalie", "--out", out)
    assert code == 2 and "passer or shooter" in err
    code, _, err = cli(
        "train", "--models", models, "--role", "passer", "--out", out, "--env", "log"
    )
    assert code == 2 and "needs --data" in err
    bad = tmp_path / "bad.parquet"
    bad.write_bytes(b"not parquet")
    code, _, err = cli(
        "train", "--models", models, "--role", "passer", "--out", out, "--env", "log", "--data", bad
    )
    assert code == 2 and "bad.parquet" in err
    only_ball = tmp_path / "only_ball"
    only_ball.mkdir()
    (only_ball / "passer_ball.json").write_text((models / "passer_ball.json").read_text())
    code, _, err = cli("train", "--models", only_ball, "--role", "passer", "--out", out)
    assert code == 2 and "no model for passer/shooter" in err
    code, _, err = cli(
        "train",
        "--models",
        models,
        "--role",
        "shooter",
        "--out",
        out,
        "--area-min-spread",
        "-1",
        "--learner",
        "paper",
    )
    assert code == 2 and "--area-min-spread must be >= 0" in err
    assert not out.exists()
    with pytest.raises(BadInput, match="expected passer"):
        data = write_feature_table(tmp_path / "s.parquet", "shooter")
        train_role(models, "shooter", tmp_path / "sp", env="log", data=data, episodes=2)
        train_role(
            models,
            "shooter",
            tmp_path / "x",
            passer=tmp_path / "sp",
            env="log",
            data=data,
            episodes=2,
        )


def test_init_policy_warm_starts_the_q_tables(tmp_path, models):
    data = write_feature_table(tmp_path / "f.parquet", "passer", episodes=30)
    kw = dict(env="log", data=data)
    train_role(models, "passer", tmp_path / "sim", episodes=300, **kw)  # converged: a fixed point
    train_role(models, "passer", tmp_path / "warm", episodes=1, init_policy=tmp_path / "sim", **kw)
    train_role(models, "passer", tmp_path / "cold", episodes=1, **kw)
    q_sim, q_warm, q_cold = (_arrays(tmp_path / n)["q__pass"] for n in ("sim", "warm", "cold"))
    np.testing.assert_allclose(q_warm, q_sim, atol=1e-9)  # one more sweep of a fixed point
    assert not np.allclose(q_cold, q_sim)
    doc = json.loads((tmp_path / "warm" / "policy.json").read_text())
    assert doc["config"]["init_policy"] == str(tmp_path / "sim")
    with pytest.raises(BadInput, match="expected shooter"):
        train_role(
            models,
            "shooter",
            tmp_path / "x",
            episodes=1,
            init_policy=tmp_path / "sim",
            env="log",
            data=write_feature_table(tmp_path / "s.parquet", "shooter"),
        )


@given(
    bins=st.lists(st.integers(1, 9), min_size=1, max_size=4),
    dims=st.integers(0, 4),
    column=st.one_of(st.none(), st.integers(-1, 5)),
)
def test_bins_for_column_is_a_swap_that_undoes_itself(bins, dims, column):
    per = bins_for_column(bins, dims, column)
    if column is None or dims < 2 or column == 1 or not 0 <= column < dims:
        assert per == bins  # component order, as given (also --dims 0 and 1)
        return
    given_order = bins_list(bins, dims)
    assert per[column] == given_order[1] and per[1] == given_order[column]
    assert sorted(per) == sorted(given_order)
    assert bins_for_column(per, dims, column) == given_order


def _bins_by_target(folder):
    disc = load_policy(folder).controller.modules[0].disc
    return {t.key: t.bins_per_dim for t in disc.targets}


def test_the_column_count_goes_to_the_component_that_carries_the_image_column(tmp_path, models):
    """``--bins 2,5`` is 2 for distance and 5 for the image column. Models identified with
    the ``u_turn`` input carry the column in component 0: the 5 bins go there, and a warm start
    from such a policy keeps the meaning."""
    swapped = tmp_path / "swapped"
    shutil.copytree(models, swapped)
    path = swapped / "passer_ball.json"
    doc = json.loads(path.read_text())
    C = np.array(doc["C"])
    doc["C"] = C[:, [1, 0]].tolist()  # cx (output 1) now loads on component 0
    path.write_text(json.dumps(doc))
    data = write_feature_table(tmp_path / "f.parquet", "passer", episodes=30)
    kw = dict(env="log", data=data, episodes=2, bins=[2, 5])
    train_role(models, "passer", tmp_path / "plain", **kw)
    train_role(swapped, "passer", tmp_path / "turn", **kw)
    assert _bins_by_target(tmp_path / "plain") == {"passer/ball": [2, 5], "passer/shooter": [2, 5]}
    assert _bins_by_target(tmp_path / "turn") == {"passer/ball": [5, 2], "passer/shooter": [2, 5]}
    kw.pop("bins")
    train_role(swapped, "passer", tmp_path / "warm", init_policy=tmp_path / "turn", **kw)
    assert _bins_by_target(tmp_path / "warm") == _bins_by_target(tmp_path / "turn")


def test_continue_mode_goes_on_with_the_policy_itself(tmp_path, models):
    data = write_feature_table(tmp_path / "f.parquet", "shooter", episodes=30)
    other = write_feature_table(tmp_path / "g.parquet", "shooter", episodes=30, seed=9)
    kw = dict(env="log", data=data)
    train_role(models, "shooter", tmp_path / "sim", episodes=40, **kw)
    go_on = dict(env="log", data=other, init_policy=tmp_path / "sim", init_mode="continue")
    train_role(tmp_path / "sim" / "models", "shooter", tmp_path / "cont", episodes=3, **go_on)
    sim, cont = _arrays(tmp_path / "sim"), _arrays(tmp_path / "cont")
    for name in sim:  # bins and kernels are the policy's own; Q moved by the new data
        if name.startswith(("edges__", "kernel_")):
            np.testing.assert_array_equal(sim[name], cont[name])
    assert sim["q__shoot"].shape == cont["q__shoot"].shape
    assert not np.array_equal(sim["q__shoot"], cont["q__shoot"])
    with pytest.raises(BadInput, match="init-policy; --init-mode continue"):
        train_role(_other_models(tmp_path, models), "shooter", tmp_path / "x", episodes=1, **go_on)
    with pytest.raises(VslearnError, match="needs --init-policy"):
        train_role(models, "shooter", tmp_path / "y", env="log", data=data, init_mode="continue")


def _grown_models(tmp_path, models, name="shooter_ball.json", extra=2, seed=3):
    """A copy of the model folder in which one model's order grew: its state holds the old
    state and ``extra`` more components, all mixed by a random basis."""
    folder = tmp_path / "grown_models"
    shutil.copytree(models, folder)
    path = folder / name
    doc = json.loads(path.read_text())
    rng = np.random.default_rng(seed)
    P, B, C = (np.array(doc[k]) for k in ("state_projection", "B", "C"))
    n = int(doc["n"]) + extra
    P = np.vstack([P, rng.standard_normal((extra, P.shape[1]))])
    B = np.vstack([B, rng.standard_normal((extra, B.shape[1]))])
    C = np.hstack([C, rng.standard_normal((C.shape[0], extra))])
    T = rng.standard_normal((n, n)) + 3 * np.eye(n)
    Ti = np.linalg.inv(T)
    doc.update(n=n, state_projection=(T @ P).tolist(), A=(0.5 * np.eye(n)).tolist())
    doc.update(B=(T @ B).tolist(), C=(C @ Ti).tolist())
    path.write_text(json.dumps(doc))
    return folder


def test_rebase_mode_goes_on_with_the_policy_on_the_grown_model_in_its_basis(tmp_path, models):
    """The shooter's ball model grew (and came in another basis): ``rebase`` reads it through
    the simulation policy's own bins and Q, so before any update every logged row falls in
    the state the simulation policy put it in; the other targets keep the policy's models."""
    from vslearn.rl.envs import logged_transitions

    data = write_feature_table(tmp_path / "f.parquet", "shooter", episodes=30)
    other = write_feature_table(tmp_path / "g.parquet", "shooter", episodes=30, seed=9)
    train_role(models, "shooter", tmp_path / "sim", env="log", data=data, episodes=40)
    grown = _grown_models(tmp_path, models)
    kw = dict(env="log", data=other, init_policy=tmp_path / "sim", init_mode="rebase")
    train_role(grown, "shooter", tmp_path / "rb", episodes=1, **kw)
    sim, rb = load_policy(tmp_path / "sim"), load_policy(tmp_path / "rb")
    assert rb.models["shooter/ball"].n == 4
    assert rb.models["shooter/ball"].raw["basis"]["rebased_onto"] == "shooter_ball.json"
    for key in ("shooter/goal", "shooter/passer"):
        assert rb.models[key].raw == sim.models[key].raw
    # the simulation state is the rebased one plus the fit's intercept c; the ball's bins
    # and kernel mean moved by -c, the other targets' stayed
    c = np.array(rb.models["shooter/ball"].raw["basis"]["offset"])
    for m_sim, m_rb in zip(sim.controller.modules, rb.controller.modules, strict=True):
        for t_sim, t_rb in zip(m_sim.disc.targets, m_rb.disc.targets, strict=True):
            moved = c[: t_sim.dims, None] if t_sim.key == "shooter/ball" else 0.0
            np.testing.assert_allclose(t_rb.edges, t_sim.edges - moved, rtol=0, atol=1e-12)
    k_sim, k_rb = sim.controller.kernels[0], rb.controller.kernels[0]  # shoot: ball, goal
    np.testing.assert_allclose(k_rb.mean, k_sim.mean - np.r_[c[:2], 0.0, 0.0], atol=1e-12)
    np.testing.assert_array_equal(k_rb.cov, k_sim.cov)
    rows_sim = logged_transitions(other, "shooter", sim.models).states
    rows_rb = logged_transitions(other, "shooter", rb.models).states
    seen = np.isfinite(rows_sim["shooter/ball"]).all(axis=1)
    np.testing.assert_allclose(
        rows_rb["shooter/ball"][seen, :2] + c, rows_sim["shooter/ball"][seen], atol=1e-9
    )
    for m_sim, m_rb in zip(sim.controller.modules, rb.controller.modules, strict=True):
        # the synthetic features repeat exact values, and quantile edges fall on them: a
        # state equal to an edge may fall either side after rounding, so those rows are out
        off_edge = np.ones(len(seen), dtype=bool)
        for t in m_sim.disc.targets:
            x = rows_sim[t.key][:, : t.dims, None]
            off_edge &= ~np.any(np.abs(x - t.edges[None]) < 1e-9, axis=(1, 2))
        assert off_edge.sum() > 100
        np.testing.assert_array_equal(
            m_sim.index_batch(rows_sim)[off_edge], m_rb.index_batch(rows_rb)[off_edge]
        )
    with pytest.raises(VslearnError, match="rebase needs --data"):
        train_role(
            grown, "shooter", tmp_path / "x", init_policy=tmp_path / "sim", init_mode="rebase"
        )
    # a run that fails after the rebase leaves the policy already in --out as it was
    before = {p.name: p.read_bytes() for p in (tmp_path / "sim" / "models").iterdir()}
    with pytest.raises(BadInput, match="expected passer"):
        train_role(grown, "shooter", tmp_path / "sim", passer=tmp_path / "rb", episodes=1, **kw)
    assert {p.name: p.read_bytes() for p in (tmp_path / "sim" / "models").iterdir()} == before
    load_policy(tmp_path / "sim")


@pytest.mark.parametrize("mode", ["map", "continue", "rebase"])
def test_resumed_warm_start_ends_with_the_same_policy(tmp_path, models, mode):
    """The warm start's prior (and a rebase's moved bins) is part of the checkpoint: a
    resumed run equals a whole one."""
    data = write_feature_table(tmp_path / "f.parquet", "shooter", episodes=30)
    other = write_feature_table(tmp_path / "g.parquet", "shooter", episodes=30, seed=9)
    train_role(models, "shooter", tmp_path / "sim", env="log", data=data, episodes=40)
    folder = {"continue": tmp_path / "sim" / "models", "map": models}.get(mode)
    folder = folder or _grown_models(tmp_path, models)
    kw = dict(env="log", data=other, episodes=6, checkpoint_every=2, init_mode=mode)
    kw["init_policy"] = tmp_path / "sim"
    train_role(folder, "shooter", tmp_path / "full", **kw)
    part = train_role(folder, "shooter", tmp_path / "cut", stop_after=7, **kw)
    assert not part["complete"]
    assert train_role(folder, "shooter", tmp_path / "cut", resume=True, **kw)["complete"]
    _same_policy(tmp_path / "full", tmp_path / "cut")


def _other_models(tmp_path, models):
    """A copy of the model folder with one model changed."""
    import shutil

    folder = tmp_path / "other_models"
    shutil.copytree(models, folder)
    path = next(folder.glob("shooter_ball*.json"))
    doc = json.loads(path.read_text())
    doc["aic"] = float(doc["aic"]) + 1.0
    path.write_text(json.dumps(doc))
    return folder


def test_warm_started_online_run_counts_its_starting_q_as_a_snapshot(tmp_path, models):
    kw = dict(env_factory=chase_factory, warmup_episodes=4, seed=2, eval_episodes=5)
    train_role(models, "passer", tmp_path / "sim", episodes=60, **kw)
    train_role(models, "passer", tmp_path / "warm", episodes=30, init_policy=tmp_path / "sim", **kw)
    evals = json.loads((tmp_path / "warm" / "policy.json").read_text())["training"][
        "greedy_evaluations"
    ]
    assert evals[0]["phase_episode"] == 0  # the warm start itself, before any update
    # three restarts (the default) of 30 episodes, 10 evaluations each, all from the warm start
    assert [e["phase_episode"] for e in evals[1:]] == list(range(3, 91, 3))
    assert [e["run"] for e in evals[1:]] == [0] * 10 + [1] * 10 + [2] * 10
    kept = json.loads((tmp_path / "warm" / "policy.json").read_text())["training"]["phases"][
        "pass"
    ]["kept_snapshot"]
    # the kept run's best evaluation; the warm start itself competes in the first run
    of_run = [e["success_rate"] for e in evals if e["run"] == kept["run"]]
    assert kept["score"] == max(of_run)
    cold = json.loads((tmp_path / "sim" / "policy.json").read_text())["training"]
    assert cold["greedy_evaluations"][0]["phase_episode"] > 0  # a cold start has no such entry


def test_logged_outcome_is_credited_to_the_action_that_led_to_it(tmp_path):
    """Log convention: row s carries the reward/events/done that led to s (collect, extract).

    A real collected episode with a goal: the transition into the goal row is the terminal one,
    rewarded with the goal, and the final row (no action carried out) is not a transition.
    """
    from vslearn.rl.envs import logged_transitions
    from vslearn.rl.estimator import load_models
    from vslearn.stages.collect import CollectConfig, collect
    from vslearn.stages.extract import ExtractConfig, extract

    seed = next(
        s
        for s in range(40)
        if collect(
            CollectConfig(
                out=str(tmp_path / f"l{s}"),
                episodes=1,
                behaviour="scripted",
                scenario="shoot",
                images=False,
                seed=s,
            ),
            workers=1,
        )["goals"]
    )
    extract(
        ExtractConfig(source="features"),
        [tmp_path / f"l{seed}"],
        tmp_path / "f.parquet",
        executor="local",
    )
    import pyarrow.parquet as pq

    rows = [
        r for r in pq.read_table(tmp_path / "f.parquet").to_pylist() if r["observer"] == "shooter"
    ]
    goal_row = next(i for i, r in enumerate(rows) if "goal" in r["event"])
    assert rows[goal_row]["reward"] == 1.0
    data = logged_transitions(
        tmp_path / "f.parquet", "shooter", load_models(write_role_models(tmp_path / "m", "shooter"))
    )
    i = int(np.flatnonzero(data.step == rows[goal_row]["step"] - 1)[0])
    assert data.rewards[i] == 1.0 and data.events["goal"][i] and data.terminal[i] and data.usable[i]
    last = int(np.flatnonzero(data.step == rows[-1]["step"])[0])
    assert not data.usable[last]
    assert data.rewards[int(np.flatnonzero(data.step == rows[goal_row]["step"])[0])] == 0.0


def test_restarts_begin_again_from_the_start_q_and_keep_the_best_run(models):
    """Each restart is an independent run of the phase: its Q starts from zero again (a run
    that went on from the last one would hold the updates of both) and so does its exploration
    schedule; each run's best snapshot then plays the selection episodes and the best run is
    kept (ties: the earlier)."""
    from tests.helpers.rl import ChaseEnv
    from vslearn.rl.estimator import load_models
    from vslearn.rl.learner import Progress, train_online
    from vslearn.rl.setup import build_modules, role_models, sample_states

    config = TrainConfig(
        role="passer", episodes=40, seed=3, restarts=3, eval_points=1, learner="paper"
    )
    config.warmup_episodes, config.eval_episodes, config.select_episodes = 4, 6, 10
    loaded = role_models(load_models(models), "passer", models)
    env = ChaseEnv("passer", loaded, config)
    samples = sample_states(env, "passer", loaded, config)
    controller = build_modules("passer", samples, config)
    progress = train_online(env, controller, samples, config, Progress())
    assert config.phases() == [("pass", 120)] and len(progress.rows) == 120
    per_run = [sum(r["updates"] for r in progress.rows[i * 40 : (i + 1) * 40]) for i in range(3)]
    assert [e["run"] for e in progress.evals] == [0, 1, 2]
    assert [s["run"] for s in progress.selections] == [0, 1, 2]
    selection = [s["success_rate"] for s in progress.selections]
    kept = progress.best["pass"]
    assert kept["run"] == selection.index(max(selection)) and kept["selection_score"] == max(
        selection
    )
    assert kept["score"] == progress.evals[kept["run"]]["success_rate"]
    assert controller.modules[0].q.visits.sum() == per_run[kept["run"]] < sum(per_run)
    eps = [r["epsilon"] for r in progress.rows]
    assert eps[0] == eps[40] == eps[80] > eps[39]


def test_restarts_must_be_positive(cli, tmp_path, models):
    code, _, err = cli(
        "train",
        "--models",
        models,
        "--role",
        "passer",
        "--out",
        tmp_path / "p",
        "--restarts",
        "0",
        "--learner",
        "paper",
    )
    assert code == 2 and "--restarts must be >= 1" in err and "Traceback" not in err
    assert not (tmp_path / "p").exists()


def test_restarts_without_evaluations_rank_each_runs_last_q_and_resume(tmp_path, models):
    kw = dict(
        episodes=20,
        env_factory=chase_factory,
        warmup_episodes=3,
        seed=4,
        eval_points=0,
        restarts=2,
        select_episodes=8,
        checkpoint_every=5,
    )
    full = train_role(models, "passer", tmp_path / "full", **kw)
    assert [s["run"] for s in full["restart_selection"]] == [0, 1]
    assert full["phases"]["pass"]["kept_snapshot"]["run"] in (0, 1)
    train_role(models, "passer", tmp_path / "cut", stop_after=23, **kw)  # inside the second run
    train_role(models, "passer", tmp_path / "cut", resume=True, **kw)
    _same_policy(tmp_path / "full", tmp_path / "cut")


def test_the_split_guard_keeps_the_split_only_if_it_does_not_cost_the_task(tmp_path, models):
    """The whole shooter and its shoot module alone play the same fresh episodes; the split
    is dropped (the kernels go) exactly when the module alone succeeds more often."""
    from tests.helpers.rl import ChaseEnv
    from vslearn.rl import learner
    from vslearn.rl.estimator import load_models
    from vslearn.rl.learner import Progress, train_online
    from vslearn.rl.setup import build_modules, role_models, sample_states

    loaded = role_models(load_models(models), "shooter", models)
    outcomes = {}
    for split_episodes in (0, 12):
        config = TrainConfig(
            role="shooter", episodes=30, seed=4, restarts=1, eval_points=1, learner="paper"
        )
        config.warmup_episodes, config.eval_episodes = 3, 4
        config.split_episodes = split_episodes
        env = ChaseEnv("shooter", loaded, config)
        samples = sample_states(env, "shooter", loaded, config)
        controller = build_modules("shooter", samples, config)
        progress = train_online(env, controller, samples, config, Progress())
        outcomes[split_episodes] = (progress.split, controller.kernels)
    assert outcomes[0][0] == {} and outcomes[0][1] is not None
    split, kernels = outcomes[12]
    assert split["episodes"] == 12 and split["scenario"] == "shoot"
    assert split["kept"] == (
        "split" if split["with_split"] >= split["module_alone"] else "module alone"
    )
    assert (kernels is None) == (split["kept"] == "module alone")
    # the rule itself, on a split that loses: the module alone scores, the split never does
    calls = []

    def fake_episode(env, controller, phase, config, rng, eps, learn=True, scenario=None):
        calls.append((phase, scenario, learn))
        return {"success": phase == "shoot", "steps": 1}

    config = TrainConfig(role="shooter", split_episodes=5, learner="paper")
    controller.kernels = outcomes[0][1]
    progress = Progress()
    original = learner.run_episode
    learner.run_episode = fake_episode
    try:
        learner._split_guard(None, controller, config, progress)
    finally:
        learner.run_episode = original
    assert progress.split["with_split"] == 0 and progress.split["module_alone"] == 5
    assert controller.kernels is None and progress.split["kept"] == "module alone"
    assert set(calls) == {("composite", "shoot", False), ("shoot", "shoot", False)}


def few_evaluations(folder) -> str:
    """A --config file that makes the greedy evaluations during learning short."""
    path = folder / "few.toml"
    path.write_text("[train]\neval_points = 2\neval_episodes = 3\n")
    return str(path)


def test_cli_reports_the_split_guard(cli, tmp_path, models):
    data = write_feature_table(tmp_path / "f.parquet", "shooter", episodes=12)
    args = ["--models", models, "--role", "shooter", "--env", "model", "--data", data]
    code, out, err = cli(
        "train",
        *args,
        "--out",
        tmp_path / "p",
        "--episodes",
        "12",
        "--restarts",
        "1",
        "--split-episodes",
        "3",
        "--config",
        few_evaluations(tmp_path),
    )
    assert code == 0, err
    doc = json.loads((tmp_path / "p" / "policy.json").read_text())
    split = doc["training"]["split_guard"]
    assert split["episodes"] == 3 and f"split guard: {split['kept']} kept" in out
    code, _, err = cli("train", *args, "--out", tmp_path / "q", "--split-episodes", "-1")
    assert code == 2 and "--split-episodes must be >= 0" in err and not (tmp_path / "q").exists()


def test_log_env_curve_return_is_per_logged_episode(tmp_path, models):
    """Bug: the ``--env log`` curves summed the return over the whole log (51.55 on a real
    transfer, as "final_mean_return"): a log twice as long read twice as good."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from vslearn.logs.tables import write_table_atomic

    once = write_feature_table(tmp_path / "once.parquet", "shooter")
    table = pq.read_table(once)
    copy = table.set_column(
        table.schema.get_field_index("log"), "log", pa.array(["copy.mcap"] * table.num_rows)
    )
    twice = write_table_atomic(pa.concat_tables([table, copy]), tmp_path / "twice.parquet")
    returns = {}
    for name, data in (("once", once), ("twice", twice)):
        out = tmp_path / name
        train_role(models, "shooter", out, env="log", data=data, episodes=3, shaping=0.0)
        meta = json.loads((out / "policy.json").read_text())
        returns[name] = meta["training"]["phases"]["shoot"]["final_mean_return"]
    rows = table.to_pylist()
    episodes = len({r["episode"] for r in rows if r["observer"] == "shooter"})
    goals_per_episode = sum(r["reward"] for r in rows if r["observer"] == "shooter") / episodes
    assert returns["once"] == pytest.approx(returns["twice"])
    assert 0 < returns["once"] <= goals_per_episode + 1e-12


def test_a_planted_symlink_in_the_policy_folder_is_not_followed(tmp_path, models):
    """Bug (#14, item 3): the model files were copied through the fixed name
    models/<name>.json.part, so a symlink planted there made train write outside --out."""
    outside = tmp_path / "outside.txt"
    outside.write_text("keep me")
    out = tmp_path / "p"
    (out / "models").mkdir(parents=True)
    for name in ("passer_ball", "passer_shooter"):
        (out / "models" / f"{name}.json.part").symlink_to(outside)
    data = write_feature_table(tmp_path / "f.parquet", "passer", episodes=4)
    train_role(models, "passer", out, env="log", data=data, episodes=1)
    assert outside.read_text() == "keep me"
    assert load_policy(out).role == "passer"


def test_carry_is_learned_with_recorded_and_inherited(cli, tmp_path, models):
    """``--carry K`` reaches the estimators the Q is learned on (other Q than carry 0 on a
    table where the targets leave the image), is recorded in policy.json, played by the
    loaded policy, and kept by a warm start that does not set it."""
    data = write_feature_table(tmp_path / "f.parquet", "shooter")
    common = dict(env="log", data=data, episodes=20, seed=3)
    train_role(models, "shooter", tmp_path / "c0", carry=0, **common)
    train_role(models, "shooter", tmp_path / "c4", carry=4, **common)
    doc = json.loads((tmp_path / "c4" / "policy.json").read_text())
    assert doc["estimator"]["carry"] == 4 and doc["config"]["carry"] == 4
    assert not np.array_equal(
        _arrays(tmp_path / "c0")["q__shoot"], _arrays(tmp_path / "c4")["q__shoot"]
    )
    policy = load_policy(tmp_path / "c4")
    assert policy.carry == 4 and {e.carry for e in policy.estimators.values()} == {4}
    assert load_policy(tmp_path / "c0").carry == 0
    warm = tmp_path / "warm"
    train_role(models, "shooter", warm, init_policy=tmp_path / "c4", **common)
    assert json.loads((warm / "policy.json").read_text())["estimator"]["carry"] == 4
    code, _, err = cli(
        "train", "--models", models, "--role", "shooter", "--out", tmp_path / "x",
        "--env", "log", "--data", data, "--carry", "101",
    )  # fmt: skip
    assert code == 2 and err.strip().splitlines() == [
        "vslearn: error: --carry must be in 0..100, got 101"
    ]
