"""``train --learner ppo``: the net's gradient, learning a tiny task, the policy folder, the
same run for any workers and after a resume, and what the learner refuses."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.helpers.rl import ChaseEnv, chase_factory, train_role, write_role_models
from vslearn.errors import BadInput
from vslearn.rl.net import Adam, backward, forward, init_mlp, softmax
from vslearn.rl.policy import load_policy
from vslearn.rl.ppo import scaled

#: a run small enough for a test: updates of 10 episodes, a greedy evaluation of 4 every 2
TINY = dict(learner="ppo", episodes=30, seed=3)


def tiny_ppo(**changes):
    from vslearn.rl.ppo import PPOSettings

    base = dict(batch_episodes=10, eval_every=2, eval_episodes=4, minibatch=64)
    return PPOSettings(**{**base, **changes})


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    sizes=st.lists(st.integers(1, 6), min_size=2, max_size=4),
)
def test_backward_is_the_gradient_of_forward(seed, sizes):
    rng = np.random.default_rng(seed)
    params = init_mlp(rng, sizes, 1.0)
    for p in params:
        p += 0.1 * rng.standard_normal(p.shape)  # biases too
    x = rng.standard_normal((3, sizes[0]))
    w = rng.standard_normal((3, sizes[-1]))

    def loss(ps):
        return float((forward(ps, x)[0] * w).sum())

    out, acts = forward(params, x)
    grads = backward(params, acts, w)
    eps = 1e-6
    for p, g in zip(params, grads, strict=True):
        for idx in list(np.ndindex(p.shape))[:6]:
            old = p[idx]
            p[idx] = old + eps
            up = loss(params)
            p[idx] = old - eps
            down = loss(params)
            p[idx] = old
            assert g[idx] == pytest.approx((up - down) / (2 * eps), rel=1e-4, abs=1e-6)


def test_init_is_orthogonal_and_adam_descends():
    rng = np.random.default_rng(0)
    params = init_mlp(rng, [8, 8, 1], 1.0)
    w = params[0] / np.sqrt(2.0)
    assert np.allclose(w.T @ w, np.eye(8), atol=1e-12)
    x = rng.standard_normal((64, 8))
    y = x @ rng.standard_normal(8)
    opt = Adam(params, 1e-2, 10.0)

    def mse():
        return float(((forward(params, x)[0][:, 0] - y) ** 2).mean())

    before = mse()
    for _ in range(200):
        out, acts = forward(params, x)
        opt.step(params, backward(params, acts, (out[:, 0] - y)[:, None] / len(x)))
    assert mse() < 0.05 * before
    assert np.allclose(softmax(np.array([[0.0, np.log(3.0)]])), [[0.25, 0.75]])


def test_ppo_learns_the_chase_task(tmp_path, models):
    """The 1-D chase (the ball 2-5 steps ahead, forward closes it): the greedy policy reaches
    it on every start in the fewest steps."""
    summary = train_role(
        models,
        "shooter",
        tmp_path / "p",
        learner="ppo",
        episodes=1200,
        seed=0,
        shaping=0.0,
        ppo=tiny_ppo(batch_episodes=50, eval_every=4, eval_episodes=20, lr=3e-3, value_lr=3e-3),
        env_factory=chase_factory,
        workers=1,
    )
    assert summary["complete"] and summary["learner"] == "ppo"
    assert summary["greedy_evaluations"][-1]["success_rate"] == 1.0
    policy = load_policy(tmp_path / "p")
    env = ChaseEnv("shooter", policy.models)
    for seed in range(20):
        states = env.reset("shoot", 1000 + seed)
        start, prev, steps = env.pos, None, 0
        policy.inputs.reset()
        while True:
            x = policy.inputs(None, states, prev)
            logits = forward(policy.params, scaled(x, policy.mean, policy.scale)[None])[0][0]
            prev = int(np.argmax(logits))
            step, steps = env.step(prev), steps + 1
            states = step.states
            if step.done:
                break
        assert "goal" in step.events and steps == start


def test_same_run_for_any_workers_and_after_a_resume(tmp_path, models):
    """In the pymunk world: 1 worker, 2 workers, and a run stopped after 10 episodes and
    resumed give the same policy, to the bit."""
    kw = dict(TINY, ppo=tiny_ppo(), checkpoint_every=10)
    a = train_role(models, "shooter", tmp_path / "a", workers=1, **kw)
    b = train_role(models, "shooter", tmp_path / "b", workers=2, **kw)
    stopped = train_role(models, "shooter", tmp_path / "c", workers=2, stop_after=10, **kw)
    assert not stopped["complete"] and stopped["episodes_done"] == 10
    assert not (tmp_path / "c").exists()  # nothing half-written where the policy goes
    c = train_role(models, "shooter", tmp_path / "c", workers=1, resume=True, **kw)
    arrays = [dict(np.load(tmp_path / x / "policy.npz")) for x in "abc"]
    assert arrays[0].keys() == arrays[1].keys() == arrays[2].keys()
    for name in arrays[0]:
        assert np.array_equal(arrays[0][name], arrays[1][name]), name
        assert np.array_equal(arrays[0][name], arrays[2][name]), name
    for s in (b, c):
        assert s["steps"] == a["steps"] and s["greedy_evaluations"] == a["greedy_evaluations"]
    other = train_role(models, "shooter", tmp_path / "d", workers=1, **{**kw, "seed": 4})
    assert other["steps"] != a["steps"]  # another seed, another run


def _same_policy(a, b):
    x, y = dict(np.load(a / "policy.npz")), dict(np.load(b / "policy.npz"))
    return x.keys() == y.keys() and all(np.array_equal(x[k], y[k]) for k in x)


def test_the_best_candidate_at_the_probe_goes_on_as_its_run_alone(tmp_path, models):
    """Three candidates probe 20 episodes each; the one with the best greedy success there
    (the first of equals) goes on, and its policy is the run of its seed alone, to the bit."""
    from vslearn.rl.ppo import candidate_seed

    ppo = tiny_ppo(candidates=3, probe=0.2, eval_episodes=6)
    s = train_role(
        models, "shooter", tmp_path / "k3", workers=1, **{**TINY, "episodes": 60}, ppo=ppo
    )
    c = s["candidates"]
    assert c["probe_episodes"] == 20 and len(c["probe_success"]) == 3
    assert c["chosen"] == int(np.argmax(c["probe_success"]))
    assert c["seeds"][0] == 3 and len(set(c["seeds"])) == 3
    assert (
        s["episodes"] == {"ppo": 60, "probes": 40, "full_play": 0}
        and s["phases"]["ppo"]["episodes"] == 60
    )
    alone = train_role(
        models, "shooter", tmp_path / "k1", workers=1,
        **{**TINY, "episodes": 60, "seed": candidate_seed(3, c["chosen"])},
        ppo=tiny_ppo(candidates=1, eval_episodes=6),
    )  # fmt: skip
    assert alone["candidates"]["probe_success"] == [] and alone["episodes"]["probes"] == 0
    assert _same_policy(tmp_path / "k3", tmp_path / "k1")


def test_a_run_stopped_between_candidates_resumes_to_the_same_policy(tmp_path, models):
    """Stopped half-way through the second candidate's probe, resumed with 2 workers."""
    kw = dict(TINY, episodes=60, ppo=tiny_ppo(candidates=2, probe=0.34), checkpoint_every=10)
    a = train_role(models, "shooter", tmp_path / "a", workers=1, **kw)
    stopped = train_role(models, "shooter", tmp_path / "b", workers=1, stop_after=40, **kw)
    assert not stopped["complete"] and stopped["episodes_done"] == 40
    b = train_role(models, "shooter", tmp_path / "b", workers=2, resume=True, **kw)
    assert b["candidates"] == a["candidates"] and b["steps"] == a["steps"]
    assert _same_policy(tmp_path / "a", tmp_path / "b")


def test_full_play_share_plays_with_the_passer_the_same_on_any_workers(tmp_path, models):
    """ppo.full_play: that share of the shooter's episodes is full play with its --passer
    (each episode drawn on its own), the same run on 1 and 2 workers."""
    passer_models = write_role_models(tmp_path / "pm", "passer", l=2)
    passer = tmp_path / "passer"
    train_role(passer_models, "passer", passer, workers=1, **TINY, ppo=tiny_ppo(candidates=1))
    kw = dict(TINY, ppo=tiny_ppo(candidates=1, full_play=0.5), passer=passer)
    a = train_role(models, "shooter", tmp_path / "a", workers=1, **kw)
    assert 5 <= a["episodes"]["full_play"] <= 25
    b = train_role(models, "shooter", tmp_path / "b", workers=2, **kw)
    assert b["episodes"] == a["episodes"] and _same_policy(tmp_path / "a", tmp_path / "b")
    alone = dict(TINY, ppo=tiny_ppo(candidates=1), passer=passer)
    c = train_role(models, "shooter", tmp_path / "c", workers=1, **alone)
    assert c["episodes"]["full_play"] == 0 and not _same_policy(tmp_path / "a", tmp_path / "c")


def test_bad_ppo_settings_are_refused(tmp_path, models, cli):
    config = tmp_path / "c.toml"
    for role, body, message in [
        ("shooter", "[train.ppo]\nprobe = 1.5\n", "ppo.probe"),
        ("shooter", "[train.ppo]\ncandidates = 0\n", "ppo.candidates"),
        ("shooter", "[train.ppo]\ncandidates = 2\neval_episodes = 0\n", "ppo.candidates > 1"),
        ("shooter", "[train.ppo]\nfull_play = -0.1\n", "ppo.full_play"),
        ("passer", "[train.ppo]\nfull_play = 0.3\n", "the shooter's"),
    ]:
        config.write_text(body)
        code, _, err = cli(
            "train", "--models", models, "--role", role, "--out", tmp_path / "p",
            "--learner", "ppo", "--config", config,
        )  # fmt: skip
        assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err


def test_policy_folder_plays_in_evaluate_and_is_checked(tmp_path, models, cli):
    train_role(models, "shooter", tmp_path / "p", workers=1, **TINY, ppo=tiny_ppo())
    doc = json.loads((tmp_path / "p" / "policy.json").read_text())
    assert doc["learner"] == "ppo" and doc["estimator"]["carry"] == 10
    assert [e["model"] for e in doc["net"]["inputs"]] == ["shooter/ball", "shooter/goal"]
    code, out, err = cli(
        "evaluate", "--shooter", tmp_path / "p", "--scenario", "shoot", "--trials", "3",
        "--out", tmp_path / "ev", "--json",
    )  # fmt: skip
    assert code == 0, err
    assert json.loads(out)["trials"] == 3
    # a policy.npz whose layer does not have the shape policy.json gives is refused
    arrays = dict(np.load(tmp_path / "p" / "policy.npz"))
    arrays["net__w1"] = arrays["net__w1"][:, :3]
    np.savez(tmp_path / "p" / "policy.npz", **arrays)
    with pytest.raises(BadInput, match="policy.npz"):
        load_policy(tmp_path / "p")


@pytest.mark.parametrize(
    "args, message",
    [
        (["--env", "log", "--data", "x.parquet"], "--env sim"),
        (["--role", "r1"], "passer or shooter"),
        (["--init-policy", "somewhere"], "somewhere: no such policy folder"),
    ],
)
def test_what_ppo_refuses(tmp_path, models, cli, args, message):
    base = ["train", "--models", models, "--out", tmp_path / "p", "--learner", "ppo"]
    role = [] if "--role" in args else ["--role", "shooter"]
    code, out, err = cli(*base, *role, *args)
    assert code == 2
    assert message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "p").exists()


def test_other_learner_names_are_refused(tmp_path, models, cli):
    code, _, err = cli(
        "train", "--models", models, "--role", "shooter", "--out", tmp_path / "p",
        "--learner", "dqn",
    )  # fmt: skip
    assert code == 2 and "--learner" in err


def test_passer_learns_with_ppo_in_the_world(tmp_path):
    models = write_role_models(tmp_path / "models", "passer", l=2)
    s = train_role(models, "passer", tmp_path / "p", workers=1, **TINY, ppo=tiny_ppo())
    assert s["complete"] and s["phases"]["ppo"]["episodes"] == 30
    policy = load_policy(tmp_path / "p")
    assert policy.role == "passer" and policy.inputs.keys == ["passer/ball", "passer/shooter"]


def test_what_needs_q_tables_refuses_a_ppo_policy(tmp_path, models, cli):
    """act, the paper learner's --init-policy and transfer read Q tables: one line, exit 2."""
    from tests.helpers.rl import write_feature_table

    train_role(models, "shooter", tmp_path / "p", workers=1, **TINY, ppo=tiny_ppo())
    table = write_feature_table(tmp_path / "t.parquet", "shooter", episodes=2, steps=5)
    runs = [
        ["act", table, "--policy", tmp_path / "p"],
        ["train", "--models", models, "--role", "shooter", "--out", tmp_path / "q",
         "--init-policy", tmp_path / "p", "--learner", "paper"],
    ]  # fmt: skip
    for args in runs:
        code, out, err = cli(*args)
        assert code == 2, (args, err)
        assert "--learner ppo policy" in err and len(err.strip().splitlines()) == 1, err
    # transfer re-learns a ppo policy online in the target world only
    transfer = ["transfer", "--models", models, "--passer", tmp_path / "p", "--shooter",
                tmp_path / "p", "--out", tmp_path / "tr"]  # fmt: skip
    for extra, message in [(["--relearn-env", "log"], "--relearn-env sim"),
                           (["--world", str(tmp_path)], "not a folder of logs")]:  # fmt: skip
        code, out, err = cli(*transfer, *extra)
        assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "tr").exists()


def test_auto_takes_ppo_where_it_can_learn_and_paper_elsewhere():
    from vslearn.rl.config import TrainConfig

    assert TrainConfig(role="shooter").learner == TrainConfig(role="passer").learner == "ppo"
    assert TrainConfig(role="shooter", env="log").learner == "paper"
    assert TrainConfig(role="robot", env="model").learner == "paper"
    assert TrainConfig(role="shooter", init_policy="p").learner == "paper"  # none there
    assert TrainConfig(role="shooter", learner="paper").learner == "paper"


def test_the_paper_learners_options_are_refused_with_ppo(tmp_path, models, cli):
    base = ["train", "--models", models, "--role", "shooter", "--out", tmp_path / "p"]
    for extra in (["--tilings", "4"], ["--restarts", "1", "--gamma", "0.9"]):
        code, _, err = cli(*base, *extra)
        assert code == 2 and len(err.strip().splitlines()) == 1, err
        assert all(flag in err for flag in extra[::2]) and "--learner paper" in err
    assert not (tmp_path / "p").exists()


def test_ppo_goes_on_from_a_ppo_policy_its_critic_first(tmp_path, models, cli):
    """--init-policy with a ppo policy (auto takes ppo): the first ppo.critic_warmup updates
    fit the fresh value net alone, so a run of only those keeps the policy net to the bit and
    moves the input moments on; a longer run learns on from it."""
    from vslearn.rl.config import TrainConfig

    first = tmp_path / "first"
    train_role(models, "shooter", first, workers=1, **TINY, ppo=tiny_ppo(candidates=1))
    assert TrainConfig(role="shooter", init_policy=str(first)).learner == "ppo"
    kw = dict(seed=5, learner="auto", init_policy=first, workers=1)
    frozen = tiny_ppo(candidates=1, critic_warmup=2)
    s = train_role(models, "shooter", tmp_path / "w", episodes=20, ppo=frozen, **kw)
    assert s["complete"] and s["learner"] == "ppo"
    a, b = dict(np.load(first / "policy.npz")), dict(np.load(tmp_path / "w" / "policy.npz"))
    assert all(np.array_equal(a[k], b[k]) for k in a if k.startswith("net__"))
    assert not np.array_equal(a["input_mean"], b["input_mean"])
    doc = json.loads((tmp_path / "w" / "policy.json").read_text())
    assert doc["estimator"]["carry"] == 10 and doc["config"]["init_policy"] == str(first)
    train_role(models, "shooter", tmp_path / "on", episodes=30, ppo=frozen, **kw)
    c = dict(np.load(tmp_path / "on" / "policy.npz"))
    assert not np.array_equal(a["net__w0"], c["net__w0"])


def test_ppo_refuses_a_policy_it_cannot_go_on_from(tmp_path, models, cli):
    paper = tmp_path / "paper"
    train_role(models, "shooter", paper, episodes=4, warmup_episodes=2, restarts=1, workers=1)
    passer_models = write_role_models(tmp_path / "pm", "passer", l=2)
    passer = tmp_path / "passer"
    train_role(passer_models, "passer", passer, workers=1, **TINY, ppo=tiny_ppo(candidates=1))
    base = ["train", "--models", models, "--role", "shooter", "--out", tmp_path / "o"]
    for policy, message in [(paper, "--learner paper policy"), (passer, "expected shooter")]:
        code, _, err = cli(*base, "--learner", "ppo", "--init-policy", policy)
        assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "o").exists()


@settings(max_examples=200, deadline=None)
@given(
    weights=st.lists(st.floats(0.0, 1e3), min_size=1, max_size=9).filter(lambda w: sum(w) > 0),
    u=st.floats(0.0, 1.0, exclude_max=True),
)
def test_draw_is_the_running_sums_search_of_numpy(weights, u):
    """The rollouts' action draw: the same action as np.cumsum and searchsorted(side="right")
    (the first whose running sum exceeds u, the last if rounding leaves every sum below it)."""
    from vslearn.rl.ppo import draw

    p = np.asarray(weights) / np.sum(weights)
    expected = int(min(np.searchsorted(np.cumsum(p), u, side="right"), len(p) - 1))
    assert draw(p, u) == expected


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), sizes=st.lists(st.integers(1, 9), min_size=2, max_size=4))
def test_the_play_step_computes_what_the_update_computes_to_the_bit(seed, sizes):
    """logits = forward's outputs, the one-row softmax = the batch softmax's row, scaled = the
    clipped standardisation: play and update see the same numbers."""
    from vslearn.rl.net import logits
    from vslearn.rl.ppo import CLIP_INPUT

    rng = np.random.default_rng(seed)
    params = init_mlp(rng, sizes, 1.0)
    x = 3.0 * rng.standard_normal((1, sizes[0]))
    assert np.array_equal(logits(params, x), forward(params, x)[0])
    z = logits(params, x)[0]
    assert np.array_equal(softmax(z), softmax(z[None])[0])
    mean, scale = rng.standard_normal(sizes[0]), rng.uniform(0.1, 2.0, sizes[0])
    expected = np.clip((x - mean) / scale, -CLIP_INPUT, CLIP_INPUT)
    assert np.array_equal(scaled(x, mean, scale), expected)
