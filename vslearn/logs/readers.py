"""One reader interface over MCAP files, ROS1/ROS2 bags and folders of image files.

``open_log(path)`` returns a :class:`LogReader`; ``messages()`` yields :class:`Message`
objects in time order with decoded payloads: images as (H, W, 3) uint8 RGB arrays,
JSON as dicts, other ROS messages as their decoded objects.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vslearn.errors import BadInput, one_line
from vslearn.logs.images import IMAGE_SUFFIXES, decode_image_message, read_image_file
from vslearn.logs.integrity import verify_mcap_sections
from vslearn.logs.ros_msgs import IMAGE_TYPES, normalise_msgtype, register_extra_types

IMAGE_FOLDER_TOPIC = "/image"
IMAGE_FILE_TYPE = "image_file"


@dataclass(frozen=True)
class TopicInfo:
    name: str
    msgtype: str
    count: int
    encoding: str = ""


@dataclass
class Message:
    topic: str
    t_ns: int
    msgtype: str
    data: Any

    @property
    def is_image(self) -> bool:
        return self.msgtype in IMAGE_TYPES or self.msgtype == IMAGE_FILE_TYPE


@dataclass(frozen=True)
class BadFrame:
    """The data of a camera frame that could not be decoded, yielded in its place when
    ``messages(bad_frames="mark")`` asks for it (``extract --skip-bad`` skips and counts it)."""

    problem: str


def _bad_frame(path: Path, topic: str, t_ns: int, exc: BadInput, mark: bool) -> BadFrame:
    """A frame that failed to decode: marked, or bad input naming the file and the time."""
    t_ns = int(t_ns)
    where = f"{topic} at t={t_ns // 10**9}.{t_ns % 10**9:09d} s" if topic else ""
    if mark:
        return BadFrame(f"{where}: {exc.problem}" if where else str(exc))
    if where:
        raise BadInput(path, f"{where}: {exc.problem}") from None
    raise exc


@dataclass
class LogReader:
    """Base of every reader: a path, its kind, and the three questions users ask."""

    path: Path
    kind: str = "log"
    _topics: list[TopicInfo] = field(default_factory=list)

    def topics(self) -> list[TopicInfo]:
        return list(self._topics)

    def metadata(self) -> dict[str, dict[str, str]]:
        return {}

    def time_range_ns(self) -> tuple[int, int] | None:
        return None

    def messages(
        self, topics: Iterable[str] | None = None, decode: bool = True, bad_frames: str = "raise"
    ) -> Iterator[Message]:
        """The messages in time order. A camera frame that does not decode (empty, above the
        pixel bound, damaged) is BadInput naming the file, topic and time; with
        ``bad_frames="mark"`` a :class:`BadFrame` is yielded as its data instead."""
        raise NotImplementedError


# --------------------------------------------------------------------------- MCAP
class McapLog(LogReader):
    """An MCAP file: ours (ros2 Image + JSON channels) or foreign (ros2msg / json).

    Every CRC the file carries is checked: the summary and data section CRCs on opening,
    each chunk's CRC when its messages are read. A mismatch is BadInput ("corrupted: ...").
    """

    def __init__(self, path: Path):
        super().__init__(Path(path), "mcap")
        from mcap.reader import make_reader

        self._make_reader = make_reader
        try:
            with open(self.path, "rb") as fh:
                magic = fh.read(8)
                if magic != b"\x89MCAP0\r\n":
                    raise BadInput(self.path, "not an MCAP file (bad magic bytes)")
                verify_mcap_sections(self.path)
                fh.seek(0)
                reader = make_reader(fh, validate_crcs=True)
                summary = reader.get_summary()
                self._meta = (
                    {m.name: dict(m.metadata) for m in reader.iter_metadata()} if summary else None
                )
        except BadInput:
            raise
        except Exception as exc:  # mcap raises many types for damaged files
            raise BadInput(
                self.path, f"damaged MCAP file ({type(exc).__name__}: {one_line(exc)})"
            ) from None
        if summary is None:
            raise BadInput(
                self.path,
                "MCAP file has no summary: truncated or not finished (was the writer closed?)",
            )
        self._summary = summary
        counts = summary.statistics.channel_message_counts if summary.statistics else {}
        self._topics = [
            TopicInfo(
                ch.topic, self._msgtype(ch.schema_id), counts.get(cid, 0), ch.message_encoding
            )
            for cid, ch in sorted(summary.channels.items())
        ]
        self._check_complete()

    def _check_complete(self) -> None:
        """A file cut short keeps its footer only by luck; verify the data end is consistent."""
        size = self.path.stat().st_size
        for index in self._summary.chunk_indexes:
            if index.chunk_start_offset + index.chunk_length > size:
                raise BadInput(self.path, "MCAP file is truncated (a chunk extends past the end)")

    def _msgtype(self, schema_id: int) -> str:
        schema = self._summary.schemas.get(schema_id)
        if schema is None:
            return "json" if schema_id == 0 else "unknown"
        if schema.encoding == "jsonschema":
            return "json"
        return normalise_msgtype(schema.name)

    def metadata(self) -> dict[str, dict[str, str]]:
        return dict(self._meta or {})

    def time_range_ns(self) -> tuple[int, int] | None:
        stats = self._summary.statistics
        if stats is None or stats.message_count == 0:
            return None
        return int(stats.message_start_time), int(stats.message_end_time)

    def messages(
        self, topics: Iterable[str] | None = None, decode: bool = True, bad_frames: str = "raise"
    ) -> Iterator[Message]:
        from mcap.stream_reader import CRCValidationError
        from mcap_ros2.decoder import DecoderFactory

        wanted = set(topics) if topics is not None else None
        factory = DecoderFactory()
        decoders: dict[int, Any] = {}
        try:
            with open(self.path, "rb") as fh:
                reader = self._make_reader(fh, validate_crcs=True)
                for schema, channel, message in reader.iter_messages(
                    topics=list(wanted) if wanted is not None else None, log_time_order=True
                ):
                    msgtype = self._msgtype(channel.schema_id)
                    data: Any = message.data
                    if decode:
                        data = self._decode(
                            factory, decoders, schema, channel, msgtype, message.data
                        )
                        if msgtype in IMAGE_TYPES:
                            try:
                                data = decode_image_message(msgtype, data, str(self.path))
                            except BadInput as exc:
                                data = _bad_frame(
                                    self.path,
                                    channel.topic,
                                    message.log_time,
                                    exc,
                                    bad_frames == "mark",
                                )
                    yield Message(channel.topic, int(message.log_time), msgtype, data)
        except BadInput:
            raise
        except CRCValidationError as exc:
            raise BadInput(self.path, self._crc_problem(exc)) from None
        except Exception as exc:
            raise BadInput(
                self.path, f"damaged MCAP data ({type(exc).__name__}: {one_line(exc)})"
            ) from None

    def _crc_problem(self, exc) -> str:
        chunk = exc.record
        for index in self._summary.chunk_indexes:
            if (
                index.message_start_time == getattr(chunk, "message_start_time", None)
                and index.message_end_time == chunk.message_end_time
                and index.uncompressed_size == chunk.uncompressed_size
                and index.compressed_size == len(chunk.data)
            ):
                return f"corrupted: CRC mismatch in chunk at offset {index.chunk_start_offset}"
        return f"corrupted: CRC mismatch in a chunk ({exc})"

    def _decode(self, factory, decoders, schema, channel, msgtype, payload):
        """The message object (an image's still encoded: ``messages`` decodes it)."""
        if channel.message_encoding == "json":
            return json.loads(payload)
        cdr = (
            channel.message_encoding == "cdr"
            and schema is not None
            and schema.encoding == "ros2msg"
        )
        if cdr:
            if schema.id not in decoders:
                decoders[schema.id] = factory.decoder_for(channel.message_encoding, schema)
            return decoders[schema.id](payload)
        if msgtype in IMAGE_TYPES:
            schema_encoding = schema.encoding if schema is not None else "none"
            raise BadInput(
                self.path,
                f"{channel.topic}: {msgtype} in message encoding "
                f"{channel.message_encoding!r} (schema {schema_encoding!r}); vslearn reads "
                "image channels in cdr with a ros2msg schema",
            )
        return payload


# --------------------------------------------------------------------------- ROS bags
_TYPESTORE = None


def _typestore():
    """The ROS 2 Humble type store plus the types it lacks that vslearn reads (ackermann_msgs)."""
    global _TYPESTORE
    if _TYPESTORE is None:
        from rosbags.typesys import Stores, get_typestore

        store = get_typestore(Stores.ROS2_HUMBLE)
        register_extra_types(store)
        _TYPESTORE = store
    return _TYPESTORE


class RosbagLog(LogReader):
    """A ROS1 bag (.bag) or a ROS2 bag folder (sqlite3 or mcap storage) through rosbags.

    rosbags checks MCAP chunk CRCs itself; the MCAP summary and data section CRCs of a ROS2
    bag's .mcap files are checked here on opening. ROS1 bags and sqlite3 storage carry none.
    """

    def __init__(self, path: Path):
        super().__init__(Path(path), "ros1 bag" if Path(path).suffix == ".bag" else "ros2 bag")
        from rosbags.highlevel import AnyReader

        if self.path.is_dir():
            for storage in sorted(self.path.glob("*.mcap")):
                try:
                    verify_mcap_sections(storage)
                except BadInput:
                    raise
                except Exception as exc:
                    raise BadInput(
                        storage, f"damaged MCAP file ({type(exc).__name__}: {one_line(exc)})"
                    ) from None

        self._AnyReader = AnyReader
        try:
            with AnyReader([self.path], default_typestore=_typestore()) as reader:
                self._topics = [
                    TopicInfo(
                        c.topic,
                        normalise_msgtype(c.msgtype),
                        c.msgcount,
                        "ros1" if self.kind == "ros1 bag" else "cdr",
                    )
                    for c in reader.connections
                ]
                self._range = (
                    (int(reader.start_time), int(reader.end_time)) if reader.message_count else None
                )
        except Exception as exc:
            raise BadInput(
                self.path, f"not a readable ROS bag ({type(exc).__name__}: {one_line(exc)})"
            ) from None

    def time_range_ns(self) -> tuple[int, int] | None:
        return self._range

    def messages(
        self, topics: Iterable[str] | None = None, decode: bool = True, bad_frames: str = "raise"
    ) -> Iterator[Message]:
        wanted = set(topics) if topics is not None else None
        try:
            with self._AnyReader([self.path], default_typestore=_typestore()) as reader:
                conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
                for conn, t_ns, raw in reader.messages(connections=conns):
                    msgtype = normalise_msgtype(conn.msgtype)
                    data: Any = raw
                    if decode:
                        data = reader.deserialize(raw, conn.msgtype)
                        if msgtype in IMAGE_TYPES:
                            try:
                                data = decode_image_message(msgtype, data, str(self.path))
                            except BadInput as exc:
                                mark = bad_frames == "mark"
                                data = _bad_frame(self.path, conn.topic, t_ns, exc, mark)
                    yield Message(conn.topic, int(t_ns), msgtype, data)
        except BadInput:
            raise
        except Exception as exc:
            raise BadInput(
                self.path, f"damaged ROS bag data ({type(exc).__name__}: {one_line(exc)})"
            ) from None


# --------------------------------------------------------------------------- image folders
class ImageFolderLog(LogReader):
    """A folder of image files, frames in file-name order at a nominal rate (default 10 Hz)."""

    def __init__(self, path: Path, dt: float = 0.1):
        super().__init__(Path(path), "image folder")
        self.files = sorted(
            p for p in self.path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()
        )
        if not self.files:
            raise BadInput(self.path, "folder holds no image files")
        self.dt = dt
        self._topics = [TopicInfo(IMAGE_FOLDER_TOPIC, IMAGE_FILE_TYPE, len(self.files), "file")]

    def time_range_ns(self) -> tuple[int, int] | None:
        return 0, int(round((len(self.files) - 1) * self.dt * 1e9))

    def messages(
        self, topics: Iterable[str] | None = None, decode: bool = True, bad_frames: str = "raise"
    ) -> Iterator[Message]:
        if topics is not None and IMAGE_FOLDER_TOPIC not in set(topics):
            return
        for i, file in enumerate(self.files):
            data: Any = file
            if decode:
                try:
                    data = read_image_file(file)
                except BadInput as exc:  # the file names the frame: no topic or time needed
                    data = _bad_frame(file, "", 0, exc, bad_frames == "mark")
            yield Message(IMAGE_FOLDER_TOPIC, int(round(i * self.dt * 1e9)), IMAGE_FILE_TYPE, data)


# --------------------------------------------------------------------------- discovery
def is_ros2_bag(path: Path) -> bool:
    return path.is_dir() and (path / "metadata.yaml").is_file()


def is_image_folder(path: Path) -> bool:
    return path.is_dir() and any(p.suffix.lower() in IMAGE_SUFFIXES for p in path.iterdir())


def open_log(path: str | Path) -> LogReader:
    """Open a log of any supported kind, judged by its name and contents."""
    path = Path(path)
    if not path.exists():
        raise BadInput(path, "no such file or folder")
    if path.is_file():
        if path.suffix == ".mcap":
            return McapLog(path)
        if path.suffix == ".bag":
            return RosbagLog(path)
        with open(path, "rb") as fh:
            head = fh.read(13)
        if head.startswith(b"\x89MCAP0"):
            return McapLog(path)
        if head.startswith(b"#ROSBAG V2.0"):
            return RosbagLog(path)
        raise BadInput(
            path, "not a log: expected .mcap, .bag, a ROS2 bag folder or an image folder"
        )
    if is_ros2_bag(path):
        return RosbagLog(path)
    if is_image_folder(path):
        return ImageFolderLog(path)
    raise BadInput(path, "folder holds no logs, bags or image files")


LOG_SUFFIXES = {".mcap", ".bag"}
TABLE_SUFFIXES = {".parquet", ".csv"}


def find_inputs(paths: Iterable[str | Path], suffixes: set[str] | None = None) -> list[Path]:
    """Expand files and folders into the logs (or tables) they hold, sorted, without duplicates.

    A folder is searched recursively for .mcap and .bag files and ROS2 bag folders; a
    folder whose only content is image files is itself one input (an image folder).
    """
    suffixes = suffixes if suffixes is not None else LOG_SUFFIXES
    found: list[Path] = []
    for raw in paths:
        path = Path(raw)
        if not path.exists():
            raise BadInput(path, "no such file or folder")
        if path.is_file():
            found.append(path)
            continue
        if is_ros2_bag(path):
            found.append(path)
            continue
        hits = _walk(path, suffixes)
        if not hits:
            kinds = ", ".join(sorted(suffixes))
            raise BadInput(
                path, f"folder holds no inputs ({kinds}, ROS2 bag folders or image files)"
            )
        found.extend(hits)
    seen: set[Path] = set()
    unique = []
    for p in found:
        key = p.resolve()
        if key not in seen:
            seen.add(key)
            unique.append(p)
    return unique


def _walk(folder: Path, suffixes: set[str]) -> list[Path]:
    hits: list[Path] = []
    has_images = False
    for child in sorted(folder.iterdir()):
        if child.name.startswith("."):
            continue
        if child.is_dir():
            hits.extend([child] if is_ros2_bag(child) else _walk(child, suffixes))
        elif child.suffix.lower() in suffixes:
            hits.append(child)
        elif child.suffix.lower() in IMAGE_SUFFIXES:
            has_images = True
    if not hits and has_images and LOG_SUFFIXES & suffixes:
        hits.append(folder)
    return hits


def image_size(data: np.ndarray) -> tuple[int, int]:
    """(width, height) of a decoded frame."""
    return int(data.shape[1]), int(data.shape[0])
