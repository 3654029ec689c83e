"""How well a rebased model reproduces the simulation policy's states on the logged rows.

For a transfer folder (its ``features.parquet`` and re-identified ``models/``) and the
simulation policy of one robot: each target whose order grew is rebased onto the policy's
model (:mod:`vslearn.rl.rebase`, what ``transfer`` does), and every module of the policy
indexes the logged rows twice, the simulation policy on the simulation states and the
rebased policy (bins moved by the intercept) on the rebased states. Printed: the rebase
notes (R^2 per simulation component) and per module the share of rows in the same state and
with the same greedy action. ``--no-intercept`` drops the fit's intercept, for comparison.

    python benchmarks/rebase_agreement.py --transfer TRANSFER_DIR --policy STUDY_DIR/shooter
"""

from __future__ import annotations

import argparse

import numpy as np

from vslearn.rl.envs import logged_transitions
from vslearn.rl.estimator import load_models
from vslearn.rl.policy import load_policy
from vslearn.rl.rebase import rebase_onto_policy, shift_states


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--transfer", required=True, help="a transfer output folder")
    ap.add_argument("--policy", required=True, help="the simulation policy of one robot")
    ap.add_argument("--no-intercept", action="store_true")
    args = ap.parse_args()
    sim, rebased = load_policy(args.policy), load_policy(args.policy)
    role = sim.role
    features = f"{args.transfer}/features.parquet"
    new_models = load_models(f"{args.transfer}/models")
    models, done, notes = rebase_onto_policy(
        rebased, new_models, features, role, intercept=not args.no_intercept
    )
    print("\n".join(notes))
    shift_states(rebased.controller, {k: r.offset for k, r in done.items()})
    mine = lambda ms: {k: m for k, m in ms.items() if m.observer == role}  # noqa: E731
    rows_sim = logged_transitions(features, role, mine(sim.models)).states
    rows_new = logged_transitions(features, role, mine(models)).states
    for m_sim, m_new in zip(sim.controller.modules, rebased.controller.modules, strict=True):
        i_sim, i_new = m_sim.index_batch(rows_sim), m_new.index_batch(rows_new)
        greedy = m_sim.q.q[i_sim].argmax(axis=1) == m_new.q.q[i_new].argmax(axis=1)
        print(
            f"{m_sim.spec.name}: same state on {np.mean(i_sim == i_new):.3f} of "
            f"{len(i_sim)} rows, same greedy action on {greedy.mean():.3f}"
        )


if __name__ == "__main__":
    main()
