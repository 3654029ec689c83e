"""CRC checks of MCAP files beyond what the mcap reader does itself.

The mcap library's seeking reader checks each chunk's CRC when it reads the chunk
(``make_reader(fh, validate_crcs=True)``) but neither the data section CRC (the DataEnd
record: it covers the header, metadata, chunk headers and message indexes) nor the summary
CRC (the footer: it covers channels, schemas, chunk indexes and statistics).
:func:`verify_mcap_sections` checks both; a CRC of 0 means "not computed" and is skipped.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path
from typing import BinaryIO

from vslearn.errors import BadInput

MAGIC = b"\x89MCAP0\r\n"
_OP_FOOTER = 0x02
_OP_DATA_END = 0x0F
_FOOTER_RECORD = 1 + 8 + 8 + 8 + 4
_BLOCK = 1 << 20


def _crc_of_range(fh: BinaryIO, start: int, end: int) -> int:
    fh.seek(start)
    crc = 0
    left = end - start
    while left > 0:
        block = fh.read(min(_BLOCK, left))
        if not block:
            break
        crc = zlib.crc32(block, crc)
        left -= len(block)
    return crc


def _find_data_end(fh: BinaryIO, path: Path, end: int) -> tuple[int, int] | None:
    """(offset, data_section_crc) of the DataEnd record, walking the data section's records."""
    pos = len(MAGIC)
    while pos + 9 <= end:
        fh.seek(pos)
        opcode, length = struct.unpack("<BQ", fh.read(9))
        if opcode == _OP_DATA_END:
            if length < 4:
                raise BadInput(path, f"corrupted: malformed DataEnd record at offset {pos}")
            return pos, struct.unpack("<I", fh.read(4))[0]
        if pos + 9 + length > end:
            raise BadInput(
                path, f"corrupted: MCAP record at offset {pos} extends past the data section"
            )
        pos += 9 + length
    if pos != end:
        raise BadInput(path, f"corrupted: MCAP data section ends mid-record at offset {pos}")
    return None


def verify_mcap_sections(path: str | Path) -> None:
    """Raise BadInput if the data section or summary CRC of an MCAP file does not match.

    Files without a footer are left to the reader (it reports them as truncated).
    """
    path = Path(path)
    size = path.stat().st_size
    if size < 2 * len(MAGIC) + _FOOTER_RECORD:
        return
    with open(path, "rb") as fh:
        footer_at = size - len(MAGIC) - _FOOTER_RECORD
        fh.seek(footer_at)
        opcode, length, summary_start, _summary_offset_start, summary_crc = struct.unpack(
            "<BQQQI", fh.read(_FOOTER_RECORD)
        )
        if opcode != _OP_FOOTER or length != _FOOTER_RECORD - 9:
            return
        if summary_start > footer_at:
            raise BadInput(path, "corrupted: the footer points past the end of the file")
        if summary_start and summary_crc:
            # the summary CRC covers the summary section and the footer up to summary_crc
            actual = _crc_of_range(fh, summary_start, size - len(MAGIC) - 4)
            if actual != summary_crc:
                raise BadInput(path, "corrupted: CRC mismatch in the MCAP summary section")
        data_end = _find_data_end(fh, path, summary_start or footer_at)
        if data_end is None:
            return
        offset, data_crc = data_end
        if data_crc and _crc_of_range(fh, 0, offset) != data_crc:
            raise BadInput(path, "corrupted: CRC mismatch in the MCAP data section")
