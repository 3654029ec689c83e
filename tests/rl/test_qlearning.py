"""Q-learning reaches the exact optimal Q of small known MDPs; bins behave."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vslearn.errors import VslearnError
from vslearn.rl.discretise import Discretiser, TargetBins, fit_edges
from vslearn.rl.qlearning import QTable, Schedule, batch_update, td_targets

GAMMA = 0.9


def chain_mdp():
    """5 states in a row, 2 actions (0 left, 1 right); reaching state 4 pays 1 and ends;
    action 0 in state 0 pays 0.05 and stays (a trap with a smaller, repeated reward)."""
    S, A = 5, 2
    nxt = np.zeros((S, A), dtype=int)
    rew = np.zeros((S, A))
    term = np.zeros((S, A), dtype=bool)
    for s in range(S):
        nxt[s, 0], nxt[s, 1] = max(s - 1, 0), min(s + 1, S - 1)
    rew[0, 0] = 0.05
    rew[3, 1] = 1.0
    term[3, 1] = True
    return nxt, rew, term


def value_iteration(nxt, rew, term, gamma=GAMMA, iters=2000):
    q = np.zeros(rew.shape)
    for _ in range(iters):
        q = rew + gamma * np.where(term, 0.0, q.max(axis=1)[nxt])
    return q


def test_online_q_learning_reaches_the_exact_optimal_q():
    nxt, rew, term = chain_mdp()
    q_star = value_iteration(nxt, rew, term)
    table = QTable(5, 2)
    sched = Schedule(gamma=GAMMA, alpha0=1.0, alpha_min=1.0)  # deterministic MDP: alpha = 1
    rng = np.random.default_rng(0)
    for _ in range(3000):
        s = int(rng.integers(0, 4))  # exploring starts
        for _ in range(20):
            a = table.act(s, rng, epsilon=0.5)
            target = rew[s, a] + (0.0 if term[s, a] else GAMMA * table.value(nxt[s, a]))
            table.update(s, a, target, sched)
            if term[s, a]:
                break
            s = nxt[s, a]
    np.testing.assert_allclose(table.q[:4], q_star[:4], atol=1e-9)
    # the optimal policy: right everywhere except the trap is worse than the goal from state 0
    assert list(table.q[:4].argmax(axis=1)) == list(q_star[:4].argmax(axis=1)) == [1, 1, 1, 1]


def test_replay_sweeps_reach_the_optimal_q_of_the_logged_stochastic_mdp():
    rng = np.random.default_rng(1)
    S, A, N = 6, 3, 20_000
    P = rng.dirichlet(np.ones(S), size=(S, A))
    R = rng.standard_normal((S, A))
    s = rng.integers(S, size=N)
    a = rng.integers(A, size=N)
    s2 = np.array([rng.choice(S, p=P[i, j]) for i, j in zip(s, a, strict=True)])
    terminal = rng.random(N) < 0.05
    r = R[s, a]
    # the empirical MDP of the log, solved exactly
    counts = np.zeros((S, A, S))
    np.add.at(counts, (s[~terminal], a[~terminal], s2[~terminal]), 1.0)
    n_sa = np.bincount(s * A + a, minlength=S * A).reshape(S, A)
    p_hat = counts / n_sa[:, :, None]
    q_star = np.zeros((S, A))
    for _ in range(3000):
        q_star = R + GAMMA * (p_hat @ q_star.max(axis=1))
    table = QTable(S, A)
    sched = Schedule(gamma=GAMMA, alpha0=1.0, alpha_min=1.0)
    for _ in range(400):
        batch_update(table, s, a, td_targets(r, table.value(s2), terminal, GAMMA), sched)
    np.testing.assert_allclose(table.q, q_star, atol=1e-9)


def test_learning_rate_and_exploration_schedules():
    sched = Schedule(alpha0=0.5, alpha_min=0.05, alpha_tau=10, epsilon0=0.3, epsilon_min=0.02)
    assert sched.alpha(0) == 0.5 and sched.alpha(10) == 0.25 and sched.alpha(10_000) == 0.05
    assert sched.epsilon(0.0) == 0.3 and abs(sched.epsilon(1.0) - 0.02) < 1e-12
    assert Schedule(exploration="semi-uniform", epsilon0=0.2).epsilon(0.9) == 0.2
    with pytest.raises(VslearnError, match="exploration"):
        Schedule(exploration="softmax")
    with pytest.raises(VslearnError, match="gamma"):
        Schedule(gamma=1.5)


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    dims=st.integers(1, 3),
    bins=st.integers(1, 6),
    method=st.sampled_from(["quantile", "uniform"]),
)
def test_bins_cover_every_state_and_respect_order(seed, dims, bins, method):
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((200, 4)) * rng.uniform(0.1, 10, size=4)
    edges = fit_edges(x, dims, bins, method)
    assert edges.shape == (dims, bins - 1)
    tb = TargetBins("shooter/ball", edges)
    disc = Discretiser([tb, TargetBins("shooter/goal", edges)])
    probe = rng.standard_normal((50, 4)) * 20
    probe[::7] = np.nan  # lost rows
    codes = tb.code(probe)
    assert codes.min() >= 0 and codes.max() < tb.codes
    assert np.all(codes[::7] == tb.lost_code)
    idx = disc.index({"shooter/ball": probe, "shooter/goal": probe[::-1]})
    assert idx.min() >= 0 and idx.max() < disc.n_states
    # one step at a time gives the same index
    i = 3
    one = disc.index_one(
        {
            "shooter/ball": None if np.isnan(probe[i, 0]) else probe[i],
            "shooter/goal": None if np.isnan(probe[::-1][i, 0]) else probe[::-1][i],
        }
    )
    assert one == idx[i]
    # monotone in the first component
    line = np.zeros((100, 4))
    line[:, 0] = np.linspace(-50, 50, 100)
    c = tb.code(line) // (tb.bins ** (dims - 1))
    assert np.all(np.diff(c) >= 0)
    if method == "quantile" and bins > 1:  # about equal shares of the data in each bin
        share = np.bincount(np.searchsorted(edges[0], x[:, 0], side="right"), minlength=bins) / len(
            x
        )
        assert share.max() - share.min() < 0.1


def test_held_segments_group_rows_like_the_online_learner():
    from vslearn.rl.learner import held_segments

    key = np.array([0, 0, 0, 1, 1, 1, 1, 1, 2, 2])
    act = np.array([3, 3, 3, 3, 3, 5, 5, 5, 5, 5])
    has_next = np.ones(10, dtype=bool)
    has_next[6] = False  # episode break after row 6
    done = np.zeros(10, dtype=bool)
    seg, pos, first, last = held_segments(key, act, has_next, done, hold_max=2)
    # runs: [0,1,2] (state 0, a 3), [3,4] (state 1, a 3), [5,6] (a 5), [7] (new episode), [8,9]
    # cut at hold_max = 2: [0,1] [2] [3,4] [5,6] [7] [8,9]
    assert list(first) == [0, 2, 3, 5, 7, 8] and list(last) == [1, 2, 4, 6, 7, 9]
    assert list(pos) == [0, 1, 0, 0, 1, 0, 1, 0, 0, 1]
    assert list(seg) == [0, 0, 1, 2, 2, 3, 3, 4, 5, 5]


def test_bins_per_component():
    x = np.random.default_rng(0).standard_normal((300, 3))
    edges = fit_edges(x, 2, [3, 5])
    tb = TargetBins("passer/ball", edges)
    assert tb.bins_per_dim == [3, 5] and tb.codes == 16 and tb.bins == [3, 5]
    codes = tb.code(x)
    assert codes.max() == 14 and len(np.unique(codes)) == 15
    with pytest.raises(VslearnError):
        fit_edges(x, 2, [0])


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), bins=st.integers(1, 4))
def test_lost_codes_tell_the_last_seen_side_apart(seed, bins):
    from vslearn.rl.discretise import side_key

    rng = np.random.default_rng(seed)
    x = rng.standard_normal((100, 2))
    edges = fit_edges(x, 2, bins)
    three, one = TargetBins("shooter/ball", edges, 3), TargetBins("shooter/ball", edges)
    assert three.codes == one.codes + 2 == bins**2 + 3
    probe = rng.standard_normal((60, 2))
    probe[::3] = np.nan
    sides = rng.integers(0, 3, size=60)
    codes = three.code(probe, sides)
    np.testing.assert_array_equal(codes[::3], three.lost_code + sides[::3])  # one code per side
    visible = np.ones(60, dtype=bool)
    visible[::3] = False
    np.testing.assert_array_equal(codes[visible], one.code(probe)[visible])  # sides only when lost
    assert np.all(one.code(probe, sides)[::3] == one.lost_code)  # one code: the side is ignored
    disc = Discretiser([three])
    batch = disc.index({"shooter/ball": probe, side_key("shooter/ball"): sides})
    for i in (0, 1, 3):
        s = None if i % 3 == 0 else probe[i]
        assert (
            disc.index_one({"shooter/ball": s, side_key("shooter/ball"): int(sides[i])}) == batch[i]
        )
    assert disc.index_one({"shooter/ball": None}) == three.lost_code  # no side given: unseen
    with pytest.raises(VslearnError, match="lost_codes"):
        TargetBins("shooter/ball", edges, 2)
