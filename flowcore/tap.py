"""Taps in a process of their own: the recorder and the Rerun views take a run's samples off the pipeline's GIL.

The parent (:class:`TapProcess`) sends the samples of the keys it taps to a child's standard input, in frames of
many samples of one key; the child (the tap's module run with ``python -m``: :mod:`flowcore.recorder` writes
MCAP, :mod:`flowcore.viewer.process` shows them in Rerun) reads them with :func:`frames`. Nothing is lost: a
child that falls behind fills the pipe, and the next frame's write waits, as a full subscription queue makes its
publisher wait.

- Keys that an operator of this process publishes are handed over by the operator itself
  (:meth:`flowcore.runtime.Runner.observe`): each sample is an append, and every ``FRAME_SAMPLES`` samples (or at
  its end of stream) the operator's thread writes the frame.
- Keys published elsewhere (another group's process, a plain Zenoh client) come from a subscription of the
  pipeline's session. A tap given ``run_of`` (the recorder) takes each such key's samples of one run only, as an
  input does (:class:`~flowcore.producers.Stream`): another run's or program's that publishes the key too are
  left out, said once and counted in its report (:attr:`TapProcess.streams`).
- A thread of its own writes what is left every ``FORWARD_EVERY_S``: the subscriptions' samples, and the
  unfinished frames of keys that publish slowly.

Why not the other ways (what each cost is in docs/performance.md, "The taps"):

- a Zenoh subscriber in the child: at a pipeline's rates Zenoh sends nearly every sample in a batch of its own,
  and its send and receive threads spend more CPU on a sample than the tap's own work;
- taking each sample back from a subscription in the pipeline's process costs its interpreter a good part of
  what a replay at max spends on one;
- a thread that wakes often costs a replay at max a share of its rate: while it waits for the GIL, every release
  of it by the operators wakes it (a system call), for up to the interpreter's switch interval; so the thread
  wakes seldom, and busy keys never wait for it;
- the recorder's MCAP writing in the pipeline's process slowed a replay at max the most (the mcap writer is
  Python, and shared the GIL with the operators).

Frame (all little-endian): key index (uint16), sample count n (uint32), n payload lengths (uint32), n 25-byte
sample headers (:mod:`flowcore.wire`: data, watermarks, ends), the n payloads. The parent finishes the tap once
every published key it awaits has ended.

Protocol: the parent writes a JSON spec line; the child answers a JSON line (``{"error": ..., "kind": ...}``
when it cannot start: the parent raises it before any operator exists), reads frames until end of file, and
writes its report as a last JSON line (``report``, ``failure`` and what else it tells) before it exits. A frame
of key index :data:`GO` and no samples says the run's sources go (:meth:`TapProcess.went`); a child that reaches
end of file having read no frame at all, not even that one, keeps nothing of what it writes, and an earlier file
at its path stays as it was: the run never started (a tap beside it could not, the run was refused, stopped, or
killed first). Its
standard input is its lifeline: end of file (a finished or stopped run, or a parent that died, even by kill -9)
makes it finish its file and exit, so nothing hangs. It runs in a session of its own, so a Ctrl-C at the
terminal reaches only the parent. A child that dies during the run makes the parent let go of its keys and
report it; the pipeline runs on.
"""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import threading
from array import array
from itertools import accumulate
from typing import Callable, Iterator

import zenoh

from flowcore.producers import Streams
from flowcore.wire import END, HEADER, header_of

FRAME_SAMPLES = 256  # an operator's samples per frame: one write per 256 samples of a busy key
FORWARD_EVERY_S = 0.1  # the longest a sample of a slow key waits before it goes to the tap
QUEUE_SIZE = 16384  # a subscription's samples between two takes; a publisher that fills it waits for the next
FRAME = struct.Struct("<HI")
PIPE_SIZE = 1 << 20  # a few frames of every key fit in the pipe, so the parent seldom waits on the child
_F_SETPIPE_SZ = 1031  # Linux's fcntl; elsewhere the pipe keeps its default size
GO = 0xFFFF  # the key index of the frame saying the run's sources go (no key has it: at most 65535 keys)


class _Frames:
    """The child's standard input: frames written whole by any thread; once the child has gone, ``gone`` and
    nothing more is written."""

    def __init__(self, pipe, ended):
        self._pipe, self._ended = pipe, ended
        self._lock = threading.Lock()
        self.gone = False

    def write(self, index: int, headers: list[bytes], payloads: list[bytes]) -> None:
        """One frame; an end of stream, the last sample a key ever has, is told to ``ended(index)`` once its frame
        is in the pipe (the forwarder closes the pipe when no key it awaits is left open)."""
        frame = (
            FRAME.pack(index, len(headers))
            + array("I", map(len, payloads)).tobytes()
            + b"".join(headers)
            + b"".join(payloads)
        )
        with self._lock:
            if not self.gone:
                self._send(frame)
            if headers[-1][0] == END:
                self._ended(index)

    def go(self) -> None:
        """Tell the child that the run's sources go."""
        with self._lock:
            if not self.gone:
                self._send(FRAME.pack(GO, 0))

    def _send(self, frame: bytes) -> None:
        try:
            self._pipe.write(frame)
            self._pipe.flush()
        except (BrokenPipeError, ValueError):  # the child has gone: its report says why
            self.gone = True

    def close(self) -> None:
        with self._lock:
            self.gone = True
            try:
                self._pipe.close()
            except BrokenPipeError:
                pass


class _Handover:
    """The samples of one key that an operator of this process publishes, on their way to the tap. ``put``
    (the operator's thread) appends, and writes the frame once it holds ``FRAME_SAMPLES`` or the end of stream;
    ``flush`` (the forwarder) writes what a slow key has gathered."""

    def __init__(self, index: int, frames: _Frames):
        self.index, self.frames = index, frames
        self.headers: list[bytes] = []
        self.payloads: list[bytes] = []
        self._gather = threading.Lock()  # held for an append or a swap
        self._write = threading.Lock()  # held from a swap to its frame written: frames stay in order

    def put(self, header: bytes, payload: bytes) -> None:
        with self._gather:
            self.headers.append(header)
            self.payloads.append(payload)
            full = len(self.headers) >= FRAME_SAMPLES or header[0] == END
        if full:
            self.flush()

    def flush(self) -> None:
        with self._write:
            with self._gather:
                headers, payloads = self.headers, self.payloads
                self.headers, self.payloads = [], []
            if headers:
                self.frames.write(self.index, headers, payloads)


class TapProcess:
    """The parent's handle on a tap's child process, fed the samples of ``keys``.

    Parameters: ``session`` the pipeline's session; ``module`` the child's module (run with ``python -m``);
    ``spec`` what the child is told first; ``keys`` the keys tapped, in full; ``local`` the keys this process's
    operators publish (they hand their samples over through :attr:`local`, key -> ``put(header, payload)``; the
    other keys are subscribed to); ``until_ended`` the keys after whose end of stream the tap is finished;
    ``what`` names the child in messages ("the views' process"); ``errors`` maps the kind of error a child
    answers with to the exception raised; ``run_of`` (the run of a Zenoh session's process, as
    :meth:`~flowcore.runtime.context.RunContext.run_of`), when given, keeps each subscribed key to one run's
    samples, the others' left out, counted and said once to ``log``. :attr:`ready` is the child's answer;
    :attr:`final` its last report once it has exited.
    """

    def __init__(
        self,
        session: zenoh.Session,
        module: str,
        spec: dict,
        keys: list[str],
        *,
        local: set[str],
        until_ended: list[str],
        what: str,
        errors: Callable[[str], type[Exception]],
        report: str,
        run_of: Callable[[str], tuple[str, str] | None] | None = None,
        log: Callable[[str], None] | None = None,
    ):
        self.failure: str | None = None  # why the tap stopped early (a full disk, a viewer that went away)
        self.final: dict = {}
        self._report, self._what, self._errors = report, what, errors
        self._keys = list(keys)
        self._open = set(until_ended)
        self._waits = bool(self._open)
        self.done = threading.Event()
        self._stop = threading.Event()
        self._child = subprocess.Popen(
            [sys.executable, "-m", module], stdin=subprocess.PIPE, stdout=subprocess.PIPE, start_new_session=True
        )
        try:
            import fcntl  # not on Windows

            fcntl.fcntl(self._child.stdin.fileno(), _F_SETPIPE_SZ, PIPE_SIZE)
        except (ImportError, OSError):
            pass
        self._child.stdin.write(json.dumps(spec).encode() + b"\n")
        self._child.stdin.flush()
        self.ready = self._reply()
        if "error" in self.ready:
            self._child.wait()
            raise errors(self.ready["kind"])(self.ready["error"])
        self._frames = _Frames(self._child.stdin, lambda index: self._open.discard(self._keys[index]))
        self._handovers = [_Handover(index, self._frames) for index, key in enumerate(self._keys) if key in local]
        self.local = {self._keys[handover.index]: handover.put for handover in self._handovers}
        self._channels = [
            (index, session.declare_subscriber(key, zenoh.handlers.FifoChannel(QUEUE_SIZE)))
            for index, key in enumerate(self._keys)
            if key not in local
        ]
        self.streams = Streams(what, run_of, log) if run_of else None
        """Whose samples of each subscribed key it takes, and whose it left out (given ``run_of``)."""
        self._forwarder = threading.Thread(target=self._forward, name=f"flowcore:{module}", daemon=True)
        self._watcher = threading.Thread(target=self._watch, name=f"flowcore:{module}:report", daemon=True)

    def _reply(self) -> dict:
        line = self._child.stdout.readline()
        if not line:
            code = self._child.wait()
            raise self._errors("")(f"{self._what} exited with code {code} before it was ready (its error is above)")
        return json.loads(line)

    def start(self) -> None:
        self._forwarder.start()
        self._watcher.start()

    def _watch(self) -> None:
        """Collect the child's report, its last line, once it has finished and exited."""
        last = self._child.stdout.read().decode().strip().splitlines()
        code = self._child.wait()
        if last:
            self.final = json.loads(last[-1])
            self._report, self.failure = self.final["report"], self.failure or self.final["failure"]
        elif code and not self.failure:  # killed by close(), which said why
            self.failure = f"{self._what} exited with code {code} (its error is above)"

    @property
    def awaiting_ends(self) -> bool:
        """True while the tap waits for the end of stream of some of the published keys it takes."""
        return self._waits and not self.done.is_set()

    @property
    def awaited(self) -> set[str]:
        """The keys whose end of stream the tap still waits for."""
        return set(self._open)

    def _forward(self) -> None:
        """Write what is left every ``FORWARD_EVERY_S`` until stopped, every awaited key has ended, or the child
        has gone (then let go of the keys, so that no publisher waits on a full queue)."""
        try:
            while True:
                stopping = self._stop.wait(FORWARD_EVERY_S)
                live = self._take()
                if not live or stopping or self._frames.gone or (self._waits and not self._open):
                    break
            if self._frames.gone:
                for _, subscriber in self._channels:
                    subscriber.undeclare()
        finally:
            self.done.set()
            self._frames.close()

    def _take(self) -> bool:
        """Write the slow keys' gathered samples and what the subscriptions hold; False once the session has
        closed the subscriptions."""
        live = True
        for handover in self._handovers:
            handover.flush()
        for index, subscriber in self._channels:
            headers, payloads = [], []
            key, streams = self._keys[index], self.streams
            try:
                for zsample in iter(subscriber.try_recv, None):
                    header = header_of(zsample)  # a plain Zenoh client's sample gets a data header
                    if streams is not None and streams.left_out(key, zsample, HEADER.unpack(header)[2]):
                        continue
                    headers.append(header)
                    payloads.append(zsample.payload.to_bytes())
            except zenoh.ZError:  # closed with the session, and now empty
                live = False
            if headers:
                self._frames.write(index, headers, payloads)
        return live

    @property
    def foreign(self) -> int:
        """The samples of subscribed keys it left out as another run's (:attr:`streams`)."""
        return self.streams.count if self.streams is not None else 0

    def went(self) -> None:
        """The run's sources go (:data:`GO`): from now on, what the child writes is kept, even if nothing comes."""
        self._frames.go()

    def close(self, timeout: float | None = 30.0) -> None:
        """Write what is left, tell the child to finish, and wait until it has (its file is complete)."""
        self._stop.set()
        if self._forwarder.is_alive():
            self._forwarder.join(timeout)
        elif not self.done.is_set():  # never started
            self.done.set()
            self._frames.close()
            self._watcher.start()
        self._watcher.join(timeout)
        if self._watcher.is_alive():
            self.failure = f"{self._what} did not finish within {timeout} s and was killed"  # kept by _watch
            self._child.kill()
            self._child.wait()

    def report(self) -> str:
        """The child's report (where it gave none, having died or been killed, what it was and why it failed), and a
        line per other run whose samples of a key it left out."""
        said = self._report if self.final or not self.failure else f"{self._report}: {self.failure}"
        return "\n".join([said] + (self.streams.lines() if self.streams is not None else []))


# --- in the child ------------------------------------------------------------------------------------------


def frames(stream, went: Callable[[], None]) -> Iterator[tuple[int, list[tuple[int, int, int, int]], list[bytes]]]:
    """The frames on ``stream`` (the child's standard input, after the spec line) until end of file: key index,
    unpacked headers (kind, event time, sequence number, producer watermark) and payloads. A frame cut short (the
    parent was killed while writing it) ends them as end of file does: the frames before it are whole. ``went()``
    is called at every frame read (:data:`GO`'s, which is not yielded, among them): a child never called keeps
    nothing."""
    while len(head := stream.read(FRAME.size)) == FRAME.size:
        went()
        index, count = FRAME.unpack(head)
        if index == GO:
            continue
        lengths, headers = stream.read(4 * count), stream.read(HEADER.size * count)
        if len(lengths) < 4 * count or len(headers) < HEADER.size * count:
            return
        lengths = array("I", lengths)
        blob = stream.read(sum(lengths))
        if len(blob) < sum(lengths):
            return
        yield (
            index,
            list(HEADER.iter_unpack(headers)),
            [blob[end - length : end] for end, length in zip(accumulate(lengths), lengths)],
        )


def say(message: dict) -> None:
    """One JSON line to the parent; none when it has gone (killed: the file is finished all the same)."""
    try:
        sys.stdout.write(json.dumps(message) + "\n")
        sys.stdout.flush()
    except BrokenPipeError:
        pass


def leave() -> None:
    """Exit at once, the report said: the interpreter's teardown would keep the run waiting on Rerun's threads."""
    os._exit(0)
