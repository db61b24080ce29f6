"""Damage and recovery: where a complete file's chunks fail their CRC, and a cut or damaged file written out
whole (its intact records, then a rebuilt summary)."""

from __future__ import annotations

import shutil

from mcap.opcode import Opcode

from flowcore import files
from flowcore.errors import RecordingError
from flowcore.recording.format import _DAMAGE, _chunk_records, _damaged
from flowcore.recording.index import _index
from flowcore.recording.summary import ReadReport


def damage(path) -> str | None:
    """Where a complete file's chunks fail their CRC (a record damaged on disk, under an intact footer), or None.
    Decompresses every chunk once, without parsing its records; a reader that trusts the summary (Rerun's) must
    not be given a damaged file."""
    recording = _index(path)
    if not recording.complete:
        return None  # a cut file is read up to its cut, which the scan has found
    with open(recording.path, "rb") as file:
        for index in recording.summary.chunk_indexes:
            try:  # the summary's offset and length may be damaged too
                file.seek(index.chunk_start_offset + 9)
                _chunk_records(file.read(index.chunk_length - 9))
            except _DAMAGE as error:
                return _damaged(Opcode.CHUNK, index.chunk_start_offset, error)
    return None


def recover(src, dst) -> ReadReport:
    """Write ``src`` (typically cut short) to ``dst`` as a complete file: its intact records as they are,
    then a rebuilt summary and index (a complete file's too: its own may be damaged). Returns what was saved.
    ``dst`` is checked and written as :mod:`flowcore.files` says: never ``src`` itself, never a file other than a
    recording, through a temporary file renamed at the end. A ``src`` that a running command records into is
    refused: what it recovered would be told to be removed, under the recorder that writes it."""
    try:
        target = files.check(dst, files.RECOVERED, {src: "the recording it recovers"})
    except files.WriteRefused as error:
        raise RecordingError(str(error)) from None
    if files.being_written(src):
        raise RecordingError(
            f"{src}: a command that runs is recording into it now (it holds its lock): stop that command (Ctrl-C) "
            f"and it completes its recording itself; nothing to recover"
        )
    recording = _index(src, scan=True)  # a file that ends with its footer may still hold a damaged record
    try:
        with recording.open(rebuilt=True) as stream, files.Output(target, files.RECOVERED) as out:
            shutil.copyfileobj(stream, out.file)
    except files.WriteRefused as error:  # a file not flowcore's came to dst meanwhile: both kept
        raise RecordingError(str(error)) from None
    saved = recording.summary.statistics.message_count
    return ReadReport(recording.complete, saved, recording.stopped_at, recording.reason)
