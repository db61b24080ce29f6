"""``flow view``: a recording converted into the same Rerun views as the live sink, through the same mapping.

The JSON channels (flowcore's own recordings) of a complete file are read by Rerun's MCAP reader (Rust) as raw
message bytes, many times faster than the pure-Python mcap reader behind :func:`flowcore.recording.read`
(docs/performance.md, "Rerun"). ROS 2 (CDR) channels, which need converting, and every channel
of a file cut short (Rerun's recovery loses the channels declared inside chunks) go through
:func:`flowcore.recording.read`. The
samples are then sent in batches of ``batch`` samples with ``send_columns``, so a recording of a million samples
converts in seconds. Channels that cannot be read (their reason is in ``ViewReport.skipped``) are left out, not
fatal: a bag with camera images still shows its joint states.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import pyarrow as pa
from rerun.chunk import McapReader

from flowcore import recording
from flowcore.recording import ChannelInfo, RecordingError
from flowcore.viewer.blueprint import blueprint, check, check_trails, view_notes
from flowcore.viewer.config import RerunConfig
from flowcore.viewer.mapping import Mapper, Problem
from flowcore.viewer.sink import RerunError, close_stream, open_stream

Progress = Callable[[int, int], None]
"""Called with (samples done, samples in all) after each block of samples."""


@dataclass
class ViewReport:
    """What :func:`view` did: where the views went, how many samples, which keys were left out and why."""

    mcap: Path
    rrd: Path | None
    url: str | None
    samples: int
    seconds: float
    keys: list[str]
    cut: str = ""
    skipped: dict[str, str] = field(default_factory=dict)
    problems: dict[str, Problem] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def __str__(self) -> str:
        where = self.rrd or self.url or "the viewer"
        rate = self.samples / self.seconds if self.seconds > 0 else 0.0
        lines = [
            f"{self.mcap}: {self.samples} sample{'s' * (self.samples != 1)} on {len(self.keys)} "
            f"key{'s' * (len(self.keys) != 1)} -> {where} "
            f"in {self.seconds:.2f} s ({rate / 1e3:.0f} k samples/s)"
        ]
        if self.cut:
            lines.append(f"  the recording is cut short ({self.cut}); its intact part is shown")
        lines += [f"  skipped {key}: {reason}" for key, reason in self.skipped.items()]
        lines += [f"  {problem}" for problem in self.problems.values()] + [f"  {note}" for note in self.notes]
        return "\n".join(lines)


def view(
    mcap_path, config: RerunConfig | None = None, *, progress: Progress | None = None, batch: int = 100_000
) -> ViewReport:
    """Convert the recording ``mcap_path`` into Rerun views sent where ``config`` says (default: save an .rrd
    beside the recording); ``progress`` is told how far it got. Raises RecordingError for a file that is not a
    readable recording, BlueprintError or RobotError for a configuration that does not fit it, RerunError for an
    .rrd it must not write (the recording itself, a file other than an .rrd: :mod:`flowcore.files`) or could not
    write whole (a full disk). The .rrd is written beside its target and renamed once complete; cut short (a
    failure, Ctrl-C), it is removed, and the target stays as it was."""
    started = time.perf_counter()
    mcap_path = Path(mcap_path)
    config = config or RerunConfig()
    if config.mode == "save" and config.path is None:
        config = config.with_destination("save", str(mcap_path.with_suffix(".rrd")))
    channels = recording.channels(mcap_path)
    shown = [channel for channel in channels if channel.type_name and config.shows(channel.key)]
    keys = sorted(channel.key for channel in shown)
    check(config.blueprint, keys)
    check_trails(config.trails, config.blueprint, {channel.key: channel.type_name for channel in shown})
    mapper = Mapper(config)
    read_report = recording.ReadReport()
    blocks = _blocks(mcap_path, shown, read_report)  # a damaged file is refused here, before any .rrd is written
    total, done = sum(channel.count for channel in shown), 0
    complete = False
    stream, url, output = open_stream(config, mcap_path.stem, {str(mcap_path): "the recording it converts"})
    try:
        for channel, times, payloads in blocks:
            mapper.add_many(channel.key, channel.type_name, payloads, times)
            done += len(payloads)
            if mapper.pending >= batch:
                mapper.send(stream)
            if progress is not None:
                progress(done, total)
        mapper.send(stream)
        stream.send_blueprint(blueprint(config.blueprint, mapper.layout(), keys, mapper.extent))
        complete = True
    finally:
        try:
            close_stream(stream, output, complete, keep_partial=False)  # cut short: the recording holds it all
        except RuntimeError as error:  # a full disk, a viewer gone: one line
            raise RerunError(str(error)) from None
    skipped = {channel.key: channel.problem for channel in channels if channel.problem}
    rrd = Path(config.path) if config.mode == "save" else None
    cut = "" if read_report.complete else f"at byte {read_report.stopped_at}: {read_report.reason}"
    seconds = time.perf_counter() - started
    return ViewReport(
        mcap_path,
        rrd,
        url,
        done,
        seconds,
        keys,
        cut,
        skipped,
        mapper.problems,
        view_notes(config.blueprint, mapper, keys),
    )


def _blocks(path: Path, channels: list[ChannelInfo], report: recording.ReadReport):
    """(channel, event times, payloads) blocks of ``channels``: the JSON ones of a complete file by Rerun's
    reader, the others by flowcore's; ``report`` tells whether the file is complete. The file is checked at the
    call, the blocks read as they are taken."""
    if not channels:  # nothing to show; whether the file is whole is still said
        recording.read(path, report=report)
        return iter(())
    everything = recording.read(path, keys=[channel.key for channel in channels], report=report)
    fast = [channel for channel in channels if channel.message_encoding == "json"] if report.complete else []
    if fast and (damaged := recording.damage(path)):  # Rerun's reader trusts the summary, and aborts on damage
        raise RecordingError(f"{path}: {damaged}; {recording.DAMAGED_FIX}")
    return _read_blocks(path, channels, fast, everything)


def _read_blocks(path: Path, channels: list[ChannelInfo], fast: list[ChannelInfo], everything):
    """The blocks of :func:`_blocks`: those of ``fast`` by Rerun's reader, the others from ``everything`` (the read
    of all ``channels``), or from a read of their own once Rerun's has been through the file."""
    if fast:
        yield from _json_blocks(path, fast)
    rest = [channel for channel in channels if channel not in fast]
    if rest:
        messages = recording.read(path, keys=[channel.key for channel in rest]) if fast else everything
        yield from _message_blocks(messages, {channel.key: channel for channel in rest})


def _message_blocks(messages, channels: dict[str, ChannelInfo], size: int = 10_000):
    """:func:`flowcore.recording.read`'s messages gathered into blocks per channel of about ``size`` messages."""
    block: dict[str, tuple[list[int], list[bytes]]] = {}
    for count, message in enumerate(messages, 1):
        times, payloads = block.setdefault(message.key, ([], []))
        times.append(message.time_ns)
        payloads.append(message.payload)
        if count % size == 0:
            yield from ((channels[key], *rows) for key, rows in block.items())
            block = {}
    yield from ((channels[key], *rows) for key, rows in block.items())


def _json_blocks(path: Path, channels: list[ChannelInfo]):
    """Raw JSON payloads per Rerun chunk. The reader names each chunk by entity path; the static schema chunk
    of that entity gives its MCAP topic (a block that comes before it waits for it)."""
    by_topic = {channel.topic: channel for channel in channels}
    topics: dict[str, str] = {}
    waiting: dict[str, list] = {}
    try:
        reader = McapReader(
            path, decoders=["raw", "schema"], include_topic_regex=[f"^{re.escape(topic)}$" for topic in by_topic]
        )
        for chunk in reader.stream():
            rows = chunk.to_record_batch()
            if chunk.is_static:
                topic = topics[chunk.entity_path] = rows.column("McapChannel:topic")[0][0].as_py()
                yield from ((by_topic[topic], *block) for block in waiting.pop(chunk.entity_path, []))
            elif chunk.entity_path in topics:
                yield by_topic[topics[chunk.entity_path]], *_messages(rows)
            else:
                waiting.setdefault(chunk.entity_path, []).append(_messages(rows))
    except (RuntimeError, ValueError) as error:  # damage that the chunks' CRCs do not cover (a record's length)
        raise RecordingError(f"{path}: Rerun's MCAP reader: {error}; {recording.DAMAGED_FIX}") from None
    if waiting:
        raise RecordingError(f"{path}: Rerun's MCAP reader gave no channel for {', '.join(waiting)}")


def _messages(rows: pa.RecordBatch) -> tuple[list[int], list[bytes]]:
    """Log times and message bytes of one chunk of Rerun's raw MCAP decoder."""
    times = rows.column("message_log_time").cast(pa.int64()).to_numpy().tolist()
    data = rows.column("McapMessage:data").flatten()  # one blob per message
    offsets = data.offsets.to_numpy().tolist()
    blob = np.asarray(data.values).tobytes()
    return times, [blob[start:end] for start, end in zip(offsets[:-1], offsets[1:])]
