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

from vslearn.actions import action_command
from vslearn.errors import BadInput, VslearnError
from vslearn.logs.artifacts import load_npz, read_versioned_json, save_npz_atomic, write_json_atomic
from vslearn.rl.discretise import Discretiser, TargetBins
from vslearn.rl.estimator import CvaModel, StateEstimator, load_model, observe
from vslearn.rl.modular import Kernel, ModularController, Module, ModuleSpec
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


def save_policy(
    out: str | Path,
    role: str,
    models: dict[str, CvaModel],
    controller: ModularController,
    extra: dict,
) -> Path:
    """Write the policy folder; policy.json is written last, so it marks a complete policy."""
    out = Path(out)
    (out / "models").mkdir(parents=True, exist_ok=True)
    used = sorted({k for m in controller.modules for k in m.keys})
    entries = []
    for key in used:
        model = models[key]
        name = f"{model.observer}_{model.target}.json"
        dest = out / "models" / name
        if Path(model.path).resolve() != dest.resolve():
            tmp = dest.with_suffix(".json.part")
            shutil.copyfile(model.path, tmp)
            tmp.replace(dest)
        entries.append(
            {
                "key": key,
                "file": f"models/{name}",
                "sha256": _sha256(dest),
                "l": model.l,
                "n": model.n,
            }
        )
    save_npz_atomic(out / "policy.npz", **controller_arrays(controller))
    doc = {
        "format": POLICY_FORMAT,
        "role": role,
        "models": entries,
        "estimator": {"fill": True, "state": "mu(t+1) with u~(t) = 0 (vslearn.rl.estimator)"},
        **controller_meta(controller),
        **extra,
    }
    doc["arrays"] = "policy.npz"
    write_json_atomic(out / "policy.json", doc)
    return out


class Policy:
    """A learned robot: estimators of its models and the modular controller.

    ``act(observation)`` takes the robot's Observation (or its features JSON dict), updates the
    state estimators with the previous action and returns an action index (0..6). Call
    ``reset()`` at the start of every episode. Greedy by default (exact ties broken with
    ``rng``, or the policy's own generator ``ties``, seeded at every reset); ``epsilon`` > 0 with an
    ``rng`` gives semi-uniform exploration (the paper's 80 % learned / 20 % random).
    """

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
        self.estimators = {k: StateEstimator(models[k], fill=fill) for k in keys}
        self.reset()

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

    def played(self, action: int) -> None:
        """Record the action carried out: the next :meth:`states` feed the estimators its
        command (for an ``act`` of a subclass)."""
        self._u_prev = action_command(action)


def load_policy(folder: str | Path) -> Policy:
    """Read a policy folder (checks the format, the arrays and the model files' sha256)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise BadInput(folder, "no such policy folder")
    meta = read_versioned_json(folder / "policy.json", "vslearn.policy", (1,))
    arrays = load_npz(folder / str(meta.get("arrays", "policy.npz")))
    role = str(meta.get("role"))
    if role not in ("passer", "shooter"):
        raise BadInput(folder / "policy.json", f"role {role!r} is not passer or shooter")
    models = {}
    for entry in meta.get("models", []):
        path = folder / entry["file"]
        if not path.is_file():
            raise BadInput(path, "model file of the policy is missing")
        if entry.get("sha256") and _sha256(path) != entry["sha256"]:
            raise BadInput(
                path, "model file differs from the one the policy was trained with (sha256)"
            )
        model = load_model(path)
        models[model.key] = model
    controller = build_controller(role, meta, arrays, folder / "policy.json")
    return Policy(role, models, controller, meta, str(folder))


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
