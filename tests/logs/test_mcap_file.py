"""The fast MCAP path against the reference: McapFileWriter gives mcap.writer.Writer's bytes,
and json_payload gives write_json's bytes (so collect's logs do not change)."""

from __future__ import annotations

import io
import json
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.writer import CompressionType, Writer

from vslearn.logs.artifacts import _jsonable
from vslearn.logs.mcap_file import McapFileWriter
from vslearn.logs.mcap_writer import McapLogWriter, json_payload
from vslearn.logs.readers import open_log

_TOPICS = ["/a", "/b/cmd", "/c/camera/features"]
# one log, as operations: a schema, a channel (of a registered schema), a message (on a
# registered channel, at a time that may go back), a metadata record
_OPS = st.lists(
    st.one_of(
        st.tuples(
            st.just("schema"), st.sampled_from(["s1", "vslearn.Json"]), st.binary(max_size=40)
        ),
        st.tuples(st.just("channel"), st.sampled_from(_TOPICS), st.sampled_from(["json", "cdr"])),
        st.tuples(st.just("message"), st.integers(0, 10**12), st.binary(max_size=300)),
        st.tuples(
            st.just("metadata"),
            st.text(max_size=8),
            st.dictionaries(st.text(max_size=6), st.text(max_size=12), max_size=3),
        ),
    ),
    max_size=60,
)


def _both(ops, chunk_size: int) -> tuple[bytes, bytes]:
    ref, fast = io.BytesIO(), io.BytesIO()
    writer = Writer(
        ref, chunk_size=chunk_size, compression=CompressionType.ZSTD, enable_data_crcs=True
    )
    writer.start(profile="ros2", library="vslearn")
    ours = McapFileWriter(fast, chunk_size=chunk_size, profile="ros2", library="vslearn")
    schemas = channels = 0
    sequence: dict[int, int] = {}
    for op in ops:
        if op[0] == "schema":
            schemas = writer.register_schema(op[1], "jsonschema", op[2])
            assert ours.register_schema(op[1], "jsonschema", op[2]) == schemas
        elif op[0] == "channel" and schemas:
            channels = writer.register_channel(op[1], op[2], schemas)
            assert ours.register_channel(op[1], op[2], schemas) == channels
        elif op[0] == "message" and channels:
            channel = 1 + op[1] % channels
            seq = sequence[channel] = sequence.get(channel, -1) + 1
            writer.add_message(
                channel, log_time=op[1], data=op[2], publish_time=op[1], sequence=seq
            )
            ours.add_message(channel, seq, op[1], op[2])
        elif op[0] == "metadata":
            writer.add_metadata(op[1], op[2])
            ours.add_metadata(op[1], op[2])
    writer.finish()
    ours.finish()
    return ref.getvalue(), fast.getvalue()


@settings(max_examples=150, deadline=None)
@given(ops=_OPS, chunk_size=st.sampled_from([1, 64, 700, 1 << 20]))
def test_the_file_writer_writes_the_bytes_of_mcap_writer(ops, chunk_size):
    ref, fast = _both(ops, chunk_size)
    assert fast == ref


_PLAIN = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**70), 2**70)
    | st.floats()  # nan and infinities too: null in both paths
    | st.text(max_size=6)
    | st.builds(np.float64, st.floats())
    | st.builds(np.float32, st.floats(width=32))
    | st.builds(np.int64, st.integers(-(2**63), 2**63 - 1))
    | st.builds(np.bool_, st.booleans()),
    lambda inner: (
        st.lists(inner, max_size=4)
        | st.tuples(inner, inner)
        | st.dictionaries(st.text(max_size=5), inner, max_size=4)
    ),
    max_leaves=25,
)


@settings(max_examples=200, deadline=None)
@given(obj=_PLAIN)
def test_json_payload_is_the_bytes_of_write_json(obj):
    reference = json.dumps(_jsonable(obj), separators=(",", ":")).encode()
    assert json_payload(obj) == reference


def test_a_log_written_through_both_json_paths_decodes_to_the_same_messages(tmp_path):
    message = {"ball": {"visible": True, "area": 3.5, "cx": np.float64(1 / 3), "r": math.inf}}
    paths = [tmp_path / "reference.mcap", tmp_path / "fast.mcap"]
    with McapLogWriter(paths[0]) as w:
        w.write_json("/shooter/camera/features", 5, message)
    with McapLogWriter(paths[1]) as w:
        w.write_json_payload("/shooter/camera/features", 5, json_payload(message))
    assert paths[0].read_bytes() == paths[1].read_bytes()
    decoded = [list(open_log(p).messages()) for p in paths]
    assert decoded[0] == decoded[1] and len(decoded[0]) == 1


def test_chunks_end_where_mcap_ends_them_at_every_chunk_size():
    """A chunk ends once it is *larger* than chunk_size: every size from 1 to 400 on one
    log, so that a chunk of exactly chunk_size bytes occurs."""
    ops = [("schema", "s1", b"{}"), ("channel", "/a", "json"), ("channel", "/b/cmd", "json")]
    ops += [("message", 10 * i, b"x" * (i % 7)) for i in range(30)]
    ops.insert(12, ("metadata", "m", {"k": "v"}))
    for chunk_size in range(1, 401):
        ref, fast = _both(ops, chunk_size)
        assert fast == ref, chunk_size
