"""A chunked MCAP writer with a cheap per-message path, byte-identical to ``mcap.writer.Writer``.

``mcap.writer.Writer`` builds a dataclass, updates its statistics and writes five fields
through a BytesIO for every message: most of ``vslearn collect``'s time without images.
This writer packs a message's record with one ``struct`` call into the chunk's bytearray and
keeps only the indexes. It writes what ``Writer(fh, chunk_size=..., compression=ZSTD,
enable_data_crcs=True)`` writes with its other options at their defaults (every index,
repeated schemas and channels, statistics, summary offsets, CRCs), record for record and
byte for byte: tests/logs/test_mcap_file.py compares the two on generated logs.
"""

from __future__ import annotations

import struct
import zlib
from typing import BinaryIO

import zstandard
from mcap.opcode import Opcode

MAGIC = b"\x89MCAP0\r\n"
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_RECORD = struct.Struct("<BQ")  # opcode, body length
_MESSAGE = struct.Struct("<BQHIQQ")  # + channel, sequence, log time, publish time
_MESSAGE_HEAD = 2 + 4 + 8 + 8
_INDEX_ENTRY = struct.Struct("<QQ")


def _text(value: str) -> bytes:
    data = value.encode()
    return _U32.pack(len(data)) + data


def _record(opcode: int, body: bytes) -> bytes:
    return _RECORD.pack(opcode, len(body)) + body


def _string_map(values: dict[str, str]) -> bytes:
    body = b"".join(_text(k) + _text(v) for k, v in values.items())
    return _U32.pack(len(body)) + body


class McapFileWriter:
    """Write one chunked, zstd-compressed MCAP file to ``fh`` (see the module docstring)."""

    def __init__(self, fh: BinaryIO, chunk_size: int = 1 << 20, profile: str = "", library=""):
        self._fh = fh
        self._chunk_size = chunk_size
        self._position = 0
        self._data_crc = 0
        self._schemas: list[bytes] = []  # schema records, id = index + 1
        self._channels: list[bytes] = []  # channel records, id = index + 1
        self._message_counts: dict[int, int] = {}  # per channel, in order of first message
        self._message_count = 0
        self._start_time = self._end_time = 0
        self._metadata_count = 0
        self._metadata_indexes: list[bytes] = []
        self._chunk_indexes: list[bytes] = []
        self._new_chunk()
        self._write_data(MAGIC + _record(Opcode.HEADER, _text(profile) + _text(library)))

    # -- the data section -----------------------------------------------------------------
    def _write_data(self, data: bytes) -> None:
        self._data_crc = zlib.crc32(data, self._data_crc)
        self._fh.write(data)
        self._position += len(data)

    def _new_chunk(self) -> None:
        self._chunk = bytearray()
        self._chunk_messages = 0
        self._chunk_start = self._chunk_end = 0
        self._chunk_index: dict[int, list[int]] = {}  # channel -> [time, offset, time, ...]

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema_id = len(self._schemas) + 1
        body = _U16.pack(schema_id) + _text(name) + _text(encoding) + _U32.pack(len(data)) + data
        self._schemas.append(_record(Opcode.SCHEMA, body))
        self._add_to_chunk(self._schemas[-1])
        return schema_id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int) -> int:
        channel_id = len(self._channels) + 1
        body = _U16.pack(channel_id) + _U16.pack(schema_id) + _text(topic)
        self._channels.append(_record(Opcode.CHANNEL, body + _text(message_encoding) + b"\0" * 4))
        self._add_to_chunk(self._channels[-1])
        return channel_id

    def _add_to_chunk(self, record: bytes) -> None:
        self._chunk += record
        if len(self._chunk) > self._chunk_size:
            self._finish_chunk()

    def add_message(self, channel_id: int, sequence: int, log_time: int, data: bytes) -> None:
        """One message, published when it was logged (log time = publish time)."""
        if self._message_count:
            if log_time < self._start_time:
                self._start_time = log_time
            if log_time > self._end_time:
                self._end_time = log_time
        else:
            self._start_time = log_time
            self._end_time = max(log_time, self._end_time)
        self._message_count += 1
        counts = self._message_counts
        counts[channel_id] = counts.get(channel_id, 0) + 1
        chunk = self._chunk
        if self._chunk_messages:
            if log_time < self._chunk_start:
                self._chunk_start = log_time
            if log_time > self._chunk_end:
                self._chunk_end = log_time
        else:
            self._chunk_start = log_time
            self._chunk_end = max(log_time, self._chunk_end)
        self._chunk_messages += 1
        index = self._chunk_index.get(channel_id)
        if index is None:
            index = self._chunk_index[channel_id] = []
        index += (log_time, len(chunk))
        chunk += _MESSAGE.pack(
            Opcode.MESSAGE, _MESSAGE_HEAD + len(data), channel_id, sequence, log_time, log_time
        )
        chunk += data
        if len(chunk) > self._chunk_size:
            self._finish_chunk()

    def _finish_chunk(self) -> None:
        if not self._chunk_messages:
            return  # as mcap: schema and channel records wait for the first message's chunk
        data = bytes(self._chunk)
        packed = zstandard.compress(data)
        times = _U64.pack(self._chunk_start) + _U64.pack(self._chunk_end)
        chunk = _record(
            Opcode.CHUNK,
            times
            + _U64.pack(len(data))
            + _U32.pack(zlib.crc32(data))
            + _text("zstd")
            + _U64.pack(len(packed))
            + packed,
        )
        chunk_start = self._position
        self._write_data(chunk)
        index_start = self._position
        offsets, indexes = b"", []
        for channel_id, entries in self._chunk_index.items():
            offsets += _U16.pack(channel_id) + _U64.pack(index_start + sum(map(len, indexes)))
            pairs = struct.pack(f"<{len(entries)}Q", *entries)
            indexes.append(
                _record(Opcode.MESSAGE_INDEX, _U16.pack(channel_id) + _U32.pack(len(pairs)) + pairs)
            )
        index_data = b"".join(indexes)
        self._write_data(index_data)
        self._chunk_indexes.append(
            _record(
                Opcode.CHUNK_INDEX,
                times
                + _U64.pack(chunk_start)
                + _U64.pack(len(chunk))
                + _U32.pack(len(offsets))
                + offsets
                + _U64.pack(len(index_data))
                + _text("zstd")
                + _U64.pack(len(packed))
                + _U64.pack(len(data)),
            )
        )
        self._new_chunk()

    def add_metadata(self, name: str, values: dict[str, str]) -> None:
        """A metadata record, written at once (between chunks, as mcap does)."""
        record = _record(Opcode.METADATA, _text(name) + _string_map(values))
        offset = self._position
        self._write_data(record)
        self._metadata_count += 1
        self._metadata_indexes.append(
            _record(Opcode.METADATA_INDEX, _U64.pack(offset) + _U64.pack(len(record)) + _text(name))
        )

    # -- the summary section --------------------------------------------------------------
    def finish(self) -> None:
        """The last chunk, the data end, the summary and the footer (the stream stays open)."""
        self._finish_chunk()
        self._write_data(_record(Opcode.DATA_END, _U32.pack(self._data_crc)))
        summary_start = self._position
        counts = b"".join(_U16.pack(c) + _U64.pack(n) for c, n in self._message_counts.items())
        statistics = _record(
            Opcode.STATISTICS,
            _U64.pack(self._message_count)
            + _U16.pack(len(self._schemas))
            + _U32.pack(len(self._channels))
            + _U32.pack(0)  # attachments
            + _U32.pack(self._metadata_count)
            + _U32.pack(len(self._chunk_indexes))
            + _U64.pack(self._start_time)
            + _U64.pack(self._end_time)
            + _U32.pack(len(counts))
            + counts,
        )
        groups = [
            (Opcode.SCHEMA, b"".join(self._schemas)),
            (Opcode.CHANNEL, b"".join(self._channels)),
            (Opcode.STATISTICS, statistics),
            (Opcode.CHUNK_INDEX, b"".join(self._chunk_indexes)),
            (Opcode.ATTACHMENT_INDEX, b""),
            (Opcode.METADATA_INDEX, b"".join(self._metadata_indexes)),
        ]
        summary, offsets = b"", b""
        for opcode, group in groups:
            offsets += _record(
                Opcode.SUMMARY_OFFSET,
                bytes([opcode]) + _U64.pack(summary_start + len(summary)) + _U64.pack(len(group)),
            )
            summary += group
        offset_start = summary_start + len(summary)
        summary += offsets
        footer_head = _RECORD.pack(Opcode.FOOTER, 8 + 8 + 4)
        footer_head += _U64.pack(summary_start) + _U64.pack(offset_start)
        crc = zlib.crc32(footer_head, zlib.crc32(summary))
        self._fh.write(summary + footer_head + _U32.pack(crc) + MAGIC)
