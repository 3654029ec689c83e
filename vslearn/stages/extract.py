"""``vslearn extract``: logs, bags and image folders -> the Parquet feature table (DESIGN.md).

One task per input log, run in parallel by the executor. Each task streams its log once
(time order), turns every camera frame into one row (the vision, or the logged geometry with
``source="features"``), joins the latest command and the latest ``/episode`` record at or
before the frame, and writes its rows in batches to a temporary part file. The parent then
concatenates the parts in input order into the output with one streaming writer, so memory
stays bounded by a batch whatever the log sizes, and the output appears only when complete.
"""

from __future__ import annotations

import contextlib
import math
import shutil
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vslearn.errors import BadInput, VslearnError
from vslearn.logs.outputs import locks_output
from vslearn.logs.readers import (
    IMAGE_FILE_TYPE,
    IMAGE_FOLDER_TOPIC,
    BadFrame,
    find_inputs,
    open_log,
)
from vslearn.logs.ros_msgs import IMAGE_TYPES
from vslearn.logs.tables import (
    BALL_FEATURES,
    CUSTOM_TARGET_KEYS,
    FEATURE_SCHEMA,
    GOAL_FEATURES,
    ROBOT_FEATURES,
    ROLES,
    TARGETS,
    custom_target_columns,
)
from vslearn.stages.configs import SOURCES, ExtractConfig, parse_camera_topics  # noqa: F401

BATCH_ROWS = 4096
EPISODE_TOPIC = "/episode"
FEATURE_SUFFIX = "/camera/features"
IMAGE_SUFFIX = "/camera/image"
VECTOR_COLUMNS = BALL_FEATURES + GOAL_FEATURES + ROBOT_FEATURES
_FEATURE_KEYS = [(c.split("_", 1)[0], c.split("_", 1)[1]) for c in VECTOR_COLUMNS]


@dataclass(frozen=True)
class _Task:
    """Everything one worker needs (picklable): the log, where its part goes, how to read it."""

    path: str
    part: str
    source: str
    profile: Any  # vslearn.vision.colors.ColorProfile, or None for source="features"
    camera_topics: dict[str, str] | None
    batch_rows: int = BATCH_ROWS
    config: ExtractConfig | None = None  # the foreign-log options (command/reward/episodes)


# --------------------------------------------------------------------------- topics
def default_observer(topic: str) -> str:
    """Observer name of a camera topic: the robot role in its path, else the topic itself."""
    if topic == IMAGE_FOLDER_TOPIC:
        return "camera"
    parts = [p for p in topic.split("/") if p]
    for part in parts:
        if part in ROLES:
            return part
    return "/".join(parts) or "camera"


def _is_image(msgtype: str) -> bool:
    return msgtype in IMAGE_TYPES or msgtype == IMAGE_FILE_TYPE


def camera_streams(log, source: str, camera_topics: dict[str, str] | None) -> dict[str, str]:
    """{topic to read: observer} for one log; BadInput when the log has none of them."""
    topics = {t.name: t for t in log.topics()}
    names = ", ".join(sorted(topics)) or "none"
    if source == "images":
        available = {n for n, t in topics.items() if _is_image(t.msgtype)}
        what = "camera image topics (sensor_msgs Image/CompressedImage)"
    else:
        available = {n for n in topics if n.endswith(FEATURE_SUFFIX)}
        what = f"camera feature topics (*{FEATURE_SUFFIX})"
    if camera_topics:
        chosen: dict[str, str] = {}
        for topic, observer in camera_topics.items():
            if source == "features" and topic.endswith(IMAGE_SUFFIX):
                topic = topic[: -len(IMAGE_SUFFIX)] + FEATURE_SUFFIX
            if topic in available:
                chosen[topic] = observer
        if not chosen:
            wanted = ", ".join(sorted(camera_topics))
            raise BadInput(
                log.path, f"missing topic(s) {wanted} among the {what} (topics: {names})"
            )
        return chosen
    if not available:
        hint = (
            "; try --source features"
            if source == "images" and any(n.endswith(FEATURE_SUFFIX) for n in topics)
            else ""
        )
        raise BadInput(log.path, f"no {what} (topics: {names}){hint}")
    return {t: default_observer(t) for t in sorted(available)}


def _cmd_topics(log, streams: dict[str, str]) -> dict[str, str]:
    """{cmd topic: observer}: /ROBOT/cmd beside each camera, or /OBSERVER/cmd."""
    names = {t.name for t in log.topics()}
    out: dict[str, str] = {}
    for topic, observer in streams.items():
        first = [p for p in topic.split("/") if p][:1]
        for candidate in ([f"/{first[0]}/cmd"] if first else []) + [f"/{observer}/cmd"]:
            if candidate in names:
                out[candidate] = observer
                break
    return out


# --------------------------------------------------------------------------- foreign topics
@dataclass
class _CommandTopic:
    topic: str
    observer: str
    msgtype: str
    columns: list[str]  # table columns, cmd_<field>
    paths: list[str]  # the element path of each column


@dataclass
class _Plan:
    """What a log's foreign topics become: command columns, reward sums, episode starts."""

    commands: dict[str, _CommandTopic]
    rewards: dict[str, tuple[str, str]]  # topic -> (observer, msgtype)
    episode_topic: str | None
    episode_gap_ns: int | None
    max_age_ns: int | None
    columns: list[str]  # this log's command columns, in order
    sources: dict[str, str]  # column -> "topic field"

    @property
    def episodes(self) -> bool:
        return self.episode_topic is not None or self.episode_gap_ns is not None


def _observer_for(log, topic: str, observer: str, streams: dict[str, str], flag: str) -> str:
    observers = sorted(set(streams.values()))
    if observer:
        if observer not in observers:
            raise BadInput(
                log.path,
                f"{flag} {topic}={observer}: no camera of observer {observer} "
                f"(cameras: {', '.join(observers)}; --camera-topic TOPIC=NAME names them)",
            )
        return observer
    if len(observers) == 1:
        return observers[0]
    raise BadInput(
        log.path,
        f"{flag} {topic}: whose is it? the log has the cameras of {', '.join(observers)}; "
        f"write {flag} {topic}=OBSERVER",
    )


def _topic_type(log, topic: str, flag: str, empty_ok: bool = False) -> str:
    topics = {t.name: t for t in log.topics()}
    info = topics.get(topic)
    if info is None:
        raise BadInput(
            log.path, f"{flag} {topic}: no such topic (topics: {', '.join(sorted(topics))})"
        )
    if info.count == 0 and not empty_ok:
        raise BadInput(log.path, f"{flag} {topic}: the topic has no messages")
    return info.msgtype


def _command_topic(log, topic: str, observer: str, fields) -> _CommandTopic:
    """Check the topic's type and fields on its first message; the columns they give."""
    from vslearn.logs.ros_msgs import (
        COMMAND_FIELDS,
        FieldError,
        json_numeric_keys,
        numeric_columns,
    )

    msgtype = _topic_type(log, topic, "--command-topic")
    where = f"--command-topic {topic} ({msgtype})"
    if fields is None and msgtype not in COMMAND_FIELDS:
        known = ", ".join(t for t in COMMAND_FIELDS)
        raise BadInput(
            log.path,
            f"{where}: not a command message type vslearn knows ({known}); "
            "name its numeric fields with --command-fields",
        )
    stream = log.messages(topics=[topic])
    try:
        first = next(stream, None)
    finally:
        stream.close()  # the reader's file closes now, not when collected
    if first is None:
        raise BadInput(log.path, f"{where}: the topic has no messages")
    paths = list(fields) if fields is not None else COMMAND_FIELDS[msgtype]
    try:
        if paths is None:  # JSON: every numeric top-level key
            keys = json_numeric_keys(first.data)
            if not keys:
                raise FieldError(f"the first message has no numeric field: {str(first.data)[:60]}")
            pairs = [(k, k) for k in keys]
        else:
            pairs = [pair for path in paths for pair in numeric_columns(first.data, path)]
    except FieldError as exc:
        raise BadInput(log.path, f"{where}: {exc}") from None
    from vslearn.logs.tables import COMMAND_PREFIX

    columns = [COMMAND_PREFIX + name for name, _ in pairs]
    return _CommandTopic(topic, observer, msgtype, columns, [p for _, p in pairs])


def _plan(log, config: ExtractConfig | None, streams: dict[str, str]) -> _Plan | None:
    """The foreign-topic plan of one log, checked before any row is written (None: none)."""
    if config is None or not (
        config.command_topics or config.reward_topics or config.episode_topic or config.episode_gap
    ):
        return None
    from vslearn.logs.ros_msgs import REWARD_TYPES

    commands: dict[str, _CommandTopic] = {}
    owner: dict[tuple[str, str], str] = {}
    columns: list[str] = []
    sources: dict[str, str] = {}
    for topic, observer in (config.command_topics or {}).items():
        observer = _observer_for(log, topic, observer, streams, "--command-topic")
        cmd = _command_topic(log, topic, observer, config.command_fields)
        for column, path in zip(cmd.columns, cmd.paths, strict=True):
            other = owner.get((observer, column))
            if other is not None:
                raise BadInput(
                    log.path,
                    f"--command-topic {topic}: column {column} of observer {observer} "
                    f"comes from {other} too",
                )
            owner[observer, column] = topic
            if column not in columns:
                columns.append(column)
                sources[column] = f"{topic} {path}"
        commands[topic] = cmd
    rewards: dict[str, tuple[str, str]] = {}
    for topic, observer in (config.reward_topics or {}).items():
        observer = _observer_for(log, topic, observer, streams, "--reward-topic")
        msgtype = _topic_type(log, topic, "--reward-topic", empty_ok=True)
        if msgtype not in REWARD_TYPES:
            raise BadInput(
                log.path,
                f"--reward-topic {topic} ({msgtype}): not a reward message type "
                "(std_msgs Float32/Float64/Bool/Int*/UInt*, or JSON with a 'reward' key)",
            )
        rewards[topic] = (observer, msgtype)
    if config.episode_topic is not None:
        names = {t.name for t in log.topics()}
        if config.episode_topic not in names:
            raise BadInput(
                log.path,
                f"--episode-topic {config.episode_topic}: no such topic "
                f"(topics: {', '.join(sorted(names))})",
            )
    return _Plan(
        commands,
        rewards,
        config.episode_topic,
        _ns(config.episode_gap),
        _ns(config.command_max_age),
        columns,
        sources,
    )


def _ns(seconds: float | None) -> int | None:
    return None if seconds is None else int(round(seconds * 1e9))


def _command_values(cmd: _CommandTopic, msg, path: str) -> tuple[float, ...]:
    from vslearn.logs.ros_msgs import FieldError, number

    try:
        return tuple(number(msg.data, p) for p in cmd.paths)
    except FieldError as exc:
        raise BadInput(
            path, f"--command-topic {cmd.topic} ({cmd.msgtype}) at t={msg.t_ns / 1e9:.9g} s: {exc}"
        ) from None


def _reward_value(msgtype: str, msg, topic: str, path: str) -> float:
    from vslearn.logs.ros_msgs import JSON_TYPE

    data = msg.data
    try:
        if msgtype == JSON_TYPE:
            if not isinstance(data, dict) or "reward" not in data:
                raise ValueError(f"no 'reward' key in {str(data)[:60]}")
            value = data["reward"]
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"reward {value!r} is not a number")
            return float(value)
        return float(data.data)
    except (ValueError, TypeError, AttributeError) as exc:
        raise BadInput(path, f"--reward-topic {topic} ({msgtype}): {exc}") from None


def held(last: tuple[int, tuple[float, ...]] | None, t_ns: int, max_age_ns: int | None, size: int):
    """Zero-order hold: the values of the last command (``(t_ns, values)``, at or before the
    frame) unless it is older than ``max_age_ns``; NaN when there is none yet or it is too old."""
    if last is None or t_ns < last[0] or (max_age_ns is not None and t_ns - last[0] > max_age_ns):
        return (math.nan,) * size
    return last[1]


# --------------------------------------------------------------------------- rows
class _Rows:
    """Column buffers of one part file, flushed every ``batch_rows`` rows."""

    def __init__(
        self,
        writer,
        log_name: str,
        batch_rows: int,
        inputs: list[str] | None = None,
        targets: tuple[str, ...] = (),
    ):
        self.writer = writer
        self.log_name = log_name
        self.batch_rows = batch_rows
        self.inputs = list(inputs or [])
        self.targets = tuple(targets)  # the profile's custom targets: their columns follow the 20
        self.total = 0
        self._reset()

    def _reset(self) -> None:
        self.meta: list[tuple] = []
        self.vectors: list[np.ndarray] = []
        self.commands: list[tuple[float, ...]] = []

    def add(
        self,
        episode: int,
        step: int,
        t: float,
        observer: str,
        u: tuple[int, int],
        vector: np.ndarray,
        reward: float,
        event: str,
        done: bool,
        inputs: tuple[float, ...] = (),
    ) -> None:
        self.meta.append((episode, step, t, observer, u[0], u[1], reward, event, done))
        self.vectors.append(vector)
        if self.inputs:
            self.commands.append(inputs)
        if len(self.meta) >= self.batch_rows:
            self.flush()

    def flush(self) -> None:
        if not self.meta:
            return
        import pyarrow as pa

        episode, step, t, observer, u_v, u_phi, reward, event, done = zip(*self.meta, strict=True)
        vec = np.vstack(self.vectors)
        n = len(self.meta)
        cols: dict[str, Any] = {
            "log": pa.array([self.log_name] * n, pa.string()),
            "episode": pa.array(np.asarray(episode, np.int64)),
            "step": pa.array(np.asarray(step, np.int64)),
            "t": pa.array(np.asarray(t, np.float64)),
            "observer": pa.array(list(observer), pa.string()),
            "u_v": pa.array(np.asarray(u_v, np.int8)),
            "u_phi": pa.array(np.asarray(u_phi, np.int8)),
        }
        for j, name in enumerate(VECTOR_COLUMNS):
            cols[name] = pa.array(vec[:, j])
        for target, first in (
            ("ball", 0),
            ("goal", len(BALL_FEATURES)),
            ("robot", len(BALL_FEATURES) + len(GOAL_FEATURES)),
        ):
            cols[f"{target}_visible"] = pa.array(~np.isnan(vec[:, first]))
        for k, target in enumerate(self.targets):
            first = len(VECTOR_COLUMNS) + k * len(CUSTOM_TARGET_KEYS)
            visible, *features = custom_target_columns(target)
            cols[visible] = pa.array(~np.isnan(vec[:, first]))
            for j, name in enumerate(features):
                cols[name] = pa.array(vec[:, first + j])
        cols["reward"] = pa.array(np.asarray(reward, np.float64))
        cols["event"] = pa.array(list(event), pa.string())
        cols["done"] = pa.array(np.asarray(done, bool))
        if self.inputs:
            values = np.asarray(self.commands, np.float64).reshape(n, len(self.inputs))
            for j, name in enumerate(self.inputs):
                cols[name] = pa.array(values[:, j])
        schema = self.writer.schema
        self.writer.write(pa.table([cols[f.name] for f in schema], schema=schema))
        self.total += n
        self._reset()


def features_vector(features: dict) -> np.ndarray:
    """The JSON form of /ROBOT/camera/features -> the 20 feature columns (NaN when not visible)."""
    out = np.full(len(VECTOR_COLUMNS), np.nan)
    for j, (target, key) in enumerate(_FEATURE_KEYS):
        entry = features.get(target) if isinstance(features, dict) else None
        if isinstance(entry, dict) and entry.get("visible"):
            try:
                out[j] = float(entry.get(key))
            except (TypeError, ValueError):  # missing or not a number: unknown
                out[j] = math.nan
    return out


def _command(data: Any, where: str) -> tuple[int, int]:
    try:
        v, phi = int(data["v"]), int(data["phi"])
    except (TypeError, KeyError, ValueError):
        raise BadInput(
            where, f"command is not {{'v': -1|0|1, 'phi': -1|0|1}}: {str(data)[:60]}"
        ) from None
    return max(-1, min(1, v)), max(-1, min(1, phi))


@dataclass
class _Frame:
    observer: str
    t_ns: int
    data: Any  # the frame (or the logged features)
    u: tuple[int, int]  # vslearn's own command (u_v, u_phi)
    record: dict | None  # the latest /episode record
    inputs: tuple[float, ...] = ()  # the held foreign commands, in the plan's column order
    reward: float | None = None  # the reward-topic sum since the observer's previous frame
    episode: int | None = None  # the episode counter (--episode-gap / --episode-topic)


def _iter_frames(task: _Task, log, streams=None, plan: _Plan | None = None) -> Iterator[_Frame]:
    """Yield one :class:`_Frame` per frame, joined by time with the commands and records.

    A frame is emitted only once a later message arrives (or the log ends), so a command or
    episode record stamped with the frame's own time is "at or before" it whatever the order
    of equal-time messages in the file.
    """
    streams = (
        streams if streams is not None else camera_streams(log, task.source, task.camera_topics)
    )
    cmd_topics = _cmd_topics(log, streams)
    names = {t.name for t in log.topics()}
    wanted = set(streams) | set(cmd_topics) | ({EPISODE_TOPIC} & names)
    if plan is not None:
        wanted |= set(plan.commands) | set(plan.rewards)
        if plan.episode_topic is not None:
            wanted.add(plan.episode_topic)
    commands: dict[str, tuple[int, int]] = {}
    record: dict | None = None
    pending: list[tuple[str, int, Any]] = []
    emit = _Emitter(plan, streams) if plan is not None else None
    skip_bad = task.config is not None and task.config.skip_bad
    for msg in log.messages(topics=sorted(wanted), bad_frames="mark" if skip_bad else "raise"):
        if pending and msg.t_ns > pending[0][1]:
            for observer, t_ns, data in pending:
                frame = _Frame(observer, t_ns, data, commands.get(observer, (0, 0)), record)
                yield emit(frame) if emit is not None else frame
            pending = []
        if msg.topic in streams:
            pending.append((streams[msg.topic], msg.t_ns, msg.data))
        elif msg.topic in cmd_topics:
            commands[cmd_topics[msg.topic]] = _command(msg.data, f"{log.path} {msg.topic}")
        elif msg.topic == EPISODE_TOPIC and isinstance(msg.data, dict):
            record = msg.data
        if emit is not None:
            emit.take(msg, str(log.path))
    for observer, t_ns, data in pending:
        frame = _Frame(observer, t_ns, data, commands.get(observer, (0, 0)), record)
        yield emit(frame) if emit is not None else frame


class _Emitter:
    """The foreign-topic state of one log's stream: held commands, reward sums, episodes."""

    def __init__(self, plan: _Plan, streams: dict[str, str]):
        self.plan = plan
        self.last: dict[str, tuple[int, tuple[float, ...]]] = {}
        self.reward: dict[str, float] = {}
        self.episode = 0
        self.new_episode = False
        self.last_frame_ns: int | None = None
        # per observer: [(index into the frame's inputs, command topic)] of its columns
        self.slots: dict[str, list[tuple[list[int], _CommandTopic]]] = {}
        for cmd in plan.commands.values():
            idx = [plan.columns.index(c) for c in cmd.columns]
            self.slots.setdefault(cmd.observer, []).append((idx, cmd))
        self.reward_observers = {obs for obs, _ in plan.rewards.values()}

    def take(self, msg, path: str) -> None:
        cmd = self.plan.commands.get(msg.topic)
        if cmd is not None:
            self.last[msg.topic] = (msg.t_ns, _command_values(cmd, msg, path))
        reward = self.plan.rewards.get(msg.topic)
        if reward is not None:
            observer, msgtype = reward
            self.reward[observer] = self.reward.get(observer, 0.0) + _reward_value(
                msgtype, msg, msg.topic, path
            )
        if msg.topic == self.plan.episode_topic:
            self.new_episode = True

    def __call__(self, frame: _Frame) -> _Frame:
        plan = self.plan
        if plan.columns:
            values = [math.nan] * len(plan.columns)
            for idx, cmd in self.slots.get(frame.observer, []):
                got = held(self.last.get(cmd.topic), frame.t_ns, plan.max_age_ns, len(idx))
                for i, v in zip(idx, got, strict=True):
                    values[i] = v
            frame.inputs = tuple(values)
        if frame.observer in self.reward_observers:
            frame.reward = self.reward.pop(frame.observer, 0.0)
        if plan.episodes:
            gap = plan.episode_gap_ns
            if self.last_frame_ns is not None:
                if gap is not None and frame.t_ns - self.last_frame_ns > gap:
                    self.new_episode = True
                if self.new_episode:
                    self.episode += 1
            self.new_episode = False
            self.last_frame_ns = frame.t_ns
            frame.episode = self.episode
        return frame


def _reward(record: dict | None, observer: str) -> float:
    if record is None:
        return 0.0
    value = record.get(f"reward_{observer}", 0.0)
    try:
        return float(value) if value is not None else 0.0
    except (TypeError, ValueError):
        return math.nan


def _episode_fields(
    record: dict | None, index: int, path: str, default_episode: int = 0
) -> tuple[int, int, str, bool]:
    """(episode, step, event, done) of a frame from its /episode record (or its position)."""
    if record is None:
        return default_episode, index, "", False
    from vslearn.logs.tables import INDEX_BOUND

    try:
        episode, step = int(record.get("episode", 0) or 0), int(record.get("step", index))
        fields = (
            episode,
            step,
            str(record.get("event", "") or ""),
            bool(record.get("done", False)),
        )
    except (TypeError, ValueError, OverflowError):
        raise BadInput(path, f"{EPISODE_TOPIC} record is malformed: {str(record)[:80]}") from None
    if max(abs(episode), abs(step)) >= INDEX_BOUND:  # what a feature table may hold
        raise BadInput(
            path,
            f"{EPISODE_TOPIC} record out of range (|episode|, |step| < 2**53): {str(record)[:80]}",
        )
    return fields


def _metadata_episode(log) -> int:
    """The episode number of the ``vslearn`` metadata record (0 if absent): used for frames
    that come before any /episode record."""
    from vslearn.logs.tables import INDEX_BOUND

    value = log.metadata().get("vslearn", {}).get("episode", "0")
    try:
        episode = int(value)
    except (TypeError, ValueError):
        return 0
    if abs(episode) >= INDEX_BOUND:
        raise BadInput(
            log.path, f"vslearn metadata: episode {value} out of range (|episode| < 2**53)"
        )
    return episode


def _extract_log(task: _Task) -> dict:
    """Read one log into its part file; returns the per-log summary."""
    from vslearn.logs.tables import FeatureTableWriter, feature_schema

    log = open_log(Path(task.path))
    default_episode = _metadata_episode(log)
    streams = camera_streams(log, task.source, task.camera_topics)
    plan = _plan(log, task.config, streams)
    inputs = plan.columns if plan is not None else []
    targets = _custom_targets(task.profile) if task.source == "images" else ()
    schema = feature_schema(inputs, plan.sources if plan is not None else None, targets)
    extractors: dict[str, Any] = {}
    steps: dict[str, int] = {}
    episode_of: dict[str, int] = {}
    frames = 0
    bad_frames: list[str] = []
    with FeatureTableWriter(task.part, schema) as writer:
        rows = _Rows(writer, task.path, task.batch_rows, inputs, targets)
        for f in _iter_frames(task, log, streams, plan):
            observer = f.observer
            if isinstance(f.data, BadFrame):  # --skip-bad: no row, counted in the summary
                bad_frames.append(f.data.problem)
                continue
            if task.source == "images":
                fx = extractors.get(observer)
                if fx is None:
                    from vslearn.vision.features import FeatureExtractor

                    fx = extractors[observer] = FeatureExtractor(task.profile, observer)
                vector = fx.vector(f.data)
            else:
                vector = features_vector(f.data)
            if f.episode is not None and episode_of.get(observer) != f.episode:
                episode_of[observer] = f.episode
                steps[observer] = 0
            index = steps.get(observer, 0)
            steps[observer] = index + 1
            episode, step, event, done = _episode_fields(
                f.record, index, task.path, default_episode
            )
            if f.episode is not None:  # --episode-gap / --episode-topic decide
                episode, step = default_episode + f.episode, index
            rows.add(
                episode,
                step,
                f.t_ns / 1e9,
                observer,
                f.u,
                vector,
                f.reward if f.reward is not None else _reward(f.record, observer),
                event,
                done,
                f.inputs,
            )
            frames += 1
        rows.flush()
    return {
        "path": task.path,
        "rows": rows.total,
        "observers": sorted(steps),
        "frames": frames,
        "bad_frames": bad_frames,
        "inputs": inputs,
        "sources": plan.sources if plan is not None else {},
    }


def _custom_targets(profile) -> tuple[str, ...]:
    """The colour profile's custom targets (``[marker]``...): their columns follow the standard ones."""
    return tuple(getattr(profile, "targets", ())) if profile is not None else ()


def _run_task(task: _Task) -> dict:
    """Worker entry point: bad input comes back as a value, so that ``--skip-bad`` can go on
    with the other inputs and report every bad one (its part file is removed here)."""
    try:
        return _extract_log(task)
    except BadInput as exc:
        with contextlib.suppress(FileNotFoundError):
            Path(task.part).unlink()
        return {"path": task.path, "error": str(exc), "bad_path": exc.path, "problem": exc.problem}


# --------------------------------------------------------------------------- entry point
@locks_output("extract", "out")
def extract(config: ExtractConfig, inputs: list[Path], out: Path, *, executor=None) -> dict:
    """Extract the feature table of ``inputs`` (logs, bags, image folders, or folders of them).

    ``executor``: None (local processes), "local", "dask", or an object from
    :func:`vslearn.parallel.get_executor` (not closed here). Returns a summary dict; raises
    BadInput/VslearnError (no output written) on bad input.
    """
    from vslearn.logs.readers import LOG_SUFFIXES
    from vslearn.logs.tables import (
        FeatureTableWriter,
        check_stdout_free,
        copy_to_stdout,
        feature_schema,
        is_stdio,
    )
    from vslearn.parallel import get_executor

    started = time.perf_counter()
    source, colors = config.source, config.colors
    camera_topics, skip_bad = config.camera_topics, config.skip_bad
    to_stdout = is_stdio(out)
    if to_stdout:
        check_stdout_free()
    out = Path(out)
    if out.suffix != ".parquet" and not to_stdout:
        raise VslearnError(f"--out {out}: expected a .parquet file name, or - for stdout")
    profile = None
    if source == "images":
        from vslearn.vision.colors import load_color_profile

        profile = load_color_profile(colors)
    if not inputs:
        raise VslearnError("no inputs given")
    paths: list[Path] = []
    missing: list[dict] = []
    for raw in inputs:
        try:
            paths.extend(find_inputs([Path(raw)], LOG_SUFFIXES))
        except BadInput as exc:
            if not skip_bad:
                raise
            missing.append(
                {"path": str(raw), "error": str(exc), "bad_path": exc.path, "problem": exc.problem}
            )
    shard_meta = None
    if config.shard is not None:
        config.shard.check(len(paths), "input files")
        shard_meta = _shard_metadata(config, paths)
        span = config.shard.span(len(paths))
        paths = paths[span.start : span.stop]
    stdout_dir = Path(tempfile.mkdtemp(prefix="vslearn-extract-")) if to_stdout else None
    table_path = stdout_dir / "stdout.parquet" if stdout_dir is not None else out
    table_path.parent.mkdir(parents=True, exist_ok=True)
    from vslearn.logs.leftovers import remove_leftovers, temp_prefix

    remove_leftovers(table_path.parent, names=(table_path.name,))  # what a killed extract left
    partdir = Path(
        tempfile.mkdtemp(prefix=temp_prefix(table_path.name, folder=True), dir=table_path.parent)
    )
    try:
        tasks = [
            _Task(
                str(p),
                str(partdir / f"{i:06d}.parquet"),
                source,
                profile,
                camera_topics,
                BATCH_ROWS,
                config,
            )
            for i, p in enumerate(paths)
        ]
        own = executor is None or isinstance(executor, str)
        ex = get_executor(executor or "local") if own else executor
        try:
            results = ex.map(_run_task, tasks, f"extract ({source})", unit="logs")
        finally:
            if own:
                ex.close()
        bad = missing + [r for r in results if "error" in r]
        if bad and not skip_bad:
            more = (
                f" (and {len(bad) - 1} more bad input(s); `vslearn extract --skip-bad` "
                "processes the rest)"
                if len(bad) > 1
                else ""
            )
            raise BadInput(bad[0]["bad_path"], bad[0]["problem"] + more)
        good = [(t, r) for t, r in zip(tasks, results, strict=True) if "error" not in r]
        if not good:
            raise VslearnError(f"none of the {len(bad)} input(s) could be read: " + bad[0]["error"])
        inputs: list[str] = []
        sources: dict[str, str] = {}
        for _, r in good:
            for column in r.get("inputs", []):
                if column not in inputs:
                    inputs.append(column)
                    sources[column] = r["sources"][column]
        targets = _custom_targets(profile) if source == "images" else ()
        schema = feature_schema(inputs, sources, targets)
        if shard_meta is not None:
            schema = schema.with_metadata({**(schema.metadata or {}), **shard_meta})
        rows, visible = concatenate_parts(
            [t.part for t, _ in good], table_path, FeatureTableWriter, schema, targets
        )
        if to_stdout:
            copy_to_stdout(table_path)
    finally:
        shutil.rmtree(partdir, ignore_errors=True)
        if stdout_dir is not None:
            shutil.rmtree(stdout_dir, ignore_errors=True)
    seconds = time.perf_counter() - started
    frames = sum(r["frames"] for _, r in good)
    shard = {"shard": str(config.shard)} if config.shard is not None else {}
    return shard | {
        "out": str(out),
        "source": source,
        "colors": profile.name if profile is not None else None,
        "inputs": len(tasks) + len(missing),
        "logs": len(good),
        "skipped": len(bad),
        "skipped_files": [{"path": r["path"], "problem": r["error"]} for r in bad],
        "skipped_frames": sum(len(r["bad_frames"]) for _, r in good),
        "skipped_frame_files": [
            {"path": r["path"], "frames": len(r["bad_frames"]), "first": r["bad_frames"][0]}
            for _, r in good
            if r["bad_frames"]
        ],
        "rows": rows,
        "observers": sorted({o for _, r in good for o in r["observers"]}),
        "command_columns": inputs,
        "targets": list(targets),
        "visible": {t: (visible[t] / rows if rows else 0.0) for t in (*TARGETS, *targets)},
        "seconds": round(seconds, 3),
        "frames_per_second": round(frames / seconds, 1) if seconds > 0 else None,
    }


#: Parquet key-value metadata of a shard's table (extract --shard): which shard of which run
SHARD_KEY = b"vslearn.shard"


def _shard_metadata(config: ExtractConfig, paths: list[Path]) -> dict[bytes, bytes]:
    """The shard, the whole run's input count and a key of the run (every input path and
    setting but the shard): vslearn merge checks them and drops them."""
    import hashlib
    import json
    from dataclasses import asdict

    span = config.shard.span(len(paths))
    run = {"inputs": [str(p) for p in paths], "config": {**asdict(config), "shard": None}}
    key = hashlib.sha256(json.dumps(run, sort_keys=True, default=str).encode()).hexdigest()
    doc = {
        "stage": "extract",
        "shard": list(config.shard),
        "items": len(paths),
        "span": [span.start, span.stop],
        "key": key[:16],
    }
    return {SHARD_KEY: json.dumps(doc).encode()}


def concatenate_parts(
    parts: list[str], out: Path, writer_cls, schema=None, targets: tuple[str, ...] = ()
) -> tuple[int, dict[str, int]]:
    """Concatenate part files in order into ``out`` (atomic), one row group at a time; a
    command column that a part lacks (a log without that command topic) is NaN there."""
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    visible = dict.fromkeys((*TARGETS, *targets), 0)
    schema = schema if schema is not None else FEATURE_SCHEMA
    with writer_cls(out, schema) as writer:
        for part in parts:
            pf = pq.ParquetFile(part, page_checksum_verification=True)
            for i in range(pf.num_row_groups):
                table = pf.read_row_group(i)
                for name in schema.names:
                    if name not in table.column_names:
                        table = table.append_column(
                            name, pa.array(np.full(table.num_rows, np.nan), pa.float64())
                        )
                for t in visible:
                    visible[t] += int(
                        pc.sum(table.column(f"{t}_visible").cast(pa.int64())).as_py() or 0
                    )
                writer.write(table)
            pf.close()
        rows = writer.rows
    return rows, visible
