"""Warm start of the new Q from the simulation Q: the state map is a sign-aware bijection."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from vslearn.rl.discretise import Discretiser, TargetBins
from vslearn.rl.warm_start import state_map


def _disc(bins_per_target: list[list[int]], lost_codes: int = 1) -> Discretiser:
    targets = []
    for i, bins in enumerate(bins_per_target):
        width = max(bins) - 1
        edges = np.full((len(bins), width), np.inf)
        for d, b in enumerate(bins):
            edges[d, : b - 1] = np.arange(1, b)
        targets.append(TargetBins(f"shooter/t{i}", edges, lost_codes))
    return Discretiser(targets)


layouts = st.lists(st.lists(st.integers(1, 4), min_size=1, max_size=3), min_size=1, max_size=2)


@given(layouts, st.sampled_from([1, 3]), st.data())
@settings(max_examples=60, deadline=None)
def test_state_map_is_a_bijection_and_flips_are_involutions(layout, lost_codes, data):
    disc = _disc(layout, lost_codes)
    signs = {
        t.key: np.array(
            data.draw(st.lists(st.sampled_from([-1.0, 1.0]), min_size=t.dims, max_size=t.dims))
        )
        for t in disc.targets
    }
    mapping = state_map(disc, disc, signs)
    assert mapping is not None and len(mapping) == disc.n_states
    assert sorted(mapping.tolist()) == list(range(disc.n_states))
    np.testing.assert_array_equal(mapping[mapping], np.arange(disc.n_states))
    identity = state_map(disc, disc, {k: np.ones_like(v) for k, v in signs.items()})
    np.testing.assert_array_equal(identity, np.arange(disc.n_states))


def test_flipped_component_maps_states_to_mirrored_bins_and_lost_to_lost():
    disc = _disc([[3]])
    mapping = state_map(disc, disc, {"shooter/t0": np.array([-1.0])})
    # codes: bins 0, 1, 2, then "lost" = 3
    assert mapping.tolist() == [2, 1, 0, 3]
    states = np.array([[0.5], [1.5], [2.5], [np.nan]])
    mirrored = np.array([[2.5], [1.5], [0.5], [np.nan]])
    np.testing.assert_array_equal(
        mapping[disc.index({"shooter/t0": states})], disc.index({"shooter/t0": mirrored})
    )


def test_lost_codes_map_to_themselves():
    disc = _disc([[3]], lost_codes=3)
    mapping = state_map(disc, disc, {"shooter/t0": np.array([-1.0])})
    assert mapping.tolist() == [2, 1, 0, 3, 4, 5]  # unseen, lost low, lost high stay put


def test_other_layout_is_not_mapped():
    assert state_map(_disc([[3]], 3), _disc([[3]], 1), {}) is None
    assert state_map(_disc([[3, 3]]), _disc([[3, 4]]), {}) is None
    assert state_map(_disc([[3]]), _disc([[3], [2]]), {}) is None


def test_prior_weighs_the_simulation_q_by_its_visits():
    from vslearn.rl.qlearning import QTable, Schedule, batch_update
    from vslearn.rl.warm_start import set_prior

    table = QTable(2, 2)
    set_prior(table, np.array([[1.0, 0.0], [0.0, 0.0]]), np.array([[3, 0], [0, 0]]))
    S, A = np.array([0, 1, 1]), np.array([0, 1, 1])
    for _ in range(3):  # fitted sweeps with fixed targets settle at the count-weighted mean
        batch_update(table, S, A, np.array([5.0, 2.0, 4.0]), Schedule())
    assert table.q[0, 0] == (3 * 1.0 + 5.0) / 4  # prior of 3 visits and one new target
    assert table.q[1, 1] == 3.0  # no prior: the mean of the new targets
    assert table.q[0, 1] == 0.0 and table.q[1, 0] == 0.0  # never visited: the prior stays


def test_warm_start_from_logged_rows_follows_the_simulation_policy_in_any_basis():
    """New models whose components come reordered and negated (a basis the component map
    cannot align): through the logged rows the new greedy policy is the simulation's on
    every row."""
    from types import SimpleNamespace

    from vslearn.rl.discretise import fit_discretiser
    from vslearn.rl.modular import ROLE_MODULES, ModularController, Module
    from vslearn.rl.warm_start import warm_start

    rng = np.random.default_rng(4)
    keys = ["passer/ball", "passer/shooter"]
    sim_states = {k: rng.standard_normal((401, 2)) for k in keys}  # no edge on a row
    sim_states["passer/ball"][::5] = np.nan  # lost rows
    new_states = {k: -v[:, ::-1] for k, v in sim_states.items()}  # reordered and negated

    def controller(states):
        disc = fit_discretiser(states, keys, 2, 3, lost_codes=3)
        return ModularController([Module(ROLE_MODULES["passer"][0], "passer", disc)])

    sim, new = controller(sim_states), controller(new_states)
    sim_module = sim.modules[0]
    sim_module.q.q[:] = rng.standard_normal(sim_module.q.q.shape)
    sim_module.q.visits[:] = 7
    notes = warm_start(new, SimpleNamespace(controller=sim, models={}), {}, new_states, sim_states)
    assert "through the logged rows" in notes[0]
    s_new = new.modules[0].index_batch(new_states)
    s_sim = sim_module.index_batch(sim_states)
    # components 0, 1 of the new basis are the negated components 1, 0 of the simulation one
    # and the bins are quantiles, so each new state holds the rows of one simulation state
    np.testing.assert_array_equal(
        new.modules[0].q.q[s_new].argmax(axis=1), sim_module.q.q[s_sim].argmax(axis=1)
    )
    assert np.all(new.modules[0].q.prior_n[s_new] == 7)


def test_too_few_new_samples_keep_the_prior():
    from vslearn.rl.qlearning import QTable, Schedule, batch_update
    from vslearn.rl.warm_start import set_prior

    table = QTable(2, 2)
    set_prior(table, np.array([[1.0, 0.0], [0.0, 0.5]]), np.array([[3, 0], [0, 1]]))
    S, A = np.array([0, 1, 1]), np.array([0, 1, 1])
    batch_update(table, S, A, np.array([5.0, 2.0, 4.0]), Schedule(), min_count=2)
    assert table.q[0, 0] == 1.0  # one new sample: the prior stands
    assert table.q[1, 1] == (1 * 0.5 + 2.0 + 4.0) / 3  # two: prior and data by their counts
    cold = QTable(2, 2)  # no prior: every sample counts, whatever min_count
    batch_update(cold, S, A, np.array([5.0, 2.0, 4.0]), Schedule(), min_count=2)
    assert cold.q[0, 0] == 5.0


def test_an_untried_action_does_not_overtake_the_prior_choice():
    """The target world is harder: the data lower the prior's (tried) choice below an
    alternative the data never tried; the greedy choice stays with the tried one."""
    from vslearn.rl.qlearning import QTable, Schedule, batch_update
    from vslearn.rl.warm_start import set_prior

    table = QTable(2, 3)
    set_prior(table, np.array([[0.8, 0.7, 0.1], [0.5, 0.0, 0.0]]), np.full((2, 3), 5))
    S = np.zeros(40, dtype=np.int64)
    A = np.r_[np.zeros(30, dtype=np.int64), np.full(10, 2)]
    targets = np.r_[np.full(30, 0.2), np.full(10, 0.3)]  # both tried actions come out low
    batch_update(table, S, A, targets, Schedule(), min_count=10)
    assert table.q[0, 0] < 0.7  # the tried choice fell below the untried action's prior
    assert table.q[0].argmax() == 0  # the best tried action is greedy, not the untried one
    assert table.q[0, 1] < table.q[0, 0] and table.q[0, 2] < table.q[0, 0]
    np.testing.assert_array_equal(table.q[1], [0.5, 0.0, 0.0])  # a state without rows: as it was
    # with min_count 1 (no restriction) the untried action would have taken over
    free = QTable(2, 3)
    set_prior(free, np.array([[0.8, 0.7, 0.1], [0.5, 0.0, 0.0]]), np.full((2, 3), 5))
    batch_update(free, S, A, targets, Schedule(), min_count=1)
    assert free.q[0].argmax() == 1
