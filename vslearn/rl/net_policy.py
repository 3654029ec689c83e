"""The policy folder of ``train --learner ppo`` and the robot that plays it.

policy.json is the paper learner's (format, role, models, estimator, config, training) with
``learner`` = "ppo" and a ``net`` record instead of modules and bins: ``inputs`` (per target,
the model key and the state components read), ``max_age``, ``hidden`` (the units of its
layers), ``actions``. policy.npz holds ``net__w<i>`` and ``net__b<i>`` (the layers, inputs x
outputs) and ``input_mean``, ``input_scale`` (the standardisation of the inputs). The value net
of training is not kept: playing needs the policy alone.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vslearn.actions import N_ACTIONS, ROBOT_ACTIONS, action_command
from vslearn.errors import BadInput
from vslearn.logs.artifacts import MAX_NPZ_BYTES, ArraySpec, save_npz_atomic
from vslearn.rl.estimator import CvaModel, StateEstimator, observe
from vslearn.rl.net import logits, softmax
from vslearn.rl.ppo import StateInputs, scaled

LEARNER = "ppo"
FLOAT = "<f8"


def net_arrays(params: list[np.ndarray], mean: np.ndarray, scale: np.ndarray) -> dict:
    arrays = {}
    for i in range(0, len(params), 2):
        arrays[f"net__w{i // 2}"] = params[i]
        arrays[f"net__b{i // 2}"] = params[i + 1]
    arrays["input_mean"], arrays["input_scale"] = mean, scale
    return arrays


def save_net_policy(
    out: str | Path,
    role: str,
    models: dict[str, CvaModel],
    inputs: StateInputs,
    params: list[np.ndarray],
    mean: np.ndarray,
    scale: np.ndarray,
    extra: dict,
    carry: int,
) -> Path:
    """Write the policy folder (policy.json last: it marks a complete policy)."""
    from vslearn.rl.policy import copy_models, write_policy_doc

    out = Path(out)
    # every model of the role, not only those the net reads: a run that goes on from the
    # policy on its own models/ (transfer) plays the world with all the role's estimators
    entries = copy_models(out, models, sorted(models))
    save_npz_atomic(out / "policy.npz", **net_arrays(params, mean, scale))
    hidden = [int(params[i].shape[1]) for i in range(0, len(params) - 2, 2)]
    body = {
        "learner": LEARNER,
        "net": {
            "inputs": [
                {"model": k, "dims": d} for k, d in zip(inputs.keys, inputs.dims, strict=True)
            ],
            "max_age": inputs.max_age,
            "hidden": hidden,
            "actions": N_ACTIONS,
        },
        **extra,
    }
    return write_policy_doc(out, role, entries, carry, body)


def expected_net_arrays(f, meta: dict, models: dict[str, CvaModel]) -> dict[str, ArraySpec]:
    """The arrays a ppo policy.json declares (``f``: policy_check's typed field reader)."""
    net = f.get(meta, "net", "", "record")
    inputs = f.get(net, "inputs", "net.", "list")
    if not inputs:
        f.fail("net.inputs is empty")
    size = 0
    for i, entry in enumerate(inputs):
        where = f"net.inputs[{i}]."
        if not isinstance(entry, dict):
            f.fail(f"net.inputs[{i}] must be a record, not {entry!r}")
        key = f.get(entry, "model", where, "str")
        dims = f.count(entry, "dims", where)
        if key not in models:
            f.fail(f"{where}model {key!r} is not in models")
        if dims > models[key].n:
            f.fail(f"{where}dims = {dims}, but the state of {key} has {models[key].n}")
        size += dims + 5
    f.count(net, "max_age", "net.")
    actions = f.count(net, "actions", "net.")
    if actions != N_ACTIONS:
        f.fail(f"net.actions = {actions}: the soccer robots have {N_ACTIONS}")
    hidden = f.get(net, "hidden", "net.", "list")
    if not hidden or not all(
        isinstance(h, int) and not isinstance(h, bool) and h >= 1 for h in hidden
    ):
        f.fail(f"net.hidden must be a list of positive integers, not {hidden!r}")
    size += actions
    sizes = [size, *hidden, actions]
    specs = {}
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        specs[f"net__w{i}"] = ArraySpec((a, b), FLOAT)
        specs[f"net__b{i}"] = ArraySpec((b,), FLOAT)
    specs["input_mean"] = ArraySpec((size,), FLOAT)
    specs["input_scale"] = ArraySpec((size,), FLOAT)
    total = sum(s.nbytes for s in specs.values())
    if total > MAX_NPZ_BYTES:
        f.fail(f"declares arrays of {total} bytes (at most {MAX_NPZ_BYTES}, MAX_NPZ_BYTES)")
    return specs


def check_net_arrays(arrays: dict[str, np.ndarray], path: Path) -> None:
    for name, array in arrays.items():
        if not np.isfinite(array).all():
            raise BadInput(path, f"array {name!r} holds non-finite values")
    if not (arrays["input_scale"] > 0).all():
        raise BadInput(path, "array 'input_scale' holds values <= 0")


class NetPolicy:
    """A robot playing a ppo policy folder: the interface of :class:`vslearn.rl.policy.Policy`
    (``reset``, ``act``, ``command``, ``played``, ``carried_out``); greedy (the most likely
    action), with ``epsilon`` > 0 and an ``rng`` a random action that often."""

    learner = LEARNER

    def __init__(self, role: str, models: dict[str, CvaModel], meta: dict, arrays: dict, path=""):
        self.role, self.models, self.meta, self.path = role, models, meta, str(path)
        estimator = meta.get("estimator", {})
        self.carry = int(estimator.get("carry", 0))
        self.actions = ROBOT_ACTIONS
        net = meta["net"]
        keys = [e["model"] for e in net["inputs"]]
        self.inputs = StateInputs(keys, [e["dims"] for e in net["inputs"]], net["max_age"])
        self.estimators = {
            k: StateEstimator(models[k], fill=bool(estimator.get("fill", True)), carry=self.carry)
            for k in keys
        }
        layers = len(net["hidden"]) + 1
        self.params = [arrays[f"net__{kind}{i}"] for i in range(layers) for kind in ("w", "b")]
        self.mean, self.scale = arrays["input_mean"], arrays["input_scale"]
        self.reset()

    def reset(self) -> None:
        for est in self.estimators.values():
            est.reset()
        self.inputs.reset()
        self._u_prev = None
        self._prev_action = None
        self.last_area = None

    def states(self, observation) -> dict:
        return observe(self.estimators, self._u_prev, observation)

    def probabilities(self, observation) -> np.ndarray:
        """The policy's action probabilities after this observation (updates the estimators)."""
        x = self.inputs(self.estimators, self.states(observation), self._prev_action)
        return softmax(logits(self.params, scaled(x, self.mean, self.scale)[None])[0])

    def act(self, observation, rng: np.random.Generator | None = None, epsilon: float = 0.0) -> int:
        a = int(np.argmax(self.probabilities(observation)))
        if rng is not None and epsilon > 0 and rng.random() < epsilon:
            a = int(rng.integers(N_ACTIONS))
        self.played(a)
        return a

    def command(self, observation, rng: np.random.Generator | None = None) -> np.ndarray:
        return self.actions.command(self.act(observation, rng))

    def played(self, action: int) -> None:
        self._prev_action = int(action)
        self._u_prev = action_command(action)

    def carried_out(self, command) -> None:
        self._u_prev = np.asarray(command, dtype=np.float64)
