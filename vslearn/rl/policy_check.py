"""The one check of a policy folder, before anything of it is used.

:func:`read_policy_folder` reads ``policy.json`` (its structure, field by field), resolves every
file it names inside the folder (symlinks resolved: a policy never makes vslearn read a file
elsewhere on the disk), derives from it the exact arrays ``policy.npz`` must hold (names, shapes,
dtypes), and loads the arrays only after the zip directory and every .npy header agree with them
(:func:`vslearn.logs.artifacts.load_npz`). Loaded arrays are checked too: Q tables finite,
visit counts non-negative, bin edges sorted and as many as policy.json declares. Every problem is
a :class:`~vslearn.errors.BadInput` naming the file at fault, so ``train --init-policy``,
``evaluate``, ``act``, ``transfer``, ``collect --policy`` and ``info`` refuse the same folders.
"""

from __future__ import annotations

import hashlib
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vslearn.actions import ROBOT_ACTIONS, ActionSet
from vslearn.errors import BadInput
from vslearn.logs.artifacts import MAX_NPZ_BYTES, ArraySpec, load_npz, read_versioned_json
from vslearn.rl.discretise import LOST_CODES, bins_list
from vslearn.rl.estimator import MAX_CARRY, CvaModel, load_model

FAMILY = "vslearn.policy"
_NAME = re.compile(r"[A-Za-z0-9_.-]+")
_SHA256 = re.compile(r"[0-9a-f]{64}")
FLOAT, INT = "<f8", "<i8"
_KINDS = {
    "int": "an integer",
    "number": "a number",
    "str": "a non-empty string",
    "bool": "true or false",
    "list": "a list",
    "record": "a record (JSON object)",
}


@dataclass
class PolicyFiles:
    """A checked policy folder: its document, its arrays and its models (by key)."""

    meta: dict
    arrays: dict[str, np.ndarray]
    models: dict[str, CvaModel]
    doc: Path


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


class _Fields:
    """Typed access to policy.json's fields: a wrong type is BadInput naming the field."""

    def __init__(self, doc: Path):
        self.doc = doc

    def fail(self, problem: str):
        raise BadInput(self.doc, problem)

    def get(self, record: dict, key: str, where: str, kind, default=None, need=True):
        if key not in record or record[key] is None:
            if need:
                self.fail(f"{where}{key} is missing")
            return default
        value = record[key]
        ok = {
            "int": _is_int(value),
            "number": _is_number(value),
            "str": isinstance(value, str) and value != "",
            "bool": isinstance(value, bool),
            "list": isinstance(value, list),
            "record": isinstance(value, dict),
        }[kind]
        if not ok:
            self.fail(f"{where}{key} must be {_KINDS[kind]}, not {value!r}")
        return value

    def count(self, record: dict, key: str, where: str, low: int = 1, default=None) -> int:
        value = self.get(record, key, where, "int", default, need=default is None)
        if value < low:
            self.fail(f"{where}{key} = {value} is out of range (must be >= {low})")
        return value


def inside(folder: Path, name: Any, doc: Path, what: str) -> Path:
    """``folder / name`` where ``name`` is a relative path that stays inside ``folder`` once
    symlinks are resolved (BadInput naming ``doc`` otherwise)."""
    if not isinstance(name, str) or not name:
        raise BadInput(doc, f"{what} must be a file name, not {name!r}")
    root = folder.resolve()
    path = folder / name
    if Path(name).is_absolute() or not path.resolve().is_relative_to(root):
        raise BadInput(doc, f"{what} {name!r} is outside the policy folder")
    return path


def _model_entries(f: _Fields, meta: dict, folder: Path) -> list[tuple[dict, Path]]:
    entries = f.get(meta, "models", "", "list")
    out, keys = [], set()
    for i, entry in enumerate(entries):
        where = f"models[{i}]."
        if not isinstance(entry, dict):
            f.fail(f"models[{i}] must be a record, not {entry!r}")
        key = f.get(entry, "key", where, "str")
        if key in keys:
            f.fail(f"{where}key {key!r} is listed twice")
        keys.add(key)
        sha = f.get(entry, "sha256", where, "str", need=False)
        if sha is not None and not _SHA256.fullmatch(sha):
            f.fail(f"{where}sha256 is not a sha256 digest: {sha!r}")
        for field in ("l", "n"):
            if field in entry:
                f.count(entry, field, where)
        path = inside(folder, entry.get("file"), f.doc, f"{where}file")
        if not path.is_file():
            raise BadInput(path, "model file of the policy is missing")
        out.append((entry, path))
    return out


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _load_models(f: _Fields, entries: list[tuple[dict, Path]]) -> dict[str, CvaModel]:
    """The model files (each checked by :func:`vslearn.sysid.model_file.load_model`): the
    ones the policy was trained with (sha256), and the key, l and n policy.json records."""
    models = {}
    for i, (entry, path) in enumerate(entries):
        if entry.get("sha256") and _sha256(path) != entry["sha256"]:
            raise BadInput(
                path, "model file differs from the one the policy was trained with (sha256)"
            )
        model = load_model(path)
        recorded = (entry["key"], entry.get("l", model.l), entry.get("n", model.n))
        if recorded != (model.key, model.l, model.n):
            f.fail(
                f"models[{i}] records {recorded[0]} (l={recorded[1]}, n={recorded[2]}), but "
                f"{entry['file']} is {model.key} (l={model.l}, n={model.n})"
            )
        models[model.key] = model
    return models


def _check_bins_read_models(f: _Fields, meta: dict, models: dict[str, CvaModel]) -> None:
    """Every target's bins read a model of the policy, and no more components than its state
    has."""
    for entry in meta["modules"]:  # checked by expected_arrays
        name = entry["name"]
        for j, b in enumerate(meta["discretisation"][name]):
            key = b["model"]
            if key not in models:
                f.fail(f"discretisation.{name}[{j}] reads {key!r}, which is not in models")
            if b["dims"] > models[key].n:
                f.fail(
                    f"discretisation.{name}[{j}] bins {b['dims']} components of {key}, "
                    f"whose state has {models[key].n}"
                )


def _target_specs(f: _Fields, meta: dict, name: str, targets: int) -> list[tuple[str, list, int]]:
    """(model key, bins per component, lost codes) of each target of module ``name``."""
    disc = f.get(meta, "discretisation", "", "record")
    bins = disc.get(name)
    if not isinstance(bins, list) or len(bins) != targets:
        f.fail(f"discretisation.{name} must list the bins of its {targets} target(s)")
    out = []
    for j, b in enumerate(bins):
        where = f"discretisation.{name}[{j}]."
        if not isinstance(b, dict):
            f.fail(f"discretisation.{name}[{j}] must be a record, not {b!r}")
        key = f.get(b, "model", where, "str")
        dims = f.count(b, "dims", where)
        lost = f.get(b, "lost_codes", where, "int", 1, need=False)
        if lost not in LOST_CODES:
            f.fail(f"{where}lost_codes must be 1 or 3, not {lost}")
        raw = b.get("bins")
        if not (_is_int(raw) or (isinstance(raw, list) and raw and all(map(_is_int, raw)))):
            f.fail(f"{where}bins must be an integer or a list of integers, not {raw!r}")
        if (min(raw) if isinstance(raw, list) else raw) < 1:
            f.fail(f"{where}bins must be >= 1, not {raw!r}")
        per = bins_list(raw, dims)
        if isinstance(raw, list) and len(raw) != dims:
            f.fail(f"{where}bins lists {len(raw)} counts for {dims} components")
        out.append((key, per, lost))
    return out


def _kernel(f: _Fields, entry: dict, where: str) -> int | None:
    """The kernel's dimension (sum of its blocks), or None for a module without one."""
    kernel = f.get(entry, "kernel", where, "record", need=False)
    if kernel is None:
        return None
    where += "kernel."
    coverage = f.get(kernel, "coverage", where, "number")
    if not 0.0 < coverage < 1.0:
        f.fail(f"{where}coverage = {coverage} must be in (0, 1)")
    f.count(kernel, "count", where, 0)
    f.get(kernel, "gate", where, "number", 0.0, need=False)
    blocks = f.get(kernel, "blocks", where, "list")
    if not blocks or not all(_is_int(b) and b >= 1 for b in blocks):
        f.fail(f"{where}blocks must be a list of positive integers, not {blocks!r}")
    return sum(blocks)


def expected_arrays(meta: dict, doc: Path) -> tuple[dict[str, ArraySpec], dict[str, list[int]]]:
    """The arrays policy.json declares: name -> shape and dtype (the layout of
    :func:`vslearn.rl.policy.controller_arrays`), and the bins per component of each edges
    array. Also checks the modules' structure."""
    f = _Fields(doc)
    n_actions = len(ActionSet.from_json(meta["actions"])) if meta.get("actions") else None
    n_actions = n_actions or len(ROBOT_ACTIONS)
    modules = f.get(meta, "modules", "", "list")
    if not modules:
        f.fail("modules is empty")
    specs: dict[str, ArraySpec] = {}
    edge_bins: dict[str, list[int]] = {}
    names, radix, tilings, kernels = set(), [], set(), []
    for i, entry in enumerate(modules):
        where = f"modules[{i}]."
        if not isinstance(entry, dict):
            f.fail(f"modules[{i}] must be a record, not {entry!r}")
        name = f.get(entry, "name", where, "str")
        if not _NAME.fullmatch(name) or "__" in name or name in names or name == "composite":
            f.fail(f"{where}name {name!r} is not a unique module name")
        names.add(name)
        targets = f.get(entry, "targets", where, "list")
        if not targets or not all(isinstance(t, str) and t for t in targets):
            f.fail(f"{where}targets must be a list of target names, not {targets!r}")
        rewards = f.get(entry, "rewards", where, "record")
        if not all(_is_number(v) for v in rewards.values()):
            f.fail(f"{where}rewards must map events to numbers, not {rewards!r}")
        f.get(entry, "scenario", where, "str")
        f.get(entry, "success", where, "str", need=False)
        n_states = f.count(entry, "n_states", where)
        tiles = f.count(entry, "tilings", where, 1, default=1)
        tilings.add(tiles)
        codes = 1
        for j, (_, per, lost) in enumerate(_target_specs(f, meta, name, len(targets))):
            codes *= math.prod(per) + lost
            for k in range(tiles):
                edges = f"edges__{name}__{j}" + (f"__{k}" if k else "")
                specs[edges] = ArraySpec((len(per), max(per) - 1), FLOAT)
                edge_bins[edges] = per
        if codes != n_states:
            f.fail(f"{where}n_states = {n_states}, but its bins give {codes} states")
        radix.append(n_states)
        specs[f"q__{name}"] = ArraySpec((n_states * tiles, n_actions), FLOAT)
        specs[f"visits__{name}"] = ArraySpec((n_states * tiles, n_actions), INT)
        dim = _kernel(f, entry, where)
        kernels.append(dim)
        if dim is not None:
            specs[f"kernel_mean__{name}"] = ArraySpec((dim,), FLOAT)
            specs[f"kernel_cov__{name}"] = ArraySpec((dim, dim), FLOAT)
    if len(tilings) > 1:
        f.fail(f"the modules differ in their tilings: {sorted(tilings)}")
    if len({k is None for k in kernels}) > 1:
        f.fail("some modules have a kernel and others not")
    composite = f.get(meta, "composite", "", "record", need=False)
    if composite is not None:
        n_states = f.count(composite, "n_states", "composite.")
        if n_states != math.prod(radix):
            f.fail(f"composite.n_states = {n_states}, the modules give {math.prod(radix)}")
        rows = (n_states * tilings.pop(), n_actions)
        specs["q__composite"] = ArraySpec(rows, FLOAT)
        specs["visits__composite"] = ArraySpec(rows, INT)
    total = sum(s.nbytes for s in specs.values())
    if total > MAX_NPZ_BYTES:
        f.fail(f"declares arrays of {total} bytes (at most {MAX_NPZ_BYTES}, MAX_NPZ_BYTES)")
    return specs, edge_bins


def check_arrays(
    arrays: dict[str, np.ndarray], edge_bins: dict[str, list[int]], path: Path
) -> None:
    """The loaded arrays' values: Q finite, visits >= 0, kernels finite, edges sorted with
    as many finite inner edges per component as its bins declare (+inf pads after)."""
    for name, array in arrays.items():
        if name.startswith(("q__", "kernel_")) and not np.isfinite(array).all():
            raise BadInput(path, f"array {name!r} holds non-finite values")
        if name.startswith("visits__") and (array < 0).any():
            raise BadInput(path, f"array {name!r} holds negative visit counts")
        if name.startswith("edges__"):
            for d, (row, b) in enumerate(zip(array, edge_bins[name], strict=True)):
                inner, pad = row[: b - 1], row[b - 1 :]
                if not (np.isfinite(inner).all() and np.all(pad == np.inf)):
                    raise BadInput(path, f"array {name!r}: component {d} is not {b - 1} edges")
                if np.any(np.diff(inner) < 0):
                    raise BadInput(path, f"array {name!r}: component {d}'s edges are not sorted")


def read_policy_folder(folder: str | Path) -> PolicyFiles:
    """Read and check a policy folder: policy.json's structure, the files it names (inside
    the folder), the arrays (declared, bounded and checked before and after loading)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise BadInput(folder, "no such policy folder")
    doc = folder / "policy.json"
    meta = read_versioned_json(doc, FAMILY, (1,))
    f = _Fields(doc)
    role = meta.get("role")
    if not isinstance(role, str) or not role:
        f.fail(f"role {role!r} is not a robot's name")
    if role not in ("passer", "shooter") and not meta.get("actions"):
        f.fail(f"role {role!r} is not passer or shooter and has no actions")
    if meta.get("actions"):
        try:
            ActionSet.from_json(meta["actions"])
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            f.fail(f"bad actions record: {exc}")
    f.get(meta, "seed", "", "int", need=False)
    estimator = f.get(meta, "estimator", "", "record", {}, need=False)
    f.get(estimator, "fill", "estimator.", "bool", need=False)
    carry = f.get(estimator, "carry", "estimator.", "int", 0, need=False)
    if not 0 <= carry <= MAX_CARRY:
        f.fail(f"estimator.carry must be in 0..{MAX_CARRY}, not {carry}")
    models = _load_models(f, _model_entries(f, meta, folder))
    learner = f.get(meta, "learner", "", "str", "paper", need=False)
    arrays_path = inside(folder, meta.get("arrays", "policy.npz"), doc, "arrays")
    if learner == "ppo":
        from vslearn.rl.net_policy import check_net_arrays, expected_net_arrays

        if role not in ("passer", "shooter"):
            f.fail(f"a ppo policy is a soccer robot's, not {role!r}'s")
        arrays = load_npz(arrays_path, expected_net_arrays(f, meta, models), declared_by=doc.name)
        check_net_arrays(arrays, arrays_path)
        return PolicyFiles(meta, arrays, models, doc)
    if learner != "paper":
        f.fail(f"learner {learner!r} is not paper or ppo")
    specs, edge_bins = expected_arrays(meta, doc)
    _check_bins_read_models(f, meta, models)
    arrays = load_npz(arrays_path, specs, declared_by=doc.name)
    check_arrays(arrays, edge_bins, arrays_path)
    return PolicyFiles(meta, arrays, models, doc)
