"""What is known of a file before its messages are read (its summary, read or rebuilt), how a read went, and
the file seen as a complete MCAP stream: its whole records spliced to a rebuilt summary."""

from __future__ import annotations

import bisect
import io
from dataclasses import dataclass, field
from pathlib import Path

from mcap.data_stream import RecordBuilder
from mcap.records import DataEnd, Footer, Header, Metadata
from mcap.summary import Summary

from flowcore.recording.format import MAGIC


@dataclass
class ReadReport:
    """How a read went: ``complete`` is False for a file cut short, then ``stopped_at`` is the byte offset of
    the cut and ``reason`` says what was found there; ``recovered`` counts the messages read."""

    complete: bool = True
    recovered: int = 0
    stopped_at: int | None = None
    reason: str = ""


@dataclass
class _Recording:
    """What is known about a file before reading its messages: its summary, read from the file or rebuilt."""

    path: Path
    size: int
    summary: Summary
    complete: bool
    intact: int  # bytes from the start that hold whole records
    reason: str = ""
    times: dict[int, list[int]] | None = None  # channel id -> [first log time, last log time, count], when scanned
    metadata: list[Metadata] = field(default_factory=list)
    kept: list[tuple[int, int]] | None = None  # when scanned: the byte ranges of the whole records it keeps
    skipped: int = 0  # when scanned: bytes of damaged records it skipped, reading on at the next whole chunk
    salvaged: bytes = b""  # when scanned: a chunk record of what is whole of a chunk cut at the end, after the kept

    @property
    def stopped_at(self) -> int | None:
        return None if self.complete else self.intact

    def open(self, rebuilt: bool = False):
        """The file as a complete MCAP stream: as it is, or its whole records (the file's magic, then every record
        the scan kept, then what is whole of a chunk cut at the end) followed by a rebuilt summary. ``rebuilt`` (for a scanned file) rebuilds a complete file's
        summary too: the scan reads the data section, not the file's own summary, which may be damaged."""
        file = open(self.path, "rb")
        if self.complete and not rebuilt:
            return file
        parts = [(0, len(MAGIC))] + (self.kept if self.kept is not None else [(len(MAGIC), self.intact)])
        end = sum(stop - start for start, stop in parts)
        summary = _summary_section(self.summary, end + len(self.salvaged), end > len(MAGIC))
        return io.BufferedReader(_Spliced(file, parts, self.salvaged + summary))


def _summary_section(summary: Summary, data_end: int, has_header: bool) -> bytes:
    """DataEnd, the summary records, the footer and the closing magic that follow ``data_end`` bytes of data."""
    builder = RecordBuilder()
    if not has_header:
        Header(profile="", library="flowcore recover").write(builder)
    DataEnd(data_section_crc=0).write(builder)
    summary_start = data_end + builder.count
    for record in (
        *summary.schemas.values(),
        *summary.channels.values(),
        summary.statistics,
        *summary.chunk_indexes,
        *summary.attachment_indexes,
        *summary.metadata_indexes,
    ):
        record.write(builder)
    Footer(summary_start=summary_start, summary_offset_start=0, summary_crc=0).write(builder)
    builder.write(MAGIC)
    return builder.end()


class _Spliced(io.RawIOBase):
    """The byte ranges ``parts`` of a file, one after the other, followed by ``tail``, as one seekable read-only
    file."""

    def __init__(self, file, parts: list[tuple[int, int]], tail: bytes):
        self._file, self._tail, self._position = file, tail, 0
        self._parts, here = [], 0  # (where in the spliced file, where in the file, length)
        for start, stop in parts:
            if self._parts and self._parts[-1][1] + self._parts[-1][2] == start:  # contiguous: one part
                self._parts[-1] = (self._parts[-1][0], self._parts[-1][1], self._parts[-1][2] + stop - start)
            else:
                self._parts.append((here, start, stop - start))
            here += stop - start
        self._intact = here

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def tell(self) -> int:
        return self._position

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        base = {io.SEEK_SET: 0, io.SEEK_CUR: self._position, io.SEEK_END: self._intact + len(self._tail)}[whence]
        self._position = base + offset
        return self._position

    def readinto(self, buffer) -> int:
        view = memoryview(buffer).cast("B")
        if self._position < self._intact:
            index = bisect.bisect_right(self._parts, self._position, key=lambda part: part[0]) - 1
            here, start, length = self._parts[index]
            self._file.seek(start + self._position - here)
            count = self._file.readinto(view[: here + length - self._position])
        else:
            data = self._tail[self._position - self._intact : self._position - self._intact + len(view)]
            count = len(data)
            view[:count] = data
        self._position += count
        return count

    def close(self) -> None:
        self._file.close()
        super().close()
