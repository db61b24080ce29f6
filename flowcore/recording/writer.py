"""Writing a recording: :class:`RecordingWriter` stores each payload exactly as it came off the bus (message
encoding ``json``, one ``jsonschema`` schema per message type, topic ``"/" + key``, log time = publish time = event
time, a sequence number per channel, zstd chunks), so every recording opens in any MCAP tool."""

from __future__ import annotations

import mimetypes
import platform
import time
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version

from mcap.writer import CompressionType, Writer

import flowcore
from flowcore import files, messages
from flowcore.errors import RecordingError


def _version(package: str) -> str:
    try:
        return version(package)
    except PackageNotFoundError:
        return "unknown (not installed)"


def versions_metadata() -> dict[str, str]:
    """The versions that made a recording, for its ``versions`` metadata record."""
    return {
        "flowcore": flowcore.__version__,
        "zenoh": _version("eclipse-zenoh"),
        "mcap": _version("mcap"),
        "python": platform.python_version(),
    }


@dataclass(slots=True)
class _OpenChannel:
    id: int
    type_name: str
    sequence: int = 0


class RecordingWriter:
    """Write samples to an MCAP file, payload bytes as they are, flushed at least every ``flush_interval_s``.

    Parameters: ``path`` of the file; ``attachments`` name -> bytes (for example the pipeline YAML); ``metadata``
    name -> {key: value} records (for example :func:`versions_metadata`); ``flush_interval_s`` the longest time
    written messages stay in memory, so what a kill -9 can lose; ``inputs`` the files the command that records
    reads, described (never written over).

    The file is written as :mod:`flowcore.files` says: to ``PATH.partial``, locked, renamed to ``path`` by
    :meth:`close`; an earlier recording at ``path`` is replaced then, and any other file there is refused at the
    start (:class:`~flowcore.files.WriteRefused`), as is a second writer of the same path.

    >>> import tempfile
    >>> from flowcore.recording import read
    >>> folder = tempfile.TemporaryDirectory()
    >>> with RecordingWriter(folder.name + "/demo.mcap") as recording:
    ...     recording.write("arm/cost", "Scalar", b'{"value":1.5}', time_ns=5)
    >>> [(m.key, m.type_name, m.payload, m.time_ns) for m in read(folder.name + "/demo.mcap")]
    [('arm/cost', 'Scalar', b'{"value":1.5}', 5)]
    >>> folder.cleanup()

    Not thread-safe: one thread writes (the recorder's worker). The flush is checked on ``write``; a caller
    whose samples can pause for long calls :meth:`flush` itself.
    """

    def __init__(
        self,
        path,
        *,
        attachments: dict[str, bytes] | None = None,
        metadata: dict[str, dict[str, str]] | None = None,
        flush_interval_s: float = 1.0,
        inputs: dict[str, str] | None = None,
    ):
        self.path = files.check(path, files.MCAP, inputs)
        self._output = files.Output(self.path, files.MCAP)
        self._file = self._output.file
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._schema_ids: dict[str, int] = {}
        self._channels: dict[str, _OpenChannel] = {}
        self._flush_interval_s = flush_interval_s
        self._closed = False
        try:
            self._writer.start(
                library=f"flowcore {flowcore.__version__}"
            )  # the source's version: same bytes installed or not
            now = time.time_ns()
            for name, data in (attachments or {}).items():
                self._writer.add_attachment(now, now, name, _media_type(name), data)
            for name, record in (metadata or {}).items():
                self._writer.add_metadata(name, record)
            self.flush()
        except BaseException:  # nothing recorded yet: no partial file left to recover
            self._closed = True
            self._output.discard()
            raise

    def write(self, key: str, type_name: str, payload: bytes, time_ns: int) -> None:
        """Add one sample: ``payload`` (JSON bytes of a ``type_name``) at event time ``time_ns`` on ``key``."""
        channel = self._channels.get(key)
        if channel is None or channel.type_name != type_name:
            channel = self._open_channel(key, type_name)
        sequence = channel.sequence
        channel.sequence = sequence + 1
        self._writer.add_message(channel.id, time_ns, payload, time_ns, sequence)
        if time.monotonic() >= self._flush_due:
            self.flush()

    def flush(self) -> None:
        """End the open chunk and push everything written so far to the file (no fsync)."""
        self._writer.flush()
        self._flush_due = time.monotonic() + self._flush_interval_s

    def close(self, complete: bool = True) -> None:
        """Write the summary and index and close the file; calling it again does nothing. ``complete``: the file
        replaces ``path``; else (the recording failed) it stays at ``PATH.partial`` and ``path`` as it was."""
        if not self._closed:
            self._closed = True
            try:
                self._writer.finish()
            except BaseException:
                self._output.abandon()
                raise
            if complete:
                self._output.commit()
            else:
                self._output.abandon()

    @property
    def rescued(self) -> str | None:
        """Where the file being written was removed or moved away before :meth:`close` saved it all the same
        (:attr:`flowcore.files.Output.rescued`), what happened, in words; else None."""
        return self._output.rescued

    def discard(self) -> None:
        """Keep nothing (the run it recorded never started): the file is removed unfinished, ``path`` stays as it
        was; calling it after :meth:`close` does nothing."""
        if not self._closed:
            self._closed = True
            self._output.discard()

    def _open_channel(self, key: str, type_name: str) -> _OpenChannel:
        if key in self._channels:
            raise RecordingError(
                f"{self.path}: key {key!r} is recorded as {self._channels[key].type_name}, "
                f"not {type_name}; one key carries one message type"
            )
        try:
            message_type = messages.get(type_name)
        except KeyError as error:
            raise RecordingError(f"{self.path}: key {key!r}: {error.args[0]}") from None
        if type_name not in self._schema_ids:
            schema = message_type.mcap_schema()  # none for a self-describing payload: schema id 0
            self._schema_ids[type_name] = self._writer.register_schema(type_name, *schema) if schema else 0
        channel_id = self._writer.register_channel(
            "/" + key, message_type.message_encoding, self._schema_ids[type_name]
        )
        self._channels[key] = _OpenChannel(channel_id, type_name)
        return self._channels[key]

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, kind, error, traceback) -> None:
        """Close the file: complete where the block ended normally; where it raised (Ctrl-C among them), the
        recording written so far stays at ``PATH.partial`` and ``path`` as it was."""
        self.close(complete=error is None)


def _media_type(name: str) -> str:
    if name.endswith((".yaml", ".yml")):
        return "application/yaml"
    return mimetypes.guess_type(name)[0] or "application/octet-stream"
