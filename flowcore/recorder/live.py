"""``flow record``'s recorder (:class:`Recorder`): it subscribes to key expressions, each subscription with a bounded
FifoChannel, and one thread writes what they bring (see :mod:`flowcore.recorder`)."""

from __future__ import annotations

import threading
import time
from itertools import islice
from pathlib import Path
from typing import Callable, Iterable

import zenoh

from flowcore import bus
from flowcore.producers import Streams
from flowcore.recorder.tracks import Track, close_writer, open_writer, report_of
from flowcore.recording import RecordingError
from flowcore.wire import DATA, END, received, type_of_encoding

QUEUE_SIZE = 4096  # samples buffered per subscription before the publisher blocks
BATCH = 256  # samples taken from one channel before looking at the next
IDLE_MIN_S, IDLE_MAX_S = 0.0002, 0.01  # sleep when every channel is empty, doubling up to the max


class Recorder:
    """Record the samples on ``key_exprs`` to the MCAP file ``path`` until stopped.

    ``types`` gives the message type of keys whose samples carry no flowcore encoding (a pipeline's external
    keys); ``until_ended`` lists keys after whose end of stream the recorder finishes by itself; ``limit``
    stops it after that many samples. Each key is recorded from one run only, the first whose samples it gets:
    another run's (or another program's that numbers its samples as flowcore does) are left out, said to ``log``
    and counted in its report (:attr:`foreign`); a run is known by the tokens of ``flow run``'s processes
    (:mod:`flowcore.runtime.runs`), of whichever pipeline. It is subscribed when the constructor returns; :meth:`start` starts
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
        log: Callable[[str], None] | None = None,
    ):
        from flowcore.runtime.runs import run_of  # the runtime imports the recorder

        self.path = Path(path)
        self._streams = Streams(
            "the recorder", lambda zid: run_of(session, "@flowcore/**", zid), log, nobody="no flowcore run"
        )
        expressions = [_key_expr(expression) for expression in key_exprs]
        self._types = types or {}
        self._open = set(until_ended)
        self._waits = bool(self._open)
        self._limit = limit
        self._flush_interval_s = flush_interval_s
        self._tracks: dict[str, Track] = {}
        self._expressions = expressions
        self._exact = [None if "*" in str(e) else str(e) for e in expressions]  # the one key it can deliver
        self._writer = open_writer(path, attachments=attachments, metadata=metadata, flush_interval_s=flush_interval_s)
        self._subscribers = [
            session.declare_subscriber(expression, zenoh.handlers.FifoChannel(queue_size)) for expression in expressions
        ]
        self.recorded = 0
        self.failure: str | None = None  # why the writer stopped, when it failed (a full disk)
        self._kept: Path | None = None  # where the recording is, the target having refused it: close_writer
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
            closing, self._kept = close_writer(self._writer, complete=self.failure is None)
            self.failure = self.failure or closing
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
            if self._streams.left_out(key, zsample, seq):
                continue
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

    def _track(self, key: str) -> Track:
        recorded = zenoh.KeyExpr(key)
        first = next(index for index, expression in enumerate(self._expressions) if expression.intersects(recorded))
        self._tracks[key] = Track(key, first)
        return self._tracks[key]

    def _typed(self, track: Track, encoding: zenoh.Encoding) -> bool:
        """Note the type a new encoding names (or the pipeline declares); False when there is none."""
        type_name = type_of_encoding(str(encoding)) or self._types.get(track.key)
        if type_name is None:
            track.skip(f"its samples carry no flowcore message type (encoding {encoding})")
            return False
        track.encoding, track.type_name = encoding, type_name
        return True

    # --- what happened ----------------------------------------------------------------------------

    @property
    def foreign(self) -> int:
        """Samples left out as another run's than the one whose stream of their key it records."""
        return self._streams.count

    @property
    def lost(self) -> int:
        """Samples that never reached the recorder (sequence gaps); 0 when every publisher blocks."""
        return sum(track.lost for track in self._tracks.values())

    def counts(self) -> dict[str, int]:
        """Samples recorded per key."""
        return {key: track.recorded for key, track in self._tracks.items() if track.recorded}

    def report(self) -> str:
        """What was recorded, lost and refused, for the end of a run."""
        lines = [
            report_of(self.path, self._tracks.values(), self.failure, self._open, self._writer.rescued, self._kept),
            *self._streams.lines(),
        ]
        return "\n".join(lines)


def _key_expr(expression: str) -> zenoh.KeyExpr:
    try:
        return bus.key_expr(expression)
    except ValueError as error:
        raise RecordingError(f"cannot record: {error}") from None
