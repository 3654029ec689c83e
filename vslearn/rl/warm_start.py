"""Initialise a robot's new Q tables from its simulation Q (the paper's transfer, section 6.2).

After re-identification in the real world, a model's state vector is a new basis: its order n
may have grown and CVA fixes each canonical variate only up to its sign. A module's Q is
indexed by bins of the *leading* ``dims`` components of each target's state (the most
predictive ones, :mod:`vslearn.rl.discretise`), and bins are quantiles of the visited states,
so bin b of component j means "the b-th quantile band of the j-th canonical variate" in
either world. The mapping is therefore:

- component j of the new model corresponds to component j of the simulation model; its sign
  is aligned by the output direction it drives, sign(<s_out * C_sim[:, j], s_out * C_new[:, j]>)
  over the outputs both models share (no data needed);
- a flipped component maps new bin b to simulation bin B-1-b; "target lost" maps to "lost";
- Q_new(x, u) = Q_sim(map(x), u) for every module (and the composite area's Q), and the
  simulation's visit counts come along as the prior's weight (:func:`set_prior`).

A module whose layout differs (other dims or bins, e.g. a new order below ``dims``) is left at
zero and reported, never silently mis-mapped.
"""

from __future__ import annotations

import numpy as np

from vslearn.rl.discretise import Discretiser


def component_signs(sim_model, new_model, dims: int) -> np.ndarray:
    """+1/-1 per leading component: does new component j point where sim component j did?"""
    shared = [c for c in new_model.outputs if c in sim_model.outputs]
    i_new = [new_model.outputs.index(c) for c in shared]
    i_sim = [sim_model.outputs.index(c) for c in shared]
    signs = np.ones(dims)
    for j in range(min(dims, sim_model.n, new_model.n)):
        a = sim_model.output_scale[i_sim] * sim_model.C[i_sim, j]
        b = new_model.output_scale[i_new] * new_model.C[i_new, j]
        signs[j] = -1.0 if float(a @ b) < 0 else 1.0
    return signs


def _target_code_map(bins: list[int], signs: np.ndarray) -> np.ndarray:
    """New code -> sim code for one target's mixed-radix bins (+ the final 'lost' code)."""
    total = int(np.prod(bins))
    codes = np.arange(total)
    digits = []
    rest = codes.copy()
    for b in reversed(bins):
        digits.append(rest % b)
        rest //= b
    digits = digits[::-1]
    mapped = np.zeros(total, dtype=np.int64)
    for d, (b, digit) in enumerate(zip(bins, digits, strict=True)):
        mapped = mapped * b + (b - 1 - digit if signs[d] < 0 else digit)
    return np.append(mapped, total)


def state_map(
    new: Discretiser, sim: Discretiser, signs: dict[str, np.ndarray]
) -> np.ndarray | None:
    """New module state index -> sim module state index, or None when the layouts differ."""
    if new.keys != sim.keys:
        return None
    per_target = []
    for tn, ts in zip(new.targets, sim.targets, strict=True):
        if tn.bins_per_dim != ts.bins_per_dim:
            return None
        per_target.append(_target_code_map(tn.bins_per_dim, signs.get(tn.key, np.ones(tn.dims))))
    index = np.zeros(1, dtype=np.int64)
    for codes in per_target:
        index = (index[:, None] * len(codes) + codes[None, :]).reshape(-1)
    return index


def set_prior(table, q: np.ndarray, visits: np.ndarray) -> None:
    """Start ``table`` at the simulation values, which count as ``visits`` earlier samples.

    Online updates then average new targets with the simulation's (alpha = 1/(1 + visits));
    replay sweeps (:func:`vslearn.rl.qlearning.batch_update`) combine the prior and the new
    targets by their counts, so the new data refines the simulation Q in proportion to the
    evidence instead of replacing it at its first visit.
    """
    table.q[:] = q
    table.visits[:] = visits
    table.prior_q = q.copy()
    table.prior_n = visits.astype(np.float64)


def warm_start(controller, sim_policy, new_models: dict) -> list[str]:
    """Copy ``sim_policy``'s Q into ``controller`` through the state map; returns notes."""
    notes = []
    sim_modules = {m.spec.name: m for m in sim_policy.controller.modules}
    maps = []
    for module in controller.modules:
        sim_module = sim_modules.get(module.spec.name)
        mapping = None
        if sim_module is not None:
            signs = {
                t.key: component_signs(sim_policy.models[t.key], new_models[t.key], t.dims)
                for t in module.disc.targets
                if t.key in sim_policy.models and t.key in new_models
            }
            mapping = state_map(module.disc, sim_module.disc, signs)
        maps.append(mapping)
        if mapping is None:
            notes.append(
                f"{module.spec.name}: layout differs from the simulation policy; Q starts at 0"
            )
            continue
        set_prior(module.q, sim_module.q.q[mapping], sim_module.q.visits[mapping])
        flipped = {k: int((s < 0).sum()) for k, s in signs.items() if (s < 0).any()}
        notes.append(
            f"{module.spec.name}: Q from simulation"
            + (f" (flipped components: {flipped})" if flipped else "")
        )
    sim_comp = sim_policy.controller.composite
    if (
        controller.composite is not None
        and sim_comp is not None
        and all(m is not None for m in maps)
    ):
        radix = [len(m) for m in maps]
        index = np.zeros(1, dtype=np.int64)
        for m, r_sim in zip(
            maps, [sm.disc.n_states for sm in sim_policy.controller.modules], strict=True
        ):
            index = (index[:, None] * r_sim + m[None, :]).reshape(-1)
        if len(index) == controller.composite.q.shape[0] and int(np.prod(radix)) == len(index):
            set_prior(controller.composite, sim_comp.q[index], sim_comp.visits[index])
            notes.append("composite: Q from simulation")
    return notes
