"""The policy folder (DESIGN.md contract) and a policy that acts in the world.

A policy folder holds:

- ``policy.json``: ``format`` "vslearn.policy/1", ``role``, ``models`` (the model files it reads
  states from, copied into ``models/`` with their sha256), ``discretisation`` (per module and
  target: the model, the state components used and the number of bins), ``modules`` (name,
  targets, rewards, learning scenario, kernel radius and size), ``composite`` (the
  re-learning area's Q, or null for a single-module robot), ``schedule`` (gamma, learning rate,
  exploration), ``seed``, ``env``, ``training`` (episodes per phase, wall time, steps, updates);
- ``policy.npz``: the arrays, loaded with ``allow_pickle=False``: ``q__<module>``,
  ``visits__<module>``, ``edges__<module>__<j>`` (inner bin edges of the module's j-th target,
  components x bins-1; with tile coding ``edges__<module>__<j>__<k>`` for tiling k >= 1 and
  the tilings' rows stacked in ``q__``/``visits__``), ``kernel_mean__<module>``,
  ``kernel_cov__<module>``, ``q__composite``, ``visits__composite``;
- ``models/``: the model files; ``curves.parquet`` and ``curves.png``: learning curves.

Importing this module registers :class:`PolicyBehaviour` as the world's behaviour ``policy``.
"""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import numpy as np

from vslearn.actions import ROBOT_ACTIONS, ActionSet, action_command
from vslearn.errors import BadInput, VslearnError
from vslearn.logs.artifacts import (
    atomic_path,
    save_npz_atomic,
    write_json_atomic,
)
from vslearn.rl.discretise import Discretiser, TargetBins
from vslearn.rl.estimator import CvaModel, StateEstimator, observe
from vslearn.rl.modular import RELEARN, Kernel, ModularController, Module, ModuleSpec
from vslearn.rl.policy_check import read_policy_folder
from vslearn.rl.qlearning import QTable
from vslearn.world.behaviours import Behaviour, register_behaviour

POLICY_FORMAT = "vslearn.policy/1"


def controller_arrays(controller: ModularController) -> dict[str, np.ndarray]:
    arrays: dict[str, np.ndarray] = {}
    for i, m in enumerate(controller.modules):
        name = m.spec.name
        arrays[f"q__{name}"] = m.q.q
        arrays[f"visits__{name}"] = m.q.visits
        for j, t in enumerate(m.disc.targets):
            arrays[f"edges__{name}__{j}"] = t.edges
        for k, tiling in enumerate(m.tiles[1:], start=1):  # tile coding: the shifted bins
            for j, t in enumerate(tiling.targets):
                arrays[f"edges__{name}__{j}__{k}"] = t.edges
        if controller.kernels is not None:
            k = controller.kernels[i]
            arrays[f"kernel_mean__{name}"] = k.mean
            arrays[f"kernel_cov__{name}"] = k.cov
    if controller.composite is not None:
        arrays["q__composite"] = controller.composite.q
        arrays["visits__composite"] = controller.composite.visits
    return arrays


def controller_meta(controller: ModularController) -> dict:
    modules = []
    for i, m in enumerate(controller.modules):
        entry = m.spec.to_json()
        entry["n_states"] = m.disc.n_states
        entry["tilings"] = m.tilings
        entry["kernel"] = (
            None
            if controller.kernels is None
            else {
                "tau": controller.kernels[i].tau,
                "coverage": controller.kernels[i].coverage,
                "count": controller.kernels[i].count,
                "blocks": list(controller.kernels[i].blocks),
                "gate": controller.kernels[i].gate,
            }
        )
        modules.append(entry)
    return {
        "discretisation": {m.spec.name: m.disc.to_json() for m in controller.modules},
        "modules": modules,
        "composite": None
        if controller.composite is None
        else {"n_states": controller.composite.n_states},
    }


def build_controller(
    role: str, meta: dict, arrays: dict[str, np.ndarray], source: str | Path = "policy"
) -> ModularController:
    """Inverse of :func:`controller_meta` + :func:`controller_arrays`."""
    try:
        modules, kernels = [], []
        for entry in meta["modules"]:
            spec = ModuleSpec.from_json(entry)
            bins = meta["discretisation"][spec.name]
            tilings = int(entry.get("tilings", 1))  # absent before tile coding: one
            tiles = [
                Discretiser(
                    [
                        TargetBins(
                            b["model"],
                            np.asarray(
                                arrays[f"edges__{spec.name}__{j}" + (f"__{k}" if k else "")],
                                dtype=np.float64,
                            ),
                            int(b.get("lost_codes", 1)),
                        )
                        for j, b in enumerate(bins)
                    ]
                )
                for k in range(tilings)
            ]
            q = QTable(0, q=arrays[f"q__{spec.name}"], tilings=tilings)
            q.visits = np.asarray(arrays[f"visits__{spec.name}"], dtype=np.int64)
            modules.append(Module(spec, role, tiles[0], q, tiles[1:]))
            if entry.get("kernel"):
                kernels.append(
                    Kernel(
                        arrays[f"kernel_mean__{spec.name}"],
                        arrays[f"kernel_cov__{spec.name}"],
                        float(entry["kernel"]["coverage"]),
                        int(entry["kernel"]["count"]),
                        tuple(int(b) for b in entry["kernel"]["blocks"]),
                        float(entry["kernel"].get("gate", 0.0)),  # absent before the gate
                    )
                )
        composite = None
        if meta.get("composite"):
            composite = QTable(0, q=arrays["q__composite"], tilings=modules[0].tilings)
            composite.visits = np.asarray(arrays["visits__composite"], dtype=np.int64)
    except KeyError as exc:
        raise BadInput(source, f"policy lacks {exc}") from None
    except BadInput:
        raise
    except VslearnError as exc:  # arrays that do not fit the layout
        raise BadInput(source, str(exc)) from None
    return ModularController(modules, kernels if len(kernels) == len(modules) else None, composite)


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def copy_models(out: Path, models: dict[str, CvaModel], keys: list[str]) -> list[dict]:
    """Copy the models a policy reads into ``out/models``: policy.json's ``models`` entries."""
    (out / "models").mkdir(parents=True, exist_ok=True)
    entries = []
    for key in keys:
        model = models[key]
        name = f"{model.observer}_{model.target}.json"
        dest = out / "models" / name
        if Path(model.path).resolve() != dest.resolve():
            # a fresh temporary name (never a fixed one a planted symlink could redirect)
            with atomic_path(dest) as tmp:
                shutil.copyfile(model.path, tmp)
        entries.append(
            {
                "key": key,
                "file": f"models/{name}",
                "sha256": _sha256(dest),
                "l": model.l,
                "n": model.n,
            }
        )
    return entries


def save_policy(
    out: str | Path,
    role: str,
    models: dict[str, CvaModel],
    controller: ModularController,
    extra: dict,
    carry: int = 0,
) -> Path:
    """Write the policy folder; policy.json is written last, so it marks a complete policy.
    ``carry``: the estimators' occlusion carry-over the Q was learned with."""
    out = Path(out)
    entries = copy_models(out, models, sorted({k for m in controller.modules for k in m.keys}))
    save_npz_atomic(out / "policy.npz", **controller_arrays(controller))
    return write_policy_doc(out, role, entries, carry, {**controller_meta(controller), **extra})


def write_policy_doc(out: Path, role: str, entries: list[dict], carry: int, body: dict) -> Path:
    """policy.json of either learner, written last (it marks a complete policy): the format,
    the role, the models (``entries`` of :func:`copy_models`), the estimators, the learner's
    own ``body``, and the arrays file."""
    doc = {
        "format": POLICY_FORMAT,
        "role": role,
        "models": entries,
        "estimator": {
            "fill": True,
            "carry": int(carry),
            "state": "mu(t+1) with u~(t) = 0 (vslearn.rl.estimator)",
        },
        **body,
        "arrays": "policy.npz",
    }
    write_json_atomic(out / "policy.json", doc)
    return out


def greedy_batch(
    controller: ModularController, states: dict, rng: np.random.Generator | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(actions, area, known) of many states at once (a states dict of (N, n) arrays, as
    :func:`vslearn.rl.envs.logged_transitions` gives): the greedy action of each row as
    :meth:`ModularController.act` chooses it (exact ties broken with ``rng``, lowest index
    without), its area, and whether training updated that state's Q at all (``known``)."""
    idx = [m.index_batch(states) for m in controller.modules]
    area = controller.classify_batch(states, idx)
    n, width = len(area), controller.modules[0].q.q.shape[1]
    q = np.zeros((n, width))
    visits = np.zeros(n)
    for i, m in enumerate(controller.modules):
        rows = area == i
        q[rows] = m.q.rows(idx[i][rows])
        visits[rows] = m.q.counts(idx[i][rows]).sum(axis=-1)
    relearn = area == RELEARN
    if relearn.any():
        c = np.asarray(controller.composite_index([np.asarray(ix)[relearn] for ix in idx]))
        q[relearn] = controller.composite.rows(c)
        visits[relearn] = controller.composite.counts(c).sum(axis=-1)
    best = q == q.max(axis=1, keepdims=True)
    actions = np.argmax(best, axis=1)
    if rng is not None:
        for i in np.flatnonzero(best.sum(axis=1) > 1):
            choice = np.flatnonzero(best[i])
            actions[i] = choice[rng.integers(len(choice))]
    return actions.astype(np.int64), area, visits > 0


def own_robot_record(data, table, reward="reward") -> dict:
    """policy.json's record of your own robot's training (not a soccer robot's): the
    ``actions`` (the action set: kind, command columns, names, vectors, the scale of the
    nearest-centre distance, how they were made) and where its ``reward`` came from: a
    column (``reward``: its name) or a task file (a :class:`vslearn.rl.task.Task`: its path,
    its rules and its text verbatim)."""
    acted = data.actions >= 0
    if isinstance(reward, str):
        source = {"source": "column", "column": reward}
    else:
        source = {"source": "task", **reward.to_json(), "text": reward.text}
    return {
        "actions": data.action_set.to_json(),
        "reward": {
            **source,
            "table": None if table is None else str(table),
            "rows": int(data.n),
            "transitions": int(data.usable.sum()),
            "mean": float(data.rewards[data.usable].mean()) if data.usable.any() else 0.0,
            "logged_action_counts": np.bincount(
                data.actions[acted], minlength=len(data.action_set)
            ).tolist(),
        },
    }


class Policy:
    """A learned robot: estimators of its models and the modular controller.

    ``act(observation)`` takes the robot's Observation (or its features JSON dict, or a
    feature-table row as a dict), updates the state estimators with the previous action and
    returns an action index (0..6 for the soccer robots, 0..K-1 for your own robot's K
    actions); :meth:`command` returns the action's command vector instead (the values of
    ``actions.columns``, e.g. ``cmd_linear_x``, ``cmd_angular_z``): a robot's control loop.
    Call ``reset()`` at the start of every episode. Greedy by default (exact ties broken with
    ``rng``, or the policy's own generator ``ties``, seeded at every reset); ``epsilon`` > 0 with an
    ``rng`` gives semi-uniform exploration (the paper's 80 % learned / 20 % random).
    """

    learner = "paper"

    def __init__(
        self,
        role: str,
        models: dict[str, CvaModel],
        controller: ModularController,
        meta: dict | None = None,
        path: str = "",
    ):
        self.role = role
        self.models = models
        self.controller = controller
        self.meta = meta or {}
        self.path = path
        keys = sorted({k for m in controller.modules for k in m.keys})
        missing = [k for k in keys if k not in models]
        if missing:
            raise VslearnError(f"{path or 'policy'}: no model for {', '.join(missing)}")
        fill = bool(self.meta.get("estimator", {}).get("fill", True))
        #: occlusion carry-over of the estimators (0 in policies from before it existed)
        self.carry = int(self.meta.get("estimator", {}).get("carry", 0))
        #: the actions (the soccer robots' 7, or your own robot's from its logged commands)
        self.actions = (
            ActionSet.from_json(self.meta["actions"]) if self.meta.get("actions") else ROBOT_ACTIONS
        )
        self.estimators = {
            k: StateEstimator(models[k], fill=fill, actions=self.actions, carry=self.carry)
            for k in keys
        }
        self.reset()

    @classmethod
    def load(cls, folder: str | Path) -> Policy:
        """:func:`load_policy`."""
        return load_policy(folder)

    def reset(self) -> None:
        for est in self.estimators.values():
            est.reset()
        self._u_prev = None
        self.last_area = None
        self.ties = np.random.default_rng(int(self.meta.get("seed", 0) or 0))

    def states(self, observation) -> dict[str, np.ndarray | None]:
        return observe(self.estimators, self._u_prev, observation)

    def act(self, observation, rng: np.random.Generator | None = None, epsilon: float = 0.0) -> int:
        states = self.states(observation)
        # greedy; exact ties (states never rewarded) broken at random, as in training, so a
        # robot never freezes on "stop" just because it is action 0
        a, area, _ = self.controller.act(states, rng if rng is not None else self.ties, 0.0)
        if rng is not None and epsilon > 0 and rng.random() < epsilon:
            a = int(rng.integers(self.controller.modules[0].q.q.shape[1]))
        self.last_area = area
        self.played(a)
        return int(a)

    def command(self, observation, rng: np.random.Generator | None = None) -> np.ndarray:
        """The command vector of the action :meth:`act` chooses (the values of
        ``actions.columns``): what a robot's control loop sends, once per frame."""
        return self.actions.command(self.act(observation, rng))

    def played(self, action: int) -> None:
        """Record the action carried out: the next :meth:`states` feed the estimators its
        command (for an ``act`` of a subclass)."""
        self._u_prev = (
            action_command(action) if self.actions.robot else self.actions.command(action)
        )

    def carried_out(self, command) -> None:
        """Record the command actually carried out since the last :meth:`act` (e.g. the
        logged one, or a clipped one), instead of the chosen action's: the next
        :meth:`states` feed the estimators this command."""
        self._u_prev = np.asarray(command, dtype=np.float64)


def load_policy(folder: str | Path):
    """Read a policy folder, checked whole by :func:`vslearn.rl.policy_check.read_policy_folder`
    (policy.json, the files it names, the model files, the arrays): BadInput naming the file
    at fault."""
    files = read_policy_folder(folder)
    role = files.meta["role"]
    if files.meta.get("learner") == "ppo":
        from vslearn.rl.net_policy import NetPolicy

        return NetPolicy(role, files.models, files.meta, files.arrays, str(folder))
    controller = build_controller(role, files.meta, files.arrays, files.doc)
    try:
        return Policy(role, files.models, controller, files.meta, str(folder))
    except VslearnError as exc:  # e.g. models whose inputs are not the actions' commands
        raise BadInput(files.doc, str(exc)) from None


def load_tabular_policy(folder: str | Path, needs: str) -> Policy:
    """:func:`load_policy` of a ``--learner paper`` policy: what ``needs`` its Q tables (a
    warm start, transfer's re-learning, act's replay of logged rows) refuses a ppo policy
    with one line."""
    policy = load_policy(folder)
    if not isinstance(policy, Policy):
        raise BadInput(
            folder, f"is a --learner ppo policy; {needs} needs a --learner paper policy (Q tables)"
        )
    return policy


class PolicyBehaviour(Behaviour):
    """A learned policy folder (``vslearn train``) driving its robot from the camera features,
    with semi-uniform exploration: a random action with probability ``epsilon`` (the paper's
    data collection for transfer uses 0.2). The world's behaviour ``policy``, registered on
    importing this module."""

    name = "policy"

    def __init__(self, role: str, path: str | None = None, epsilon: float = 0.0):
        super().__init__(role)
        if path is None:
            raise ValueError("the policy behaviour needs the policy folder (path=...)")
        if not 0.0 <= epsilon <= 1.0:
            raise ValueError("epsilon must be in [0, 1]")
        self.policy = load_policy(path)
        if self.policy.role != role:
            raise BadInput(path, f"is a {self.policy.role} policy, not a {role} policy")
        self.path, self.epsilon = str(path), float(epsilon)

    def reset(self) -> None:
        self.policy.reset()

    def act(self, observation, rng: np.random.Generator) -> int:
        return int(self.policy.act(observation, rng, self.epsilon))

    def describe(self) -> dict:
        return {**super().describe(), "path": self.path, "epsilon": self.epsilon}


register_behaviour("policy", PolicyBehaviour)
