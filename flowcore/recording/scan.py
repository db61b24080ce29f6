"""Recovery's walk: a file cut short or damaged, read record by record, its summary rebuilt from what is whole."""

from __future__ import annotations

import struct
from pathlib import Path

from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    ChunkIndex,
    Header,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
)
from mcap.summary import Summary

from flowcore.recording.format import (
    _DAMAGE,
    _PRIVATE_OPCODES,
    _SUMMARY_ONLY,
    MAGIC,
    _chunk_records,
    _damaged,
    _opcode_name,
    _salvaged_chunk,
    _stream,
)
from flowcore.recording.summary import _Recording


class _Scan:
    """Walk a file's data section record by record up to its end or a cut, rebuilding its summary. A damaged
    record (its CRC, a length, a field) is skipped: the walk reads on at the next whole chunk, found by its opcode,
    length and CRC, so the chunks after a damaged one are kept. Where none follows, or the header is damaged, the
    walk stops there. The summary's offsets are those of the records kept, as :meth:`_Recording.open` splices
    them; ``footer`` (the file's own summary, when it has one) lends the channels whose records were skipped."""

    def __init__(self, path: Path, file, size: int, complete: bool, footer: Summary | None = None):
        self.path, self.file, self.size, self.complete = path, file, size, complete
        self.footer = footer
        self.summary = Summary()
        self.times: dict[int, list[int]] = {}
        self.metadata: list[Metadata] = []
        self.chunk_count = 0
        self.reason = ""
        self.kept: list[tuple[int, int]] = []
        self.damaged: list[tuple[int, int, str]] = []  # start, end and what was wrong, of each part skipped
        self.salvaged = b""  # a chunk record of what is whole of a chunk cut at the end, kept in its place
        self.data_end = self._walk()

    @property
    def removed(self) -> int:
        return sum(end - start for start, end, _ in self.damaged)

    def _walk(self) -> int:
        position = len(MAGIC)
        while True:
            self.file.seek(position)
            head = self.file.read(9)
            if len(head) < 9:
                self.reason = f"the file ends at byte {self.size}" + (" inside a record header" if head else "")
                return position
            opcode, length = struct.unpack("<BQ", head)
            if opcode in (Opcode.DATA_END, Opcode.FOOTER):
                if not self.damaged:
                    self.reason = f"the data section is whole; the summary or footer after byte {position} is cut"
                return position
            cut = position + 9 + length > self.size
            if cut:
                problem = (
                    f"{_opcode_name(opcode)} record at byte {position} is cut: "
                    f"{self.size - position - 9} of its {length} bytes are in the file"
                )
            else:
                try:
                    self._take(opcode, self.file.read(length), position - self.removed)
                except _DAMAGE as error:
                    problem = _damaged(opcode, position, error)
                else:
                    self.kept.append((position, position + 9 + length))
                    position += 9 + length
                    continue
            self.complete = False  # a footer after a cut or a damaged record does not make the file whole
            resumed = None if position == len(MAGIC) else self._next_chunk(position + 1)
            if resumed is None:  # the file's last record: a chunk cut there keeps what is whole of it
                salvaged = self._salvage(position) if cut and opcode == Opcode.CHUNK else 0
                self.reason = f"{problem}; its first {salvaged} messages, whole, kept" if salvaged else problem
                return position
            self.damaged.append((position, resumed, problem))
            position = resumed

    def _salvage(self, position: int) -> int:
        """Keep what is whole of the chunk cut at ``position`` (:func:`_salvaged_chunk`), in its place; how many
        messages that is (0: none is whole)."""
        self.file.seek(position + 9)
        salvaged = _salvaged_chunk(self.file.read())
        if salvaged is None:
            return 0
        try:  # its records noted as a whole chunk's are (a message whose channel no record gives is damage)
            self._take(Opcode.CHUNK, salvaged[0][9:], position - self.removed)
        except _DAMAGE:
            return 0
        self.salvaged, count = salvaged
        return count

    def _next_chunk(self, start: int) -> int | None:
        """Where the next whole chunk from byte ``start`` begins (its opcode, a length within the file, its records
        as long as it says and matching its CRC), or None."""
        import mmap

        with mmap.mmap(self.file.fileno(), 0, access=mmap.ACCESS_READ) as data:
            at = data.find(bytes([Opcode.CHUNK]), start)
            while at != -1 and at + 9 <= self.size:
                length = struct.unpack_from("<Q", data, at + 1)[0]
                if at + 9 + length <= self.size:
                    try:
                        _chunk_records(data[at + 9 : at + 9 + length])
                        return at
                    except _DAMAGE:
                        pass
                at = data.find(bytes([Opcode.CHUNK]), at + 1)
        return None

    def _take(self, opcode: int, body: bytes, position: int) -> None:
        """Note one top-level record at ``position`` (in what is kept); chunks are opened for their schemas,
        channels and message times, and a chunk that fails leaves nothing noted."""
        if opcode == Opcode.CHUNK:
            self._take_chunk(body, position)
        elif opcode == Opcode.MESSAGE:
            self._take_message(body)
        elif opcode == Opcode.HEADER:  # read, so that what recover keeps opens in a reader, which reads it first
            if position != len(MAGIC):
                raise McapError(f"a header record at byte {position}; the only one follows the magic bytes")
            Header.read(_stream(body))
        elif opcode == Opcode.SCHEMA:
            schema = Schema.read(_stream(body))
            self.summary.schemas[schema.id] = schema
        elif opcode == Opcode.CHANNEL:
            channel = Channel.read(_stream(body))
            self.summary.channels[channel.id] = channel
        elif opcode == Opcode.ATTACHMENT:
            self._take_attachment(body, position)
        elif opcode == Opcode.METADATA:
            metadata = Metadata.read(_stream(body))
            self.metadata.append(metadata)
            self.summary.metadata_indexes.append(MetadataIndex(position, 9 + len(body), metadata.name))
        elif opcode == Opcode.MESSAGE_INDEX:  # read, as a reader that streams the file reads it
            MessageIndex.read(_stream(body))
        elif opcode in _SUMMARY_ONLY or (opcode < _PRIVATE_OPCODES and _opcode_name(opcode).startswith("unknown")):
            raise McapError(f"a {_opcode_name(opcode)} record in the data section, where none belongs")

    def _take_chunk(self, body: bytes, position: int) -> None:
        """Note a chunk at ``position`` and the records in it; one of them damaged leaves nothing of it noted."""
        chunk, data = _chunk_records(body)
        before = (
            dict(self.summary.schemas),
            dict(self.summary.channels),
            {channel: list(times) for channel, times in self.times.items()},
        )
        offset = 0
        try:
            while offset < len(data):
                inner, inner_length = struct.unpack_from("<BQ", data, offset)
                self._take(inner, data[offset + 9 : offset + 9 + inner_length], -1)
                offset += 9 + inner_length
        except _DAMAGE:
            self.summary.schemas, self.summary.channels, self.times = before
            raise
        self.chunk_count += 1
        self.summary.chunk_indexes.append(
            ChunkIndex(
                message_start_time=chunk.message_start_time,
                message_end_time=chunk.message_end_time,
                chunk_start_offset=position,
                chunk_length=9 + len(body),
                message_index_offsets={},
                message_index_length=0,
                compression=chunk.compression,
                compressed_size=len(chunk.data),
                uncompressed_size=chunk.uncompressed_size,
            )
        )

    def _take_message(self, body: bytes) -> None:
        """Count a message in its channel's times (first, last, count); its channel lent where none was read."""
        channel_id, _, log_time = struct.unpack_from("<HIQ", body)
        if channel_id not in self.summary.channels:
            self._lend_channel(channel_id)
        times = self.times.get(channel_id)
        if times is None:
            self.times[channel_id] = [log_time, log_time, 1]
        else:
            times[0], times[1], times[2] = min(times[0], log_time), max(times[1], log_time), times[2] + 1

    def _take_attachment(self, body: bytes, position: int) -> None:
        """Index an attachment at ``position`` (its record read whole: a damaged one raises)."""
        attachment = Attachment.read(_stream(body))
        self.summary.attachment_indexes.append(
            AttachmentIndex(
                position,
                9 + len(body),
                attachment.log_time,
                attachment.create_time,
                len(attachment.data),
                attachment.name,
                attachment.media_type,
            )
        )

    def _lend_channel(self, channel_id: int) -> None:
        """The channel (and its schema) of a message whose channel record was in a skipped part, from the file's
        own summary; McapError where that has none."""
        channel = self.footer.channels.get(channel_id) if self.footer else None
        schema = self.footer.schemas.get(channel.schema_id) if channel and channel.schema_id else None
        if channel is None or (channel.schema_id and schema is None):
            raise McapError(f"a message of channel {channel_id}, whose channel record is not in the file")
        self.summary.channels[channel_id] = channel
        if schema is not None:
            self.summary.schemas.setdefault(schema.id, schema)

    def result(self) -> _Recording:
        counts = {channel_id: times[2] for channel_id, times in self.times.items()}
        self.summary.statistics = Statistics(
            attachment_count=len(self.summary.attachment_indexes),
            channel_count=len(self.summary.channels),
            channel_message_counts=counts,
            chunk_count=self.chunk_count,
            message_count=sum(counts.values()),
            message_end_time=max((times[1] for times in self.times.values()), default=0),
            message_start_time=min((times[0] for times in self.times.values()), default=0),
            metadata_count=len(self.metadata),
            schema_count=len(self.summary.schemas),
        )
        reason = self.reason
        if self.damaged:
            first, skipped = self.damaged[0], self.removed
            reason = (
                f"{first[2]}; {len(self.damaged)} damaged part{'s' * (len(self.damaged) != 1)} skipped "
                f"({skipped} bytes), the whole chunks after {'them' if len(self.damaged) > 1 else 'it'} kept"
                + (f"; {reason}" if reason else "")
            )
        stopped = self.damaged[0][0] if self.damaged else self.data_end
        return _Recording(
            self.path,
            self.size,
            self.summary,
            self.complete,
            self.size if self.complete else stopped,
            "" if self.complete else reason,
            self.times,
            self.metadata,
            self.kept,
            self.removed,
            self.salvaged,
        )
