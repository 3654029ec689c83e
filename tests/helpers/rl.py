"""Synthetic model files, feature tables and a tiny environment for the RL tests (no tests here)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from vslearn.logs.tables import FEATURE_COLUMNS, TARGET_FEATURES, target_columns
from vslearn.rl.envs import EnvStep as StepResult


def write_model(
    folder: Path,
    observer: str,
    target: str,
    l: int = 1,  # noqa: E741
    n: int = 2,
    seed: int = 0,
    inputs: tuple[str, ...] = ("u_v", "u_phi"),
) -> Path:
    """A "vslearn.cva/1" file whose states are linear in the target's features (contract form)."""
    rng = np.random.default_rng(seed)
    outputs = TARGET_FEATURES[target_columns(target)]
    m, q = len(inputs), len(outputs)
    width = l * (m + q)
    P = np.zeros((n, width))
    # state j reads feature j of y(t-1) (and a little of the input and older lags)
    for j in range(n):
        P[j, l * m + j] = 1.0
        if l > 1:
            P[j, l * m + q + j] = 0.3
        P[j, 0] = 0.1 * (j + 1)
    P += 0.01 * rng.standard_normal(P.shape)
    data = {
        "format": "vslearn.cva/1",
        "observer": observer,
        "target": target,
        "inputs": list(inputs),
        "outputs": outputs,
        "l": l,
        "k": 3,
        "n": n,
        "log_det_R": -1.0,
        "aic": 10.0,
        "n_samples": 1000,
        "n_windows": 990,
        "input_mean": [0.1, 0.0, 0.05][:m] + [0.0] * max(m - 3, 0),
        "input_scale": [0.8] * m,
        "output_mean": [5.0] * q,
        "output_scale": [2.0] * q,
        "past_mean": (0.01 * rng.standard_normal(width)).tolist(),
        "state_projection": P.tolist(),
        "A": (0.9 * np.eye(n)).tolist(),
        "B": (0.1 * np.ones((n, m))).tolist(),
        "C": np.vstack([np.eye(n), np.zeros((q - n, n))]).tolist(),
        "D": np.zeros((q, m)).tolist(),
        "search": [{"l": l, "n": n, "log_det_R": -1.0, "aic": 10.0}],
    }
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{observer}_{target}.json"
    path.write_text(json.dumps(data))
    return path


def write_role_models(folder: Path, role: str, l: int = 1) -> Path:  # noqa: E741
    targets = {"passer": ["ball", "shooter"], "shooter": ["ball", "goal", "passer"]}[role]
    for i, t in enumerate(targets):
        write_model(folder, role, t, l=l, seed=i)
    return folder


class ChaseEnv:
    """A 1-D stand-in for the world: the ball sits at a distance; forward (1) closes it, backward
    (4) opens it; reaching 0 is the module's success event. States are given directly."""

    def __init__(self, role: str, models: dict, config=None, length: int = 6, max_steps: int = 25):
        self.role = role
        self.keys = sorted(k for k in models if k.startswith(role + "/"))
        self.n = {k: models[k].n for k in self.keys}
        self.length, self.max_steps = length, max_steps
        self.event = "pass" if role == "passer" else "goal"

    def _states(self):
        out = {}
        for k in self.keys:
            v = np.zeros(self.n[k])
            v[0] = self.pos + 0.5
            if self.n[k] > 1:
                v[1] = 0.25 * self.pos
            out[k] = None if (k.endswith("passer") and self.pos > 4) else v
        return out

    def reset(self, scenario, seed):
        rng = np.random.default_rng(seed)
        self.pos = int(rng.integers(2, self.length))
        self.t = 0
        return self._states()

    def step(self, action):
        self.t += 1
        self.pos += {1: -1, 2: -1, 4: 1, 5: 1}.get(int(action), 0)
        self.pos = min(max(self.pos, 0), self.length)
        events = []
        if self.pos == 0:
            events.append(self.event)
        if self.pos == 1 and int(action) in (2, 3):
            events.append("collision")
        done = self.pos == 0 or self.t >= self.max_steps
        if done and self.pos != 0:
            events.append("timeout")
        reward = (1.0 if self.pos == 0 else 0.0) - (0.3 if "collision" in events else 0.0)
        return StepResult(self._states(), reward, events, done, done and self.pos != 0)


def chase_factory(role, models, config):
    return ChaseEnv(role, models, config)


def write_feature_table(
    path: Path, role: str, episodes: int = 20, steps: int = 30, seed: int = 0
) -> Path:
    """A logged feature table of a random walk of the ChaseEnv kind, in the contract schema."""
    from vslearn.actions import ACTIONS
    from vslearn.logs.tables import columns_to_table, write_table_atomic

    rng = np.random.default_rng(seed)
    cols: dict[str, list] = {c: [] for c in FEATURE_COLUMNS}
    for ep in range(episodes):
        pos = int(rng.integers(2, 6))
        for st in range(steps):
            a = int(rng.integers(7))
            cols["log"].append("synthetic.mcap")
            cols["episode"].append(ep)
            cols["step"].append(st)
            cols["t"].append(0.1 * st)
            cols["observer"].append(role)
            cols["u_v"].append(int(ACTIONS[a][0]))
            cols["u_phi"].append(int(ACTIONS[a][1]))
            for target, names in TARGET_FEATURES.items():
                visible = not (target == "robot" and pos > 4) and not (
                    target == "goal" and st % 7 == 3
                )
                cols[f"{target}_visible"].append(visible)
                for j, c in enumerate(names):
                    value = (pos + 0.5) * 2.0 + 5.0 if j == 0 else 0.5 * pos + 5.0 + 0.1 * j
                    cols[c].append(value if visible else np.nan)
            new = min(max(pos + {1: -1, 2: -1, 4: 1, 5: 1}.get(a, 0), 0), 6)
            ev = "pass" if role == "passer" else "goal"
            done = new == 0 or st == steps - 1
            cols["event"].append(ev if new == 0 else ("timeout" if done else ""))
            cols["reward"].append(1.0 if new == 0 else 0.0)
            cols["done"].append(done)
            pos = new
            if done:
                break
    table = columns_to_table(
        {k: np.asarray(v) if k not in ("log", "observer", "event") else v for k, v in cols.items()}
    )
    return write_table_atomic(table, path)


def train_role(models, role: str, out, **kw):
    """``vslearn.stages.train.train`` with the config's fields among ``kw`` (and ``shaping``,
    the schedule's weight; ``learner`` paper unless given) put into a
    :class:`~vslearn.rl.config.TrainConfig`; the rest are
    the stage's own arguments (data, passer, resume, stop_after, ...)."""
    import dataclasses

    from vslearn.rl.config import TrainConfig
    from vslearn.stages.train import train

    names = {f.name for f in dataclasses.fields(TrainConfig)}
    settings = {k: kw.pop(k) for k in list(kw) if k in names}
    # these tests are of the paper's learner unless they name one (the default, auto, would
    # take ppo for a soccer robot in the world: tests/rl/test_ppo.py)
    settings.setdefault("learner", "paper")
    if "shaping" in kw:
        shaping = kw.pop("shaping")
        if shaping is not None:
            base = settings.get("schedule") or TrainConfig(role=role).schedule
            settings["schedule"] = dataclasses.replace(base, shaping=float(shaping))
    if settings.get("init_policy") is not None:
        settings["init_policy"] = str(settings["init_policy"])
    return train(TrainConfig(role=role, **settings), models, out, **kw)


def identify_models(inputs, out, search=None, **kw):
    """``vslearn.stages.identify.identify`` with the config's fields among ``kw`` in an
    :class:`~vslearn.sysid.config.IdentifyConfig` (``search``: its CVASearch)."""
    import dataclasses

    from vslearn.stages.identify import identify
    from vslearn.sysid.config import IdentifyConfig
    from vslearn.sysid.search import CVASearch

    names = {f.name for f in dataclasses.fields(IdentifyConfig)}
    settings = {k: kw.pop(k) for k in list(kw) if k in names}
    config = IdentifyConfig(search=search or CVASearch(), **settings)
    return identify(config, inputs, out, **kw)


#: fields that differ between two runs of the same result: times, and the digest over them
TIMING = frozenset({"wall_time_s", "seconds", "digest"})


def without_timing(doc, fields=TIMING):
    """A JSON document without its ``fields`` (default :data:`TIMING`), at every depth (to
    compare the results of two runs)."""
    if isinstance(doc, dict):
        return {k: without_timing(v, fields) for k, v in doc.items() if k not in fields}
    if isinstance(doc, list):
        return [without_timing(v, fields) for v in doc]
    return doc
