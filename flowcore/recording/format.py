"""What every part of a recording's reading needs: the MCAP magic, what a damaged record raises, how a record's
body is read field by field."""

from __future__ import annotations

import io
import struct
import zlib

import zstandard
from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Schema
from mcap.stream_reader import get_chunk_data_stream

MAGIC = b"\x89MCAP0\r\n"
_FOOTER_BYTES = 9 + 20  # opcode, length, summary_start, summary_offset_start, summary_crc
_DAMAGE = (McapError, struct.error, ValueError, RuntimeError, zstandard.ZstdError, OverflowError, MemoryError, OSError)
"""What a broken record raises: besides the readers' own errors, a damaged length or offset makes the mcap
reader ask for more bytes than an index can hold (OverflowError) or memory can (MemoryError), or seek before
the start of the file (OSError: EINVAL)."""


_SUMMARY_ONLY = {
    Opcode.CHUNK_INDEX,
    Opcode.ATTACHMENT_INDEX,
    Opcode.METADATA_INDEX,
    Opcode.STATISTICS,
    Opcode.SUMMARY_OFFSET,
}  # records of the summary section: in the data section, a damaged opcode
_PRIVATE_OPCODES = 0x80  # from here on, opcodes are anyone's own records, which readers skip; below, the spec's

DAMAGED_FIX = "`flow inspect` says where, `flow recover` saves every whole chunk, before it and after it"
"""What to do with a recording that holds a damaged record."""


class _Unreadable(Exception):
    """Why a channel cannot be read, without the file and channel (the caller adds them)."""


def _chunk_records(body: bytes) -> tuple[Chunk, bytes]:
    """A chunk record's body: the chunk, and its records decompressed, their CRC checked."""
    chunk = Chunk.read(_stream(body))
    stream, length = get_chunk_data_stream(chunk, validate_crc=True)
    data = stream.read(length)
    if len(data) != chunk.uncompressed_size:  # the CRC covers the records, not the size (Rerun's reader loops on it)
        raise McapError(f"its records are {len(data)} bytes, not the {chunk.uncompressed_size} it announces")
    return chunk, data


_MESSAGE_HEAD = 2 + 4 + 8 + 8  # a message record's channel id, sequence, log time and publish time
_SALVAGE_STEP = 1 << 16  # how much of a cut chunk's compressed records is fed to the decompressor at a time


def _salvaged_chunk(body: bytes) -> tuple[bytes, int] | None:
    """The records of a chunk cut short (``body``, what of its record the file holds) that are whole before the cut,
    as a chunk record of their own (uncompressed, its CRC theirs), and how many of them there are; None where none
    is whole. A compressed chunk's records are decompressed up to the cut: what a cut stream gives is the start of
    what the whole one would; a record that does not parse (damage at the cut) ends them."""
    import lz4.frame

    try:
        fields = _Body(body)
        header = ReadDataStream(fields)
        header.read(8 + 8 + 8 + 4)  # the times, size and CRC of the whole chunk, which its start cannot match
        compression = header.read_prefixed_string()
        header.read8()  # the length of its records, which the cut leaves short
        cut = body[fields.tell() :]
        decompressor = {
            "zstd": lambda: zstandard.ZstdDecompressor().decompressobj(),
            "lz4": lz4.frame.LZ4FrameDecompressor,
            "": lambda: None,
        }[compression]()
    except (*_DAMAGE, KeyError):
        return None
    pieces = []
    for start in range(0, len(cut), _SALVAGE_STEP) if decompressor is not None else ():
        try:
            pieces.append(decompressor.decompress(cut[start : start + _SALVAGE_STEP]))
        except _DAMAGE:
            break
    data = cut if decompressor is None else b"".join(pieces)
    offset, times, count = 0, [], 0
    while offset + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, offset)
        if offset + 9 + length > len(data) or opcode not in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE):
            break
        record = data[offset + 9 : offset + 9 + length]
        if opcode == Opcode.MESSAGE:
            if length < _MESSAGE_HEAD:
                break
            times.append(struct.unpack_from("<Q", record, 2 + 4)[0])
            count += 1
        else:
            try:
                (Schema if opcode == Opcode.SCHEMA else Channel).read(_stream(record))
            except _DAMAGE:
                break
        offset += 9 + length
    if not count:
        return None
    records = data[:offset]
    builder = RecordBuilder()
    Chunk(
        compression="",
        data=records,
        message_end_time=max(times),
        message_start_time=min(times),
        uncompressed_crc=zlib.crc32(records),
        uncompressed_size=len(records),
    ).write(builder)
    return builder.end(), count


def _damaged(opcode: int, position: int, error: Exception) -> str:
    return f"{_opcode_name(opcode)} record at byte {position} is damaged ({error})"


def _stream(body: bytes) -> ReadDataStream:
    return ReadDataStream(_Body(body))


class _Body(io.BytesIO):
    """A record's body, read field by field: a field that runs past its end (a damaged length) is damage. The mcap
    reader would take the short read, and a reader of the whole file would read on into the next record."""

    def read(self, size: int | None = -1) -> bytes:
        data = super().read(size)
        if size is not None and 0 <= size != len(data):
            raise McapError(f"a field of {size} bytes runs past the end of its record")
        return data


def _opcode_name(opcode: int) -> str:
    try:
        return Opcode(opcode).name
    except ValueError:
        return f"unknown (opcode {opcode:#x})"
