"""A training run's checkpoint: the controller, the sampled states and the progress, written
atomically so that ``train --resume`` continues exactly as an uninterrupted run."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from vslearn.errors import BadInput, VslearnError
from vslearn.logs.artifacts import load_npz, read_json, save_npz_atomic, write_json_atomic
from vslearn.rl.config import TrainConfig
from vslearn.rl.learner import Progress
from vslearn.rl.policy import build_controller, controller_arrays, controller_meta

CHECKPOINT_FORMAT = "vslearn.checkpoint/1"


def _samples_arrays(samples) -> dict[str, np.ndarray]:
    return {
        f"samples__{sc}__{k.replace('/', '.')}": v
        for sc, per in samples.items()
        for k, v in per.items()
    }


def _samples_from(arrays) -> dict:
    out: dict = {}
    for name, v in arrays.items():
        if name.startswith("samples__"):
            _, sc, key = name.split("__")
            out.setdefault(sc, {})[key.replace(".", "/")] = v
    return out


def save_checkpoint(
    folder: Path, config: TrainConfig, controller, samples, progress: Progress
) -> None:
    """Write ``state.npz`` then ``state.json``; a token ties the two together."""
    token = f"{progress.phase_index}.{progress.episode_index}.{len(progress.rows)}"
    arrays = {
        **controller_arrays(controller),
        **_samples_arrays(samples),
        "token": np.array([token]),
    }
    for phase, (q, visits) in progress.best_q.items():
        arrays[f"bestq__{phase}"] = q
        arrays[f"bestvisits__{phase}"] = visits
    for phase, (q, visits) in progress.start_q.items():
        arrays[f"startq__{phase}"] = q
        arrays[f"startvisits__{phase}"] = visits
    for name, table in controller.tables():
        if getattr(table, "prior_n", None) is not None:  # a warm start's prior
            arrays[f"priorq__{name}"], arrays[f"priorn__{name}"] = table.prior_q, table.prior_n
    save_npz_atomic(folder / "state.npz", **arrays)
    write_json_atomic(
        folder / "state.json",
        {
            "format": CHECKPOINT_FORMAT,
            "token": token,
            "config": config.to_json(),
            **controller_meta(controller),
            "progress": {
                "phase_index": progress.phase_index,
                "episode_index": progress.episode_index,
                "steps": progress.steps,
                "updates": progress.updates,
                "wall_time_s": progress.wall_time_s,
                "evals": progress.evals,
                "best": progress.best,
                "started": sorted(progress.start_q),
                "selections": progress.selections,
                "snapshots": sorted(progress.best_q),
            },
            "rows": progress.rows,
        },
    )


def _read_checkpoint(folder: Path, config: TrainConfig) -> tuple[dict, dict]:
    """(state.json, state.npz) of a checkpoint whose files belong together and that was made
    with the same ``config``."""
    meta = read_json(folder / "state.json")
    arrays = load_npz(folder / "state.npz")
    if str(arrays.get("token", np.array([""]))[0]) != meta.get("token"):
        raise BadInput(
            folder, "checkpoint files do not belong together (interrupted while saving?)"
        )
    saved = meta["config"]
    if json.dumps(saved, sort_keys=True) != json.dumps(config.to_json(), sort_keys=True):
        raise VslearnError(
            f"{folder}: the checkpoint was made with other settings ({saved}); "
            "rerun without --resume to start over"
        )
    return meta, arrays


def load_checkpoint(folder: Path, config: TrainConfig):
    """(controller, samples, progress) of a checkpoint made with the same ``config``."""
    meta, arrays = _read_checkpoint(folder, config)
    controller = build_controller(config.role, meta, arrays, folder / "state.json")
    p = meta["progress"]
    progress = Progress(
        int(p["phase_index"]),
        int(p["episode_index"]),
        int(p["steps"]),
        int(p["updates"]),
        float(p["wall_time_s"]),
        list(meta["rows"]),
        list(p.get("evals", [])),
        dict(p.get("best", {})),
    )
    progress.selections = list(p.get("selections", []))
    for phase in p.get("snapshots", progress.best):
        progress.best_q[phase] = (arrays[f"bestq__{phase}"], arrays[f"bestvisits__{phase}"])
    for phase in p.get("started", []):
        progress.start_q[phase] = (arrays[f"startq__{phase}"], arrays[f"startvisits__{phase}"])
    for name, table in controller.tables():
        if f"priorq__{name}" in arrays:
            table.prior_q, table.prior_n = arrays[f"priorq__{name}"], arrays[f"priorn__{name}"]
    return controller, _samples_from(arrays), progress


def save_ppo_checkpoint(folder: Path, config: TrainConfig, state) -> None:
    """``--learner ppo``: the nets, their optimisers, the input moments and the counters
    (a :class:`vslearn.rl.ppo.PPORun`: every candidate), tied together by a token as above."""
    token = f"ppo.{state.updates}.{state.episodes}"
    save_npz_atomic(folder / "state.npz", **state.arrays(), token=np.array([token]))
    write_json_atomic(
        folder / "state.json",
        {
            "format": CHECKPOINT_FORMAT,
            "token": token,
            "config": config.to_json(),
            "learner": "ppo",
            "progress": state.counters(),
        },
    )


def load_ppo_checkpoint(folder: Path, config: TrainConfig, state) -> None:
    """Fill ``state`` (a fresh PPORun of the same config) from a checkpoint."""
    meta, arrays = _read_checkpoint(folder, config)
    try:
        state.load_arrays(arrays)
        state.load_counters(meta["progress"])
    except (KeyError, TypeError, ValueError) as exc:
        raise BadInput(folder / "state.json", f"not a ppo checkpoint ({exc})") from None
