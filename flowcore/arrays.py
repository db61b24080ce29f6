"""A recording's keys as numpy arrays with their event times (:class:`Recording`, :class:`Samples`), and as pandas
DataFrames where pandas is installed: flowcore's own MCAP files and ROS 2 bags, cut ones included.

A complete recording's chunks that hold the key are read directly and the JSON of all its payloads parsed at once;
anything else (a cut or damaged file, a ROS 2 bag) through :func:`flowcore.recording.read`, which recovers what is
whole and converts ROS 2 messages. ``flowcore.Recording`` and ``flowcore.api.Recording`` are this one.
"""

from __future__ import annotations

import difflib
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import orjson

from flowcore import messages, recording


@dataclass(frozen=True)
class Samples:
    """One key's samples: ``times_ns`` (int64 event times, in order), and ``values``: a Scalar's as a vector, a
    Vector's (or a JointState's positions) as a matrix of a row per sample with ``names`` for its columns (the
    samples' ``name``, or ``None``), a Tensor's as a list of arrays, any other type's as a list of dicts. A
    JointState's velocities and efforts are in ``fields``, as matrices too, where every sample has them."""

    key: str
    type: str
    times_ns: np.ndarray
    values: np.ndarray | list
    names: list[str] | None = None
    fields: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.times_ns)

    def to_pandas(self):
        """A DataFrame indexed by event time (``time_ns``): a column per name (a Scalar's ``value``), or a
        column per field of a dict payload."""
        import pandas as pd

        index = pd.Index(self.times_ns, name="time_ns")
        if isinstance(self.values, np.ndarray):
            if self.values.ndim == 1:
                return pd.DataFrame({"value": self.values}, index=index)
            names = self.names or [str(column) for column in range(self.values.shape[1])]
            frame = pd.DataFrame(self.values, columns=names, index=index)
            for name, matrix in self.fields.items():
                frame = frame.join(pd.DataFrame(matrix, columns=[f"{name}.{column}" for column in names], index=index))
            return frame
        return pd.DataFrame(list(self.values), index=index)


class Recording:
    """A recording's keys and their samples (flowcore's own MCAP files and ROS 2 bags, cut ones included).

    >>> import tempfile
    >>> folder = tempfile.TemporaryDirectory()
    >>> with recording.RecordingWriter(folder.name + "/demo.mcap") as writer:
    ...     for i in range(3):
    ...         writer.write("arm/cost", "Scalar", b'{"value":%d.5}' % i, time_ns=10 * i)
    >>> demo = Recording(folder.name + "/demo.mcap")
    >>> demo.types, demo["arm/cost"].values, demo["arm/cost"].times_ns
    ({'arm/cost': 'Scalar'}, array([0.5, 1.5, 2.5]), array([ 0, 10, 20]))
    >>> folder.cleanup()
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.channels = {channel.key: channel for channel in recording.channels(self.path)}

    @property
    def keys(self) -> list[str]:
        return list(self.channels)

    @property
    def types(self) -> dict[str, str | None]:
        """Each key's message type (None for a channel flowcore cannot read)."""
        return {key: channel.type_name for key, channel in self.channels.items()}

    def __repr__(self) -> str:
        return f"Recording({str(self.path)!r}, {len(self.channels)} keys)"

    def __getitem__(self, key: str) -> Samples:
        return self.samples(key)

    def samples(self, key: str) -> Samples:
        """The samples of ``key``, in event-time order (:class:`Samples`)."""
        channel = self.channels.get(key)
        if channel is None:
            close = difflib.get_close_matches(key, self.keys, 1)
            raise KeyError(
                f"{self.path}: no key '{key}'"
                + (f"; did you mean '{close[0]}'?" if close else ";")
                + f" its keys: {', '.join(self.keys) or 'none'}"
            )
        if channel.type_name is None:
            raise recording.RecordingError(f"{self.path}: key '{key}' cannot be read: {channel.problem}")
        times, payloads = _payloads(self.path, channel)
        return _decoded(key, channel.type_name, times, payloads)

    def to_pandas(self, key: str):
        """``samples(key).to_pandas()``: a DataFrame indexed by event time."""
        return self.samples(key).to_pandas()


_CHUNK = struct.Struct("<QQQI")  # a Chunk record's start and end time, uncompressed size and CRC
_MESSAGE = struct.Struct("<HIQQ")  # a Message record's channel id, sequence, log time and publish time
_RECORD = struct.Struct("<BQ")  # a record's opcode and length
_MESSAGE_OPCODE, _CHUNK_OPCODE = 0x05, 0x06


def _payloads(path: Path, channel: recording.ChannelInfo) -> tuple[np.ndarray, list[bytes]]:
    """A channel's event times and payloads: from the chunks the summary indexes, read directly (the mcap reader
    parses every record and orders every message of the file, several times dearer); from
    :func:`flowcore.recording.read` for anything else (a cut or damaged file, a ROS 2 bag, whose payloads it
    converts)."""
    fast = _chunked_payloads(path, channel) if channel.message_encoding != "cdr" else None
    if fast is None:
        pairs = [(message.time_ns, message.payload) for message in recording.read(path, keys=[channel.key])]
        times = np.fromiter((time_ns for time_ns, _ in pairs), np.int64, len(pairs))
        return times, [payload for _, payload in pairs]
    times, payloads = fast
    order = np.argsort(times, kind="stable")
    if np.any(order != np.arange(len(order))):
        payloads = [payloads[i] for i in order]
    return times[order], payloads


def _chunked_payloads(path: Path, channel: recording.ChannelInfo) -> tuple[np.ndarray, list[bytes]] | None:
    """The channel's messages read chunk by chunk, or None where the file is not a complete, chunked, intact one."""
    import zstandard
    from mcap.exceptions import McapError
    from mcap.reader import SeekingReader

    try:
        with open(path, "rb") as file:
            summary = SeekingReader(file).get_summary()
            if summary is None or not summary.chunk_indexes:
                return None
            ids = [i for i, c in summary.channels.items() if c.topic in (channel.topic, "/" + channel.key)]
            if len(ids) != 1:
                return None
            wanted, times, payloads = ids[0], [], []
            decompress = zstandard.ZstdDecompressor()
            for index in summary.chunk_indexes:
                if index.message_index_offsets and wanted not in index.message_index_offsets:
                    continue
                file.seek(index.chunk_start_offset)
                opcode, length = _RECORD.unpack(file.read(_RECORD.size))
                body = file.read(length)
                if opcode != _CHUNK_OPCODE or len(body) != length:
                    return None
                _, _, size, crc = _CHUNK.unpack_from(body)
                at = _CHUNK.size
                (name_length,) = struct.unpack_from("<I", body, at)
                compression = body[at + 4 : at + 4 + name_length].decode()
                at += 4 + name_length
                (records_length,) = struct.unpack_from("<Q", body, at)
                records = body[at + 8 : at + 8 + records_length]
                if compression == "zstd":
                    records = decompress.decompress(records, max_output_size=size)
                elif compression:
                    return None
                if len(records) != size or (crc and zlib.crc32(records) != crc):
                    return None  # damaged: flowcore.recording.read says where and what to do
                _messages_of(records, wanted, times, payloads)
    except (McapError, ValueError, EOFError, struct.error, zstandard.ZstdError):
        return None
    return np.array(times, dtype=np.int64), payloads


def _messages_of(records: bytes, wanted: int, times: list[int], payloads: list[bytes]) -> None:
    """Append the log times and data of channel ``wanted``'s Message records in ``records`` (a chunk's)."""
    unpack_record, unpack_message = _RECORD.unpack_from, _MESSAGE.unpack_from
    at, end, head = 0, len(records), _RECORD.size
    view = memoryview(records)
    while at + head <= end:
        opcode, length = unpack_record(records, at)
        start = at + head
        if opcode == _MESSAGE_OPCODE:
            channel_id, _, log_time, _ = unpack_message(records, start)
            if channel_id == wanted:
                times.append(log_time)
                payloads.append(bytes(view[start + _MESSAGE.size : start + length]))
        at = start + length


def _decoded(key: str, type_name: str, times: np.ndarray, payloads: list[bytes]) -> Samples:
    """A key's payloads as :class:`Samples`: one JSON parse of them all for the structured types."""
    if type_name == "Tensor":
        tensor = messages.get("Tensor")
        return Samples(key, type_name, times, [tensor.decode(payload) for payload in payloads])
    data = orjson.loads(b"[" + b",".join(payloads) + b"]")
    if type_name == "Scalar":
        return Samples(key, type_name, times, np.fromiter((sample["value"] for sample in data), float, len(data)))
    column = {"Vector": "values", "JointState": "position"}.get(type_name)
    if column and data and all(column in sample for sample in data):
        try:
            matrix = np.array([sample[column] for sample in data], dtype=float)
        except ValueError:  # rows of different lengths
            matrix = None
        if matrix is not None and matrix.ndim == 2:
            names = data[0].get("name")
            extra = {}
            if type_name == "JointState":
                for name in ("velocity", "effort"):
                    if all(len(sample.get(name, ())) == matrix.shape[1] for sample in data):
                        extra[name] = np.array([sample[name] for sample in data], dtype=float)
            return Samples(key, type_name, times, matrix, list(names) if names else None, extra)
    return Samples(key, type_name, times, data)
