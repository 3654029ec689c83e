"""Corrupted data is never used silently: MCAP CRCs and Parquet page checksums on read."""

from __future__ import annotations

import math
import re
import struct

import numpy as np
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from vslearn.errors import BadInput
from vslearn.logs.readers import open_log
from vslearn.logs.tables import (
    CORRUPTED_PAGE,
    FEATURE_SCHEMA,
    FeatureTableWriter,
    read_feature_table,
    write_table_atomic,
)


def _episode(path, steps=4):
    """One of our episodes (logged features, no images) as extract's tests write it."""
    from tests.stages.test_extract import write_log

    return write_log(path, steps=steps, images=False)


def _mutated(path, pos, xor=0x5A):
    data = bytearray(path.read_bytes())
    data[pos] ^= xor
    path.write_bytes(bytes(data))


def _messages(path):
    return [(m.topic, m.t_ns, m.data) for m in open_log(path).messages()]


def test_vslearn_writes_every_mcap_crc(tmp_path):
    path = _episode(tmp_path / "ep.mcap")
    data = path.read_bytes()
    _, _, _, summary_crc = struct.unpack("<QQQI", data[-8 - 28 : -8])
    assert summary_crc != 0
    with open(path, "rb") as fh:
        summary = make_reader(fh, validate_crcs=True).get_summary()
        first = summary.chunk_indexes[0].chunk_start_offset
    # Chunk header: opcode, length, start, end, uncompressed size, then its CRC
    assert struct.unpack("<I", data[first + 9 + 24 : first + 9 + 28])[0] != 0
    footer_summary_start = struct.unpack("<Q", data[-8 - 20 : -8 - 12])[0]
    op, length, crc = struct.unpack("<BQI", data[footer_summary_start - 13 : footer_summary_start])
    assert (op, length) == (0x0F, 4) and crc != 0


def test_metadata_and_summary_mutations_are_corrupted_naming_the_file(tmp_path):
    path = _episode(tmp_path / "ep.mcap")
    good = path.read_bytes()
    meta_at = good.index(b"profile")
    _mutated(path, meta_at)
    with pytest.raises(BadInput, match="corrupted: CRC mismatch in the MCAP data section") as exc:
        open_log(path)
    assert exc.value.path == str(path)
    path.write_bytes(good)
    _mutated(path, len(good) - 8 - 40)  # the last summary record
    with pytest.raises(BadInput, match="corrupted: CRC mismatch in the MCAP summary section"):
        open_log(path)


def _foreign(path, compression=CompressionType.NONE):
    """An MCAP file with chunk CRCs only (no data section CRC), as most writers make them."""
    with open(path, "wb") as fh:
        w = Writer(fh, compression=compression)
        w.start(profile="", library="test")
        schema = w.register_schema("Cmd", "jsonschema", b"{}")
        channel = w.register_channel("/shooter/cmd", "json", schema)
        for k in range(5):
            w.add_message(channel, k, b'{"v": 1, "phi": %d}' % (k % 2), k)
        w.finish()
    return path


def test_chunk_crc_mismatch_names_the_chunk_offset(tmp_path):
    path = _foreign(tmp_path / "foreign.mcap")
    with open(path, "rb") as fh:
        offset = make_reader(fh).get_summary().chunk_indexes[0].chunk_start_offset
    data = path.read_bytes()
    _mutated(path, data.index(b'"phi": 1') + 7, 0x01)  # 1 -> 0: still valid JSON
    log = open_log(path)  # the chunk is read only with its messages
    with pytest.raises(BadInput, match=f"corrupted: CRC mismatch in chunk at offset {offset}$"):
        _messages(path)
    del log


def test_corrupted_episode_exits_2_naming_it_and_skip_bad_counts_it(tmp_path, cli):
    good = _episode(tmp_path / "good.mcap")
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(good.read_bytes())
    _mutated(bad, good.read_bytes().index(b'"phi"'))
    out = tmp_path / "out.parquet"
    code, _, err = cli("extract", good, bad, "--source", "features", "--out", out)
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert str(bad) in err and "corrupted" in err and "Traceback" not in err
    assert not out.exists() and not list(tmp_path.glob(".out.parquet*"))
    code, stdout, err = cli(
        "extract", good, bad, "--source", "features", "--out", out, "--skip-bad", "--json"
    )
    assert code == 0, err
    import json

    summary = json.loads(stdout)
    assert summary["skipped"] == 1 and summary["logs"] == 1
    assert "corrupted" in summary["skipped_files"][0]["problem"]


def _collected(tmp_path_factory, name="ep"):
    from vslearn.cli import run

    folder = tmp_path_factory.mktemp(name)
    assert (
        run(["collect", "--episodes", "1", "--steps", "10", "--no-images", "--out", str(folder)])
        == 0
    )
    return next(folder.glob("*.mcap"))


def _table_values(table):
    """Columns as lists with NaN made comparable."""
    return {
        c: [("nan" if isinstance(v, float) and math.isnan(v) else v) for v in col.to_pylist()]
        for c, col in zip(table.column_names, table.columns, strict=True)
    }


@pytest.fixture(scope="module")
def collected(tmp_path_factory):
    from vslearn.stages.extract import ExtractConfig, extract

    src = _collected(tmp_path_factory)
    work = tmp_path_factory.mktemp("mutations")
    log = work / "m.mcap"
    log.write_bytes(src.read_bytes())
    extract(ExtractConfig(source="features"), [log], work / "ref.parquet", executor="local")
    return src.read_bytes(), work, _table_values(read_feature_table(work / "ref.parquet"))


@settings(max_examples=80, deadline=None)
@given(where=st.floats(0, 1, exclude_max=True), xor=st.integers(1, 255))
def test_a_mutated_collected_episode_is_rejected_or_gives_the_same_table(collected, where, xor):
    from vslearn.stages.extract import ExtractConfig, extract

    data, work, reference = collected
    log, out = work / "m.mcap", work / "out.parquet"
    log.write_bytes(data)
    _mutated(log, int(where * len(data)), xor)
    out.unlink(missing_ok=True)
    try:
        extract(ExtractConfig(source="features"), [log], out, executor="local")
    except BadInput as exc:
        assert exc.path == str(log)
        assert not out.exists()
        return
    assert _table_values(read_feature_table(out)) == reference


# --------------------------------------------------------------------------- Parquet
def _table(rows=40):
    rng = np.random.default_rng(0)
    cols = {}
    for f in FEATURE_SCHEMA:
        if f.name in ("log", "observer", "event"):
            cols[f.name] = ["run0", "shooter", ""][("log", "observer", "event").index(f.name)]
            cols[f.name] = [cols[f.name]] * rows
        elif str(f.type) == "bool":
            cols[f.name] = rng.random(rows) > 0.5
        elif str(f.type) == "int8":
            cols[f.name] = rng.integers(-1, 2, rows).astype(np.int8)
        elif str(f.type) == "int64":
            cols[f.name] = np.arange(rows)
        else:
            cols[f.name] = rng.normal(80, 20, rows)
    from vslearn.logs.tables import columns_to_table

    return columns_to_table(cols)


def _page(path, column="ball_cx"):
    """(start, end) of the column chunk's pages of ``column`` in the first row group."""
    meta = pq.ParquetFile(path).metadata.row_group(0)
    col = next(
        meta.column(i) for i in range(meta.num_columns) if meta.column(i).path_in_schema == column
    )
    start = col.dictionary_page_offset or col.data_page_offset
    return start, start + col.total_compressed_size


@pytest.mark.parametrize("how", ["write_table_atomic", "FeatureTableWriter"])
def test_vslearn_parquet_has_page_checksums(tmp_path, how):
    path = tmp_path / "t.parquet"
    if how == "write_table_atomic":
        write_table_atomic(_table(), path)
    else:
        with FeatureTableWriter(path) as w:
            w.write(_table())
    assert pq.read_table(path, page_checksum_verification=True).num_rows == 40
    start, end = _page(path)
    _mutated(path, end - 3)  # inside the compressed values, behind the page header
    with pytest.raises(OSError, match="CRC checksum"):
        pq.read_table(path, page_checksum_verification=True)
    with pytest.raises(BadInput, match=re.escape(CORRUPTED_PAGE)) as exc:
        read_feature_table(path)
    assert exc.value.path == str(path)


def test_identify_exits_2_on_a_corrupted_feature_table(tmp_path, cli):
    path = tmp_path / "features.parquet"
    write_table_atomic(_table(), path)
    _mutated(path, _page(path)[1] - 3)
    code, _, err = cli("identify", path, "--out", tmp_path / "models")
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert f"{path}: {CORRUPTED_PAGE}" in err
    assert not (tmp_path / "models").exists() or not any((tmp_path / "models").iterdir())


@pytest.fixture(scope="module")
def parquet_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("parquet") / "t.parquet"
    write_table_atomic(_table(), path)
    return path.read_bytes(), _page(path), _table_values(read_feature_table(path))


@settings(max_examples=80, deadline=None)
@given(where=st.floats(0, 1, exclude_max=True), xor=st.integers(1, 255))
def test_a_mutated_data_page_is_rejected_or_gives_the_same_table(
    parquet_file, tmp_path_factory, where, xor
):
    data, (start, end), reference = parquet_file
    path = tmp_path_factory.getbasetemp() / "mutated.parquet"
    path.write_bytes(data)
    _mutated(path, start + int(where * (end - start)), xor)
    try:
        table = read_feature_table(path)
    except BadInput as exc:
        assert exc.path == str(path)
        return
    assert _table_values(table) == reference


def test_a_tables_footer_is_signed_and_a_changed_one_refused(tmp_path):
    """Page checksums cover the values, not the footer: a renamed column or a changed
    metadata value of a table vslearn wrote is refused by the schema digest."""
    from tests.helpers.rl import write_feature_table
    from vslearn.logs.tables import SCHEMA_DIGEST

    path = write_feature_table(tmp_path / "f.parquet", "passer", episodes=2, steps=5)
    table = read_feature_table(path)
    assert SCHEMA_DIGEST in table.schema.metadata
    meta = dict(table.schema.metadata)
    meta[b"vslearn.note"] = b"added after signing"
    pq.write_table(table.replace_schema_metadata(meta), tmp_path / "meta.parquet")
    renamed = table.rename_columns(["reward_" if n == "reward" else n for n in table.column_names])
    renamed = renamed.replace_schema_metadata(table.schema.metadata)
    pq.write_table(renamed, tmp_path / "renamed.parquet")
    for name in ("meta.parquet", "renamed.parquet"):
        with pytest.raises(BadInput, match="do not match their digest") as exc:
            read_feature_table(tmp_path / name)
        assert exc.value.path == str(tmp_path / name)
    # a table of another writer (no digest) is read as it is
    unsigned = {k: v for k, v in meta.items() if k not in (SCHEMA_DIGEST, b"vslearn.note")}
    pq.write_table(table.replace_schema_metadata(unsigned), tmp_path / "other.parquet")
    assert read_feature_table(tmp_path / "other.parquet").num_rows == table.num_rows
