"""The live Rerun views of a run, in a process of their own: the pipeline's GIL never maps a sample.

The parent (:class:`ViewerProcess`) subscribes, in the pipeline's own session, to the keys shown, each with a
bounded FifoChannel (a full one blocks the publisher, as a recording's does, so nothing is lost). A thread of
its own takes what the channels hold every ``forward_every_s`` and writes it to the child's standard input, one
frame per key; the child (:func:`main`) feeds the frames to a :class:`~flowcore.viewer.sink.RerunSink`, which
decodes, maps and sends them.

Why frames over a pipe, not a Zenoh subscriber in the child: at a pipeline's rates Zenoh sends nearly every
sample to another process in a batch of its own, and its send and receive threads then cost 20-30 us of CPU a
sample on this 2-core machine (measured: ``tx`` 8-11 us in the sender, ``rx`` and ``net`` 15-20 us in the
receiver), more than the views' own work. Why one take every few milliseconds, not a thread woken per sample:
that thread would take the GIL from the operators at every put. Measured with ``python -m benchmarks.rerun``,
see the README.

Frame (all little-endian): key index (uint16), sample count n (uint32), n payload lengths (uint32), n 25-byte
sample headers (:mod:`flowcore.wire`), the n payloads. Watermarks and ends of stream stay in the parent, which
ends the views once every published key it shows has ended.

The child's standard input is also its lifeline: end of file (a finished or stopped run, or a parent that died,
even by kill -9) makes it show what it has, finish the views and exit, so nothing hangs and the .rrd is
complete. It runs in a session of its own, so a Ctrl-C at the terminal reaches only the parent. A problem the
sink finds at start (no display to spawn on, no viewer at a URL, a blueprint naming unknown keys) comes back as
the same exception, raised by the constructor, before any operator exists.
"""

from __future__ import annotations

import fcntl
import json
import os
import struct
import subprocess
import sys
import threading
from array import array
from itertools import accumulate

import zenoh

from flowcore.wire import DATA, END, HEADER, zenoh_time_ns

NICENESS = 10
"""The views run below the pipeline's priority: where both want a core, the pipeline's operators get it and the
views catch up after (a full queue still blocks the publisher, so nothing is lost)."""
QUEUE_SIZE = 16384  # samples per key between two takes; a publisher that fills it waits for the next take
FORWARD_EVERY_S = 0.02
FRAME = struct.Struct("<HI")
PIPE_SIZE = 1 << 20  # a frame of a busy key fits in the pipe, so the parent seldom waits on the child
_F_SETPIPE_SZ = 1031  # Linux's fcntl; elsewhere the pipe keeps its default size


class ViewerProcess:
    """The parent's handle on the child that shows ``shown`` (key -> message type) in Rerun; a recorder tap.

    Parameters: ``session`` the pipeline's session; ``config`` the :class:`~flowcore.viewer.config.RerunConfig`
    (keys in full); ``until_ended`` the keys after whose end of stream the views are finished; ``name`` the
    recording's name; ``forward_every_s`` how often the queued samples go to the child. ``url`` is where a viewer
    opens the views in mode serve.
    """

    def __init__(self, session: zenoh.Session, config, shown: dict[str, str], *, until_ended: list[str], name: str,
                 forward_every_s: float = FORWARD_EVERY_S):
        self.failure: str | None = None  # why the views stopped early (a viewer that went away), if they did
        self._report = f"rerun: views of {len(shown)} keys ({config.mode} {config.path or config.url or ''})"
        self._every = forward_every_s
        self._open = set(until_ended)
        self._waits = bool(self._open)
        self.done = threading.Event()
        self._stop = threading.Event()
        self._child = subprocess.Popen([sys.executable, "-m", "flowcore.viewer.process"], stdin=subprocess.PIPE,
                                       stdout=subprocess.PIPE, start_new_session=True)
        try:
            fcntl.fcntl(self._child.stdin.fileno(), _F_SETPIPE_SZ, PIPE_SIZE)
        except OSError:
            pass
        spec = {"config": config.model_dump(mode="json"), "shown": shown, "name": name}
        self._child.stdin.write(json.dumps(spec).encode() + b"\n")
        self._child.stdin.flush()
        reply = self._reply()
        if "error" in reply:
            self._child.wait()
            raise _error_class(reply["kind"])(reply["error"])
        self.url = reply.get("url")
        self._channels = [(index, key, session.declare_subscriber(key, zenoh.handlers.FifoChannel(QUEUE_SIZE)))
                          for index, key in enumerate(shown)]
        self._forwarder = threading.Thread(target=self._forward, name="flowcore:viewer", daemon=True)
        self._watcher = threading.Thread(target=self._watch, name="flowcore:viewer-report", daemon=True)

    def _reply(self) -> dict:
        line = self._child.stdout.readline()
        if not line:
            code = self._child.wait()
            raise _error_class("RerunError")(f"the Rerun views' process exited with code {code} before it was ready "
                                             "(its error is above)")
        return json.loads(line)

    def start(self) -> None:
        self._forwarder.start()
        self._watcher.start()

    def _watch(self) -> None:
        """Collect the child's report, its last line, once it has finished the views and exited."""
        last = self._child.stdout.read().decode().strip().splitlines()
        code = self._child.wait()
        if last:
            reply = json.loads(last[-1])
            self._report, self.failure = reply["report"], reply["failure"]
        elif code:
            self.failure = f"the views' process exited with code {code} (its error is above)"

    @property
    def awaiting_ends(self) -> bool:
        """True while the views wait for the end of stream of some of the published keys they show."""
        return self._waits and not self.done.is_set()

    def _forward(self) -> None:
        """Take what the channels hold every ``forward_every_s`` until stopped or every awaited key has ended."""
        try:
            while True:
                stopping = self._stop.wait(self._every)
                if not self._take() or stopping or (self._waits and not self._open):
                    break
        except (BrokenPipeError, ValueError):  # the child has gone (its report says why): let go of the keys
            for _, _, subscriber in self._channels:
                subscriber.undeclare()
        finally:
            self.done.set()
            try:
                self._child.stdin.close()
            except BrokenPipeError:
                pass

    def _take(self) -> bool:
        """Write one frame per key of what its channel holds; False once the session has closed the channels."""
        out, live = self._child.stdin, True
        for index, key, subscriber in self._channels:
            headers, payloads = [], []
            try:
                for zsample in iter(subscriber.try_recv, None):
                    attachment = zsample.attachment
                    header = None if attachment is None else attachment.to_bytes()
                    if header is None or len(header) != HEADER.size:  # a plain Zenoh client's sample
                        header = HEADER.pack(DATA, zenoh_time_ns(zsample), 0, 0)
                    elif header[0] != DATA:
                        if header[0] == END:
                            self._open.discard(key)
                        continue
                    headers.append(header)
                    payloads.append(zsample.payload.to_bytes())
            except zenoh.ZError:  # closed with the session, and now empty
                live = False
            if headers:
                lengths = array("I", map(len, payloads)).tobytes()
                out.write(FRAME.pack(index, len(headers)) + lengths + b"".join(headers) + b"".join(payloads))
        out.flush()
        return live

    def close(self, timeout: float | None = 30.0) -> None:
        """Forward what is queued, tell the child to finish, and wait until the views are complete."""
        self._stop.set()
        if self._forwarder.is_alive():
            self._forwarder.join(timeout)
        elif not self.done.is_set():  # never started
            self.done.set()
            self._child.stdin.close()
            self._watcher.start()
        self._watcher.join(timeout)
        if self._watcher.is_alive():
            self.failure = f"the views' process did not finish within {timeout} s and was killed"
            self._child.kill()
            self._child.wait()

    def report(self) -> str:
        return self._report


def _error_class(name: str) -> type[Exception]:
    from flowcore import viewer

    return getattr(viewer, name, None) or viewer.RerunError


# --- the child -------------------------------------------------------------------------------------------


def main() -> None:
    """The child: show the frames on standard input, as its first line (a JSON spec) says, until end of file."""
    stdin = sys.stdin.buffer
    spec = json.loads(stdin.readline())
    os.nice(NICENESS)
    from flowcore.viewer import BlueprintError, RerunConfig, RerunError, RobotError
    from flowcore.viewer.sink import RerunSink

    config = RerunConfig.model_validate(spec["config"])
    keys = list(spec["shown"].items())
    try:
        sink = RerunSink(config, spec["shown"], name=spec["name"])
    except (BlueprintError, RerunError, RobotError) as error:
        _say({"error": str(error), "kind": type(error).__name__})
        return
    _say({"url": sink.url})
    failure = None
    try:
        while head := stdin.read(FRAME.size):
            index, count = FRAME.unpack(head)
            lengths = array("I")
            lengths.frombytes(stdin.read(4 * count))
            times = [time_ns for _, time_ns, _, _ in HEADER.iter_unpack(stdin.read(HEADER.size * count))]
            blob = stdin.read(sum(lengths))
            ends = list(accumulate(lengths))
            payloads = [blob[end - length:end] for end, length in zip(ends, lengths)]
            sink.feed_many(*keys[index], payloads, times)
        sink.close()
    except RerunError as error:  # the viewer went away: the parent finds the pipe closed and lets go
        failure = str(error)
    where = config.path or sink.url or config.url or config.mode
    lines = [f"rerun: {sink.fed} samples on {len(keys)} keys shown ({config.mode} {where})"]
    lines += [f"rerun: {problem}" for problem in sink.problems.values()]
    _say({"report": "\n".join(lines), "failure": failure})


def _say(message: dict) -> None:
    sys.stdout.write(json.dumps(message) + "\n")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
