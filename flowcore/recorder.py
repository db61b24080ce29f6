"""The recorder: live Zenoh samples into an MCAP file, payload bytes as they came, without loss.

Two ways to run it. A pipeline's (``record:``, ``flow run --record``) is a :class:`RecorderProcess`, a tap in a
process of its own (:mod:`flowcore.tap`; this module's :func:`main` is its child): its MCAP writing stays off the
pipeline's GIL, and a pipeline killed by kill -9 still leaves a complete file. ``flow record`` runs a
:class:`Recorder` in its own process: it subscribes to key expressions, each subscription with a bounded
FifoChannel: a full channel blocks the publisher (``CongestionControl.BLOCK``, as the runtime publishes), so a
recorder that falls behind slows the pipeline down instead of dropping samples. One thread reads all the
channels and is the only one to touch the :class:`~flowcore.recording.RecordingWriter` (it is not
thread-safe). Zenoh's channels have no receive with a timeout, so that thread polls them, sleeping a little
longer each time it finds them all empty (up to ``IDLE_MAX_S``); when traffic stops it still flushes the file
within ``flush_interval_s``, so a kill -9 loses at most about a second.

Each sample's type comes from its encoding (``application/json;<Type>``, see :mod:`flowcore.wire`), or for a
plain Zenoh client from the types the pipeline declares; its event time from the 25-byte attachment header
(a plain client's: its Zenoh timestamp); a pipeline's recorder knows the types of the pipeline's keys.
Watermarks are not recorded; an end of stream marks its key done, and a pipeline's recorder finishes the file
once every pipeline key it records has ended. A gap in a key's sequence numbers counts samples lost before they
reached the recorder (a publisher that drops); the first sample seen on a key sets its sequence, so joining a
live stream late is no loss.
"""

from __future__ import annotations

import base64
import json
import sys
import threading
import time
from itertools import islice
from pathlib import Path
from typing import Callable, Iterable

import zenoh

from flowcore import bus
from flowcore.files import WriteRefused, replaces
from flowcore.pipeline import Pipeline, recording_group_among
from flowcore.recording import RecordingError, RecordingWriter, versions_metadata
from flowcore.tap import TapProcess, frames, leave, say
from flowcore.wire import DATA, END, received, samples_lost, type_of_encoding

QUEUE_SIZE = 4096  # samples buffered per subscription before the publisher blocks
BATCH = 256  # samples taken from one channel before looking at the next
IDLE_MIN_S, IDLE_MAX_S = 0.0002, 0.01  # sleep when every channel is empty, doubling up to the max
PIPELINE_ATTACHMENT = "pipeline.yaml"
_UNSEEN = zenoh.Encoding("flowcore/unseen")  # unequal to any sample's (None would equal the default encoding)


class _Track:
    """What the recorder knows about one key: which subscription records it, its type, sequence and counts."""

    __slots__ = ("key", "subscription", "encoding", "type_name", "next_seq", "recorded", "lost", "skipped", "why")

    def __init__(self, key: str, subscription: int, type_name: str = ""):
        self.key, self.subscription = key, subscription
        self.encoding = _UNSEEN  # the last encoding seen, and the type it names
        self.type_name = type_name
        self.next_seq = 0  # the sequence number expected next; 0 until the key's first sample
        self.recorded = self.lost = self.skipped = 0
        self.why = ""

    def follow(self, seq: int) -> None:
        """Note the sequence number ``seq``: count the samples lost since the last one, except before the key's
        first sample, which only sets the sequence (joining a live stream late is no loss)."""
        if self.next_seq:
            self.lost += samples_lost(self.next_seq - 1, seq)
        self.next_seq = seq + 1

    def skip(self, why: str) -> None:
        self.skipped += 1
        self.why = why


class Recorder:
    """Record the samples on ``key_exprs`` to the MCAP file ``path`` until stopped.

    ``types`` gives the message type of keys whose samples carry no flowcore encoding (a pipeline's external
    keys); ``until_ended`` lists keys after whose end of stream the recorder finishes by itself; ``limit``
    stops it after that many samples. It is subscribed when the constructor returns; :meth:`start` starts
    its thread, :meth:`close` stops it (what is queued is still written) and finishes the file.
    """

    def __init__(
        self,
        session: zenoh.Session,
        path,
        key_exprs: Iterable[str],
        *,
        types: dict[str, str] | None = None,
        until_ended: Iterable[str] = (),
        limit: int | None = None,
        attachments: dict[str, bytes] | None = None,
        metadata: dict[str, dict[str, str]] | None = None,
        queue_size: int = QUEUE_SIZE,
        flush_interval_s: float = 1.0,
    ):
        self.path = Path(path)
        expressions = [_key_expr(expression) for expression in key_exprs]
        self._types = types or {}
        self._open = set(until_ended)
        self._waits = bool(self._open)
        self._limit = limit
        self._flush_interval_s = flush_interval_s
        self._tracks: dict[str, _Track] = {}
        self._expressions = expressions
        self._exact = [None if "*" in str(e) else str(e) for e in expressions]  # the one key it can deliver
        self._writer = _open_writer(path, attachments=attachments, metadata=metadata, flush_interval_s=flush_interval_s)
        self._subscribers = [
            session.declare_subscriber(expression, zenoh.handlers.FifoChannel(queue_size)) for expression in expressions
        ]
        self.recorded = 0
        self.failure: str | None = None  # why the writer stopped, when it failed (a full disk)
        self._stop = threading.Event()
        self.done = threading.Event()
        self._thread = threading.Thread(target=self._main, name="flowcore:recorder", daemon=True)

    # --- control ----------------------------------------------------------------------------------

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        """Ask the recorder to write what is queued and finish the file (from any thread)."""
        self._stop.set()

    def close(self, timeout: float | None = 10.0) -> None:
        """Stop, and wait until the file is finished with its summary and index."""
        self.stop()
        if self._thread.is_alive():
            self._thread.join(timeout)
        elif not self.done.is_set():  # never started: finish the file here
            self._finish()

    # --- the thread -------------------------------------------------------------------------------

    def _main(self) -> None:
        try:
            self._record()
        except zenoh.ZError:  # the session closed: its channels are closed, what they hold is still read
            pass
        except Exception as error:  # the writer failed: let go of the keys, or full queues would block the pipeline
            self.failure = f"{type(error).__name__}: {error}"
            for subscriber in self._subscribers:
                subscriber.undeclare()
        finally:
            if not self._full() and self.failure is None:
                self._drain()
            self._finish()

    def _record(self) -> None:
        subscribers = list(enumerate(self._subscribers))
        idle, flushed, flush_due = IDLE_MIN_S, 0, 0.0
        while not self._stop.is_set():
            got = 0
            for index, subscriber in subscribers:
                got += self._take(index, subscriber)
            if self._full() or (self._waits and not self._open):
                return
            if got:
                idle = IDLE_MIN_S
                continue
            now = time.monotonic()  # traffic has paused: the writer flushes on write only, so flush here
            if self.recorded != flushed and now >= flush_due:
                self._writer.flush()
                flushed, flush_due = self.recorded, now + self._flush_interval_s
            time.sleep(idle)
            idle = min(2 * idle, IDLE_MAX_S)

    def _drain(self) -> None:
        """Write what the channels still hold (after a stop, or once the session has closed them)."""
        for index, subscriber in enumerate(self._subscribers):
            try:
                while not self._full() and self._take(index, subscriber):
                    pass
            except zenoh.ZError:
                continue

    def _finish(self) -> None:
        try:
            self._writer.close(complete=self.failure is None)
        except Exception as error:
            self.failure = self.failure or f"{type(error).__name__}: {error}"
        finally:
            self.done.set()

    def _full(self) -> bool:
        return self._limit is not None and self.recorded >= self._limit

    def _take(self, subscription: int, subscriber) -> int:
        """Write up to BATCH queued samples of one subscription (never past the limit); how many it took.

        The hot path: a sample is a key lookup, the header, an encoding comparison and the write."""
        room = BATCH if self._limit is None else min(BATCH, self._limit - self.recorded)
        tracks, write = self._tracks, self._writer.write
        exact = self._exact[subscription]
        taken = written = 0
        for zsample in islice(iter(subscriber.try_recv, None), room):
            taken += 1
            key = exact or str(zsample.key_expr)
            track = tracks.get(key) or self._track(key)
            if track.subscription != subscription:
                continue  # another of our key expressions matches it too: that subscription records it
            expected = track.next_seq  # a plain Zenoh client's sample, numbered none, gets this one: no loss
            kind, time_ns, seq, _ = received(zsample, expected)
            if seq != expected:
                track.follow(seq)
            else:
                track.next_seq = seq + 1
            if kind != DATA:
                if kind == END:
                    self._open.discard(key)
                continue
            encoding = zsample.encoding
            if encoding != track.encoding and not self._typed(track, encoding):
                continue
            try:
                write(key, track.type_name, zsample.payload.to_bytes(), time_ns)
            except RecordingError as error:
                track.skip(str(error))
                continue
            track.recorded += 1
            written += 1
        self.recorded += written
        return taken

    def _track(self, key: str) -> _Track:
        recorded = zenoh.KeyExpr(key)
        first = next(index for index, expression in enumerate(self._expressions) if expression.intersects(recorded))
        self._tracks[key] = _Track(key, first)
        return self._tracks[key]

    def _typed(self, track: _Track, encoding: zenoh.Encoding) -> bool:
        """Note the type a new encoding names (or the pipeline declares); False when there is none."""
        type_name = type_of_encoding(str(encoding)) or self._types.get(track.key)
        if type_name is None:
            track.skip(f"its samples carry no flowcore message type (encoding {encoding})")
            return False
        track.encoding, track.type_name = encoding, type_name
        return True

    # --- what happened ----------------------------------------------------------------------------

    @property
    def lost(self) -> int:
        """Samples that never reached the recorder (sequence gaps); 0 when every publisher blocks."""
        return sum(track.lost for track in self._tracks.values())

    def counts(self) -> dict[str, int]:
        """Samples recorded per key."""
        return {key: track.recorded for key, track in self._tracks.items() if track.recorded}

    def report(self) -> str:
        """What was recorded, lost and refused, for the end of a run."""
        return _report(self.path, self._tracks.values(), self.failure, self._open)


def _open_writer(target: str | Path, **options) -> RecordingWriter:
    """A :class:`RecordingWriter` on ``target`` (its folder made); RecordingError says why the file cannot be
    written (:mod:`flowcore.files`: an input, a file of another kind, a folder, another recorder writing it)."""
    path = Path(target)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        return RecordingWriter(target, **options)
    except WriteRefused as error:
        raise RecordingError(str(error)) from None
    except OSError as error:
        if (file := next((parent for parent in path.parents if parent.exists()), None)) and not file.is_dir():
            raise RecordingError(
                f"{path}: cannot write the recording: {file} is a file, not a folder; record into a folder"
            ) from None
        raise RecordingError(f"{path}: cannot write the recording: {error.strerror}") from None


def _report(path: Path, tracks: Iterable[_Track], failure: str | None, unended: set[str]) -> str:
    """A recorder's report: what it recorded on how many keys, lost and refused; why it stopped early."""
    tracks = list(tracks)
    recorded, keys = sum(track.recorded for track in tracks), sum(1 for track in tracks if track.recorded)
    lines = [
        f"recorder: {recorded} sample{'s' * (recorded != 1)} on {keys} key{'s' * (keys != 1)} to {path}, "
        f"{sum(track.lost for track in tracks)} lost"
    ]
    lines += [
        f"recorder: not recorded: {track.skipped} samples on '{track.key}': {track.why}"
        for track in tracks
        if track.skipped
    ]
    if failure:
        lines.append(f"recorder: failed and stopped taking samples: {failure}")
    elif unended:
        lines.append(f"recorder: stopped before the end of stream of {', '.join(sorted(unended))}")
    return "\n".join(lines)


class RecorderProcess(TapProcess):
    """The recorder of a run, in a process of its own fed like every tap (:mod:`flowcore.tap`): the MCAP writer,
    Python, no longer shares the pipeline's GIL (what sharing it cost: docs/performance.md, "Recording and
    replay"), and a pipeline killed, even by kill -9, leaves a complete file (the child finishes it at end of file).

    Parameters: ``session`` the pipeline's session; ``path`` the MCAP file; ``types`` the keys recorded ->
    their message types; ``local`` the keys this process's operators publish; ``until_ended`` the keys after
    whose end of stream the recording is finished; ``attachments``, ``metadata``, ``flush_interval_s`` and
    ``inputs`` as for :class:`~flowcore.recording.RecordingWriter`. A file that cannot be written (or must not be:
    :mod:`flowcore.files`) raises RecordingError here.
    """

    def __init__(
        self,
        session: zenoh.Session,
        path,
        types: dict[str, str],
        *,
        local: set[str],
        until_ended: list[str],
        attachments: dict[str, bytes],
        metadata: dict[str, dict[str, str]],
        flush_interval_s: float = 1.0,
        inputs: dict[str, str] | None = None,
    ):
        self.path = Path(path)
        spec = {
            "path": str(path),
            "inputs": inputs or {},
            "types": types,
            "until_ended": until_ended,
            "metadata": metadata,
            "flush_interval_s": flush_interval_s,
            "attachments": {name: base64.b64encode(data).decode() for name, data in attachments.items()},
        }
        super().__init__(
            session,
            "flowcore.recorder",
            spec,
            list(types),
            local=local,
            until_ended=until_ended,
            what="the recorder's process",
            errors=lambda kind: RecordingError,
            report=f"recorder: {self.path}",
        )
        self.tokens: list[zenoh.LivelinessToken] = []  # its inputs, for flow info (for_run declares them)

    @property
    def lost(self) -> int:
        """Samples that never reached the recorder (sequence gaps), once it has finished."""
        return self.final.get("lost", 0)


def main() -> None:
    """The child of a :class:`RecorderProcess`: write the frames on standard input to the MCAP file its first
    line (a JSON spec) names, until end of file; flush at least every ``flush_interval_s`` even when idle."""
    stdin = sys.stdin.buffer
    spec = json.loads(stdin.readline())
    path = Path(spec["path"])
    try:
        writer = _open_writer(
            spec["path"],
            metadata=spec["metadata"],
            flush_interval_s=spec["flush_interval_s"],
            inputs=spec["inputs"],
            attachments={name: base64.b64decode(data) for name, data in spec["attachments"].items()},
        )
    except RecordingError as error:
        say({"error": str(error), "kind": "RecordingError"})
        return
    say({})
    tracks = [_Track(key, index, type_name) for index, (key, type_name) in enumerate(spec["types"].items())]
    unended = set(spec["until_ended"])
    writing = threading.Lock()  # one frame at a time; the flusher waits in between
    finished = threading.Event()

    def flush_when_idle() -> None:
        while not finished.wait(spec["flush_interval_s"]):
            with writing:
                writer.flush()

    threading.Thread(target=flush_when_idle, daemon=True).start()
    failure = _write_frames(stdin, writer, tracks, unended, writing)
    finished.set()
    with writing:
        try:
            writer.close(complete=failure is None)
        except OSError as error:
            failure = failure or f"{type(error).__name__}: {error}"
    say(
        {
            "report": _report(path, tracks, failure, unended),
            "failure": failure,
            "lost": sum(track.lost for track in tracks),
        }
    )
    leave()


def _write_frames(
    stdin, writer: RecordingWriter, tracks: list[_Track], unended: set[str], writing: threading.Lock
) -> str | None:
    """Write the frames on ``stdin`` until end of file, each sample to the key of its subscription's track, one
    frame at a time under ``writing`` (the idle flusher's lock); ``unended`` loses each key that ends. None, or why
    it stopped early: a full disk, or a fault (the parent then lets go of the keys, and the file is closed)."""
    try:
        for index, headers, payloads in frames(stdin):
            track = tracks[index]
            with writing:
                for (kind, time_ns, seq, _), payload in zip(headers, payloads):
                    track.follow(seq)
                    if kind == DATA:
                        try:
                            writer.write(track.key, track.type_name, payload, time_ns)
                        except RecordingError as error:
                            track.skip(str(error))
                            continue
                        track.recorded += 1
                    elif kind == END:
                        unended.discard(track.key)
    except Exception as error:
        return f"{type(error).__name__}: {error}"
    return None


def _key_expr(expression: str) -> zenoh.KeyExpr:
    try:
        return bus.key_expr(expression)
    except ValueError as error:
        raise RecordingError(f"cannot record: {error}") from None


def recording_group_of(pipeline: Pipeline) -> str:
    """The group whose process records the pipeline's ``record:`` section and shows its views
    (:func:`~flowcore.pipeline.model.recording_group_among` its groups)."""
    return recording_group_among(pipeline.groups)


def pipeline_keys(pipeline: Pipeline, expressions: list[str]) -> list[str]:
    """The pipeline's own keys (published or external) that ``expressions`` match: a run records its own
    streams, never another pipeline's that happens to share the network (``**`` with no namespace)."""
    matches = [zenoh.KeyExpr(expression) for expression in expressions]
    known = pipeline.all_key_types().keys()
    return sorted(key for key in known if any(m.intersects(zenoh.KeyExpr(key)) for m in matches))


def for_run(
    pipeline: Pipeline,
    session: zenoh.Session,
    groups: list[str],
    record_path: str | None,
    local: set[str],
    log: Callable[[str], None],
) -> RecorderProcess | None:
    """The recorder of one ``flow run`` process, in a process of its own (:class:`RecorderProcess`), or None.

    ``record_path`` (``flow run --record PATH``) records every key of the pipeline there; otherwise the
    pipeline's ``record:`` section is recorded by the process of :func:`recording_group_of` (its keys relative
    to the namespace). The ``local`` keys, published by this process's operators, are handed over by them; the
    others come from ``session``. It finishes once every pipeline key it records has ended. Its keys are announced
    as its inputs, for ``flow info`` (:func:`~flowcore.runtime.runs.announce_recorder`).
    """
    from flowcore.runtime.runs import announce_recorder  # the runtime imports this module

    spec = pipeline.spec
    types, published = pipeline.all_key_types(), pipeline.key_types()
    if record_path is not None:
        path, expressions = record_path, sorted(types)
    elif spec.record is not None and recording_group_of(pipeline) in groups:
        path, expressions = spec.record.path, [pipeline.key(key) for key in spec.record.keys]
    else:
        return None
    keys = pipeline_keys(pipeline, expressions)
    metadata = {
        "versions": versions_metadata(),
        "recorder": {"pipeline": spec.name, "file": pipeline.path, "keys": " ".join(expressions)},
    }
    replacing = replaces(path)
    recorded = {key: types[key] for key in keys}
    recorder = RecorderProcess(
        session,
        path,
        recorded,
        local=local,
        until_ended=[key for key in keys if key in published],
        attachments={PIPELINE_ATTACHMENT: pipeline.source.encode()},
        metadata=metadata,
        inputs=run_inputs(pipeline),
    )
    recorder.tokens = announce_recorder(session, pipeline, recorded)
    log(
        f"recording {', '.join(expressions)} to {path}"
        + ("; it replaces the earlier recording there once complete" if replacing else "")
    )
    return recorder


def run_inputs(pipeline: Pipeline) -> dict[str, str]:
    """The files a run reads, described: its pipeline's YAML and every operator parameter that names an existing
    file (a replayed recording, weights). A run writes over none of them (:mod:`flowcore.files`)."""
    inputs = {pipeline.path: "the pipeline run"} if pipeline.path and Path(pipeline.path).is_file() else {}
    for op in pipeline.spec.operators:
        for name, value in op.params.items():
            if isinstance(value, str) and value and "\0" not in value and Path(value).is_file():
                inputs[value] = f"parameter '{name}' of operator '{op.name}'"
    return inputs


if __name__ == "__main__":
    main()
