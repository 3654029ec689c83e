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
- a flipped component maps new bin b to simulation bin B-1-b; each "target lost" code maps to
  the same lost code (the last-seen side is read from the image column, not from a component);
- Q_new(x, u) = Q_sim(map(x), u) for every module (and the composite area's Q), and the
  simulation's visit counts come along as the prior's weight (:func:`set_prior`).

A module whose layout differs (other dims or bins, e.g. a new order below ``dims``) is left at
zero and reported, never silently mis-mapped.

**From data** (:func:`warm_start` with ``data``/``sim_data``, used by ``train --env log|model
--init-policy --init-mode map``; the transfer stage rebases grown models instead,
:mod:`vslearn.rl.rebase`): the logged rows of the target world give, row by
row, both the new state (new models) and the simulation state (the simulation policy's own
models on the same features). Each new state then starts at the mean, over the rows that fall
in it, of the simulation Q that the simulation robot acted on there: its module's Q, and for
the composite the Q of the area the simulation controller put the row in. This needs no
correspondence between the two bases at all (components may reorder or rotate between
identifications, orders and layouts may differ); new states with no logged row fall back to
the component mapping above when the layouts agree, else stay at zero.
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


def _target_code_map(bins: list[int], signs: np.ndarray, lost_codes: int = 1) -> np.ndarray:
    """New code -> sim code for one target's mixed-radix bins (+ the final 'lost' codes)."""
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
    return np.append(mapped, total + np.arange(lost_codes))


def state_map(
    new: Discretiser, sim: Discretiser, signs: dict[str, np.ndarray]
) -> np.ndarray | None:
    """New module state index -> sim module state index, or None when the layouts differ."""
    if new.keys != sim.keys:
        return None
    per_target = []
    for tn, ts in zip(new.targets, sim.targets, strict=True):
        if tn.bins_per_dim != ts.bins_per_dim or tn.lost_codes != ts.lost_codes:
            return None
        per_target.append(
            _target_code_map(tn.bins_per_dim, signs.get(tn.key, np.ones(tn.dims)), tn.lost_codes)
        )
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


def row_mean(index: np.ndarray, rows: np.ndarray, n_states: int):
    """Per state: the mean of ``rows`` (N, A) over the rows whose state is ``index``; the mask
    of states that have rows."""
    index = np.asarray(index, dtype=np.int64)
    counts = np.bincount(index, minlength=n_states).astype(np.float64)
    out = np.zeros((n_states, rows.shape[1]))
    for a in range(rows.shape[1]):
        out[:, a] = np.bincount(index, weights=rows[:, a], minlength=n_states)
    hit = counts > 0
    out[hit] /= counts[hit, None]
    return out, hit


def _prior_from_rows(table, index, q_rows, n_rows, fallback=None) -> float:
    """Set ``table``'s prior from per-row simulation Q and visits; returns the share of states
    with rows (the rest: ``fallback`` (q, visits) or left as they are). With tilings every
    tiling's bin of a row gets that row's values."""
    rows = table.flat_rows(index)
    if rows.ndim == 2:
        q_rows = np.repeat(q_rows, rows.shape[1], axis=0)
        n_rows = np.repeat(n_rows, rows.shape[1], axis=0)
    q, hit = row_mean(rows.reshape(-1), q_rows, table.q.shape[0])
    n, _ = row_mean(rows.reshape(-1), n_rows.astype(np.float64), table.q.shape[0])
    if fallback is not None:
        q[~hit], n[~hit] = fallback[0][~hit], fallback[1][~hit]
    else:
        q[~hit], n[~hit] = table.q[~hit], table.visits[~hit]
    set_prior(table, q, np.rint(n).astype(np.int64))
    return float(hit.mean())


def sim_acting_rows(sim_controller, sim_states: dict):
    """Per logged row, the simulation controller's Q row and visits it would act on."""
    idx = [m.index_batch(sim_states) for m in sim_controller.modules]
    area = (
        sim_controller.classify_batch(sim_states, idx)
        if sim_controller.composite is not None
        else np.zeros(len(idx[0]), dtype=np.int64)
    )
    q = np.zeros((len(area), sim_controller.modules[0].q.q.shape[1]))
    n = np.zeros_like(q)
    for i, m in enumerate(sim_controller.modules):
        sel = area == i
        q[sel], n[sel] = m.q.rows(idx[i][sel]), m.q.counts(idx[i][sel])
    if sim_controller.composite is not None:
        sel = area < 0
        c = np.asarray(sim_controller.composite_index(idx))[sel]
        q[sel], n[sel] = sim_controller.composite.rows(c), sim_controller.composite.counts(c)
    return q, n


def warm_start(
    controller, sim_policy, new_models: dict, data: dict | None = None, sim_data: dict | None = None
) -> list[str]:
    """Copy ``sim_policy``'s Q into ``controller``; returns notes.

    Without data, through the component state map; with ``data`` (states of the logged rows
    under the new models) and ``sim_data`` (the same rows under the simulation models), from
    the rows (module docstring), the state map filling states without rows.
    """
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
            if module.tilings == 1 and sim_module.tilings == 1:  # shifted bins do not map
                mapping = state_map(module.disc, sim_module.disc, signs)
        maps.append(mapping)
        fallback = (
            None if mapping is None else (sim_module.q.q[mapping], sim_module.q.visits[mapping])
        )
        if data is not None and sim_module is not None:
            sim_idx = sim_module.index_batch(sim_data)
            share = _prior_from_rows(
                module.q,
                module.index_batch(data),
                sim_module.q.rows(sim_idx),
                sim_module.q.counts(sim_idx),
                fallback,
            )
            notes.append(
                f"{module.spec.name}: Q from simulation through the logged rows "
                f"({share:.0%} of the states; the rest "
                + ("by the component map)" if mapping is not None else "at 0)")
            )
            continue
        if mapping is None:
            notes.append(
                f"{module.spec.name}: layout differs from the simulation policy; Q starts at 0"
            )
            continue
        set_prior(module.q, *fallback)
        flipped = {k: int((s < 0).sum()) for k, s in signs.items() if (s < 0).any()}
        notes.append(
            f"{module.spec.name}: Q from simulation"
            + (f" (flipped components: {flipped})" if flipped else "")
        )
    sim_comp = sim_policy.controller.composite
    if controller.composite is not None and sim_comp is not None and data is not None:
        q_rows, n_rows = sim_acting_rows(sim_policy.controller, sim_data)
        idx = [m.index_batch(data) for m in controller.modules]
        init = (controller.composite.q.copy(), controller.composite.visits.copy())
        share = _prior_from_rows(
            controller.composite, controller.composite_index(idx), q_rows, n_rows, init
        )
        notes.append(
            f"composite: Q from simulation through the logged rows ({share:.0%} of the states)"
        )
        return notes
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


def continue_from(policy):
    """The policy's own controller, each Q table its own prior (weighted by its visits), so
    new data refine it in proportion to the evidence (:func:`set_prior`)."""
    controller = policy.controller
    for _, table in controller.tables():
        set_prior(table, table.q.copy(), table.visits.copy())
    return controller


def cap_prior(tables, cap: float | None) -> None:
    """Let the prior count as at most ``cap`` samples per state-action (None: its visits).

    The simulation's visit counts run to thousands, so 100 target-world episodes could never
    move a Q that weighs them all; a cap lets the new data decide where they are plentiful
    while rare actions stay near the simulation value (shrinkage against the optimizer's curse).
    """
    if cap is None:
        return
    for table in tables:
        if getattr(table, "prior_n", None) is not None:
            table.prior_n = np.minimum(table.prior_n, float(cap))
            table.visits[:] = np.minimum(table.visits, int(cap))


def inherit(config, policy):
    """``config`` with the settings it leaves open (``None``: dims, bins, lost codes, tilings,
    the shaping weight) taken from ``policy``, whose Q was learned with them."""
    import dataclasses

    from vslearn.rl.discretise import bins_for_column
    from vslearn.rl.estimator import column_component
    from vslearn.rl.qlearning import Schedule

    first = policy.controller.modules[0].disc.targets[0]
    values = {}
    if config.bins is None:  # in (distance, column) order, as --bins gives them
        column = column_component(policy.models[first.key], first.dims)
        values["bins"] = bins_for_column(first.bins_per_dim, first.dims, column)
    if config.dims is None:
        values["dims"] = first.dims
    if config.lost_codes is None:
        values["lost_codes"] = first.lost_codes
    if config.tilings is None:
        values["tilings"] = policy.controller.tilings
    if config.carry is None:
        values["carry"] = policy.carry
    if config.schedule.shaping is None:  # its Q holds that shaping; older policies: unshaped
        saved = policy.meta.get("config", {}).get("schedule", {})
        values["schedule"] = dataclasses.replace(
            config.schedule, shaping=float(Schedule.from_json(saved).shaping)
        )
    return dataclasses.replace(config, **values)


class WarmStart:
    """A run that starts from a policy (``--init-policy``), in one of three modes:

    ``map`` builds new modules on the new models and maps the policy's Q onto them
    (:func:`warm_start`, through the logged rows when there are any); ``continue`` goes on
    with the policy itself (same models); ``rebase`` goes on with it on the models whose order
    grew, rebased onto its state basis (:mod:`vslearn.rl.rebase`).
    """

    def __init__(self, policy, mode: str, prior_cap: float | None):
        self.policy, self.mode, self.prior_cap = policy, mode, prior_cap
        self.rebased: dict = {}
        self.rows: tuple = ()  # (new states, policy states) of the logged rows, for map

    @classmethod
    def load(cls, config, models: dict, models_dir, data, log) -> tuple[WarmStart, dict]:
        """The warm start of ``config`` and the models the run learns on."""
        from vslearn.errors import BadInput
        from vslearn.rl.policy import load_tabular_policy

        policy = load_tabular_policy(config.init_policy, "--init-policy")
        if policy.role != config.role:
            raise BadInput(
                config.init_policy, f"policy role is {policy.role!r}, expected {config.role}"
            )
        start = cls(policy, config.init_mode, config.prior_cap)
        if start.mode == "continue":
            for key, model in models.items():
                own = policy.models.get(key)
                if own is None or own.raw != model.raw:
                    raise BadInput(
                        models_dir,
                        f"model {key} is not the one of the --init-policy; --init-mode "
                        "continue needs the policy's own models (its models/ folder)",
                    )
        if start.mode == "rebase":
            from vslearn.rl.rebase import rebase_onto_policy

            models, start.rebased, notes = rebase_onto_policy(policy, models, data, config.role)
            for note in notes:
                log(f"train: rebase: {note}")
        return start, models

    def use_rows(self, data, dataset, role: str, source) -> None:
        """``map`` from data: the logged rows under the policy's own models too."""
        if self.mode != "map" or dataset is None:
            return
        from vslearn.rl.envs import logged_transitions
        from vslearn.rl.setup import role_models

        sim_rows = logged_transitions(
            data, role, role_models(self.policy.models, role, source), carry=self.policy.carry
        )
        self.rows = (dataset.states, sim_rows.states)

    def controller(self, build, models: dict, log):
        """The starting controller: ``build()`` (new modules) with the Q mapped, or the
        policy's own one."""
        if self.mode in ("continue", "rebase"):
            controller = continue_from(self.policy)
            if self.mode == "rebase":
                from vslearn.rl.rebase import shift_states

                shift_states(controller, {k: r.offset for k, r in self.rebased.items()})
            cap_prior([t for _, t in controller.tables()], self.prior_cap)
            return controller
        controller = build()
        for note in warm_start(controller, self.policy, models, *self.rows):
            log(f"train: warm start: {note}")
        cap_prior([t for _, t in controller.tables()], self.prior_cap)
        return controller

    def composite_hook(self, models: dict, log):
        """``map``: a callback that gives the composite Q of a controller the policy's
        composite, the learned module Qs staying (None in the other modes)."""
        if self.mode != "map":
            return None

        def on_composite(ctl):
            kept = [(m.q.q.copy(), m.q.visits.copy()) for m in ctl.modules]
            notes = warm_start(ctl, self.policy, models, *self.rows)
            for m, (q, visits) in zip(ctl.modules, kept, strict=True):
                m.q.q[:], m.q.visits[:] = q, visits
            cap_prior([ctl.composite], self.prior_cap)
            for note in notes:
                if note.startswith("composite"):
                    log(f"train: warm start: {note}")

        return on_composite

    def save_models(self, models: dict, folder) -> dict:
        """``rebase``: write the rebased model files into ``folder`` (with the policy, so a
        failed run leaves none); returns the models with them."""
        from pathlib import Path

        from vslearn.rl.rebase import save_rebased

        if self.mode != "rebase":
            return models
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        models = dict(models)
        for key, done in self.rebased.items():
            models[key] = save_rebased(done, folder / Path(done.model.path).name)
        return models
