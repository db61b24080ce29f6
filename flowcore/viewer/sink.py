"""The live Rerun sink: pipeline samples fed from one thread, sent as columns every few tens of milliseconds.

``feed`` and ``feed_many`` only append to a deque, so the feeding thread never waits on Rerun; a
worker thread decodes, maps (:class:`~flowcore.viewer.mapping.Mapper`) and sends every ``flush_every_s``, and
re-sends the blueprint when new series appear. Feeding waits only when ``max_pending`` samples are queued (the
viewer side is slower than the feeder), so nothing is dropped.

>>> import tempfile
>>> folder = tempfile.TemporaryDirectory()
>>> sink = RerunSink(RerunConfig(path=folder.name + "/demo.rrd"), {"arm/cost": "Scalar"}, name="demo")
>>> for index in range(3):
...     sink.feed("arm/cost", "Scalar", b'{"value": %d}' % index, time_ns=index)
>>> sink.close()
>>> sink.fed, sink.problems
(3, {})
>>> folder.cleanup()
"""

from __future__ import annotations

import os
import signal
import socket
import threading
import time
from collections import deque
from typing import Mapping
from urllib.parse import urlsplit

import rerun as rr

from flowcore import files
from flowcore.viewer.blueprint import blueprint, check, check_trails, view_notes
from flowcore.viewer.config import RerunConfig
from flowcore.viewer.mapping import Mapper, Problem, check_robots

DEFAULT_URL = "rerun+http://127.0.0.1:9876/relay"


class RerunError(RuntimeError):
    """Rerun cannot be reached as configured (no display to spawn on, no path to save to), or the sink failed."""


def has_display() -> bool:
    """Whether a viewer can be spawned here: X11 or Wayland is set."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def open_stream(
    config: RerunConfig, name: str, inputs: Mapping[str, str] | None = None
) -> tuple[rr.RecordingStream, str | None, files.Output | None]:
    """A recording stream named ``name`` sent where ``config`` says, the URL a viewer opens (serve), and in mode
    save the .rrd being written (:mod:`flowcore.files`: never one of ``inputs``, never a file other than an .rrd;
    written to ``PATH.partial`` until :func:`close_stream` renames it)."""
    output = None
    if config.mode == "save":
        if config.path is None:
            raise RerunError("rerun: mode save needs a path for the .rrd file (rerun: {path: out/NAME.rrd})")
        try:
            output = files.Output(files.check(config.path, files.RRD, inputs), files.RRD)
        except files.WriteRefused as error:
            raise RerunError(f"rerun: {error}") from None
        except OSError as error:
            raise RerunError(f"rerun: {config.path}: cannot write the .rrd: {error.strerror}") from None
    try:
        stream, url = _stream_to(config, name, output)
    except BaseException:  # Ctrl-C among them: the .rrd begun is given up, the target as it was
        if output is not None:
            output.discard()
        raise
    return stream, url, output


STOPPING = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)  # what a command stops on: Ctrl-C, flow's SIGTERM and SIGHUP


def _recording_stream(name: str) -> rr.RecordingStream:
    """``rr.RecordingStream(name)`` with a recording id of flowcore's (:func:`flowcore.files.rrd_recording_id`), a stop (Ctrl-C, or a SIGTERM or SIGHUP that the command handles) that comes
    while it is made handled once it is whole: one raised inside its constructor leaves a half-made stream whose
    finaliser prints a traceback as the process exits."""
    recording_id = files.rrd_recording_id()  # marked: an .rrd saved is then one flowcore may replace
    if threading.current_thread() is not threading.main_thread():
        return rr.RecordingStream(name, recording_id=recording_id)
    held = {signum: signal.getsignal(signum) for signum in STOPPING}
    handled = {signum: handler for signum, handler in held.items() if callable(handler)}
    came: list[int] = []
    for signum in handled:
        signal.signal(signum, lambda received, frame: came.append(received))
    try:
        stream = rr.RecordingStream(name, recording_id=recording_id)
    finally:
        for signum, handler in handled.items():
            signal.signal(signum, handler)
    if came:
        handled[came[0]](came[0], None)  # raises, as it would have
    return stream


def _stream_to(config: RerunConfig, name: str, output: files.Output | None) -> tuple[rr.RecordingStream, str | None]:
    """A recording stream named ``name`` sent to ``output`` (mode save) or where ``config`` says; the URL to open
    in mode serve."""
    stream = _recording_stream(name)
    url = None
    if output is not None:
        stream.save(output.path)
    elif config.mode == "spawn":
        if not has_display():
            raise RerunError(
                "rerun spawn needs a display and neither DISPLAY nor WAYLAND_DISPLAY is set; use save PATH for an "
                ".rrd file (open it later with `rerun FILE.rrd`), serve (then `rerun URL` on a machine with a "
                "display) or connect URL"
            )
        stream.spawn()
    elif config.mode == "serve":
        url = stream.serve_relay()  # on 127.0.0.1 only
    else:
        url = config.url or DEFAULT_URL
        _check_listening(url)
        stream.connect_grpc(url)
    stream.send_recording_name(name)
    return stream, url


def close_stream(
    stream: rr.RecordingStream,
    output: files.Output | None,
    complete: bool = True,
    kept: bool = True,
    keep_partial: bool = True,
) -> None:
    """Send what is left and let go of the stream; the .rrd of :func:`open_stream`, ``complete``, replaces its
    target (else it stays beside it, as ``PATH.partial``, unless not ``keep_partial``: ``flow view``'s, whose
    recording holds it all; not ``kept``, it is removed: the target stays as it was). Raises RuntimeError when the
    viewer went away, the .rrd could not be written whole (a full disk: it is not complete then, and replaces
    nothing), or a file flowcore did not write came to the target while it was written (it stays, and so does the
    .rrd, where the error says)."""
    try:
        stream.flush()
    except RuntimeError as error:
        complete = False
        if output is None:
            raise
        left = f"what was written before the failure is in {output.path}" if keep_partial else "nothing is left of it"
        raise RuntimeError(
            f"{output.target}: the .rrd could not be written whole ({error}); what was there is as it was, and {left}"
        ) from None
    finally:
        stream.disconnect()
        if output is not None:
            if complete and kept:
                try:
                    output.commit()
                except files.WriteRefused as refused:  # a file not flowcore's came to the target meanwhile
                    raise RuntimeError(str(refused)) from None
            elif kept and keep_partial:
                output.abandon()
            else:
                output.discard()


def _check_listening(url: str) -> None:
    """Refuse a viewer URL where nothing listens (Rerun itself would buffer, retry, and fail at the end)."""
    parts = urlsplit(url)
    if not parts.scheme.startswith("rerun") or parts.port is None:
        raise RerunError(f"rerun connect: {url!r} is not a viewer URL like {DEFAULT_URL}")
    try:
        socket.create_connection((parts.hostname, parts.port), timeout=2.0).close()
    except OSError as error:
        raise RerunError(
            f"rerun connect: no viewer listens at {url} ({error.strerror or error}); start one there with `rerun` "
            "(it listens on port 9876), or use save PATH or serve"
        ) from None


class RerunSink:
    """Shows samples in Rerun as they arrive, through the same mapping as ``flow view``.

    Parameters: ``config`` (the pipeline's ``rerun:`` section, keys in full); ``keys_types`` the keys the pipeline
    publishes with their message types (a declared blueprint, the robots and the trails are checked against them
    here, before any sample);
    ``name`` the application id and recording name (the pipeline's name); ``max_pending`` the queued samples at
    which feeding waits for the worker; ``inputs`` the files the run reads, described (an .rrd saved is never one
    of them: :mod:`flowcore.files`). After :meth:`close`, ``fed`` counts the samples fed and ``problems``
    (key -> :class:`Problem`) those that could not be shown. ``url`` is the address to open in mode serve.
    """

    def __init__(
        self,
        config: RerunConfig,
        keys_types: Mapping[str, str] | None = None,
        *,
        name: str = "flowcore",
        max_pending: int = 1_000_000,
        inputs: Mapping[str, str] | None = None,
    ):
        self.config = config
        self.keys = sorted(keys_types or {})
        if keys_types is not None:
            check(config.blueprint, self.keys)
            check_robots(config.robots, keys_types)
            check_trails(config.trails, config.blueprint, keys_types)
        self.mapper = Mapper(config)
        self.stream, self.url, self._output = open_stream(config, name, inputs)
        self.fed = 0
        self._taken = 0  # samples the worker has taken from the queue (only it writes this)
        self._max_pending = max_pending
        self._pending: deque = deque()
        self._layout = None
        self._error: BaseException | None = None
        self._stop = threading.Event()
        self._worker = threading.Thread(target=self._run, name=f"rerun-sink-{name}", daemon=True)
        self._worker.start()

    @property
    def problems(self) -> dict[str, Problem]:
        return self.mapper.problems

    @property
    def notes(self) -> list[str]:
        """What was shown other than declared or sent: joints a robot lacks, declared series nothing matched."""
        return view_notes(self.config.blueprint, self.mapper, self.keys or self.mapper.keys())

    def feed(self, key: str, type_name: str, payload: bytes, time_ns: int) -> None:
        """Queue one sample; raises RerunError once the worker has failed."""
        self.feed_many(key, type_name, [payload], [time_ns])

    def feed_many(self, key: str, type_name: str, payloads: list[bytes], times: list[int]) -> None:
        """Queue samples of one key in their order (from one feeding thread); raises RerunError once the worker
        has failed."""
        if self._error is not None:
            raise RerunError(f"the Rerun sink stopped: {self._error!r}") from self._error
        while self.fed - self._taken >= self._max_pending and self._worker.is_alive():
            time.sleep(0.001)
        self._pending.append((key, type_name, payloads, times))
        self.fed += len(payloads)

    def close(self, kept: bool = True) -> None:
        """Send everything queued, the final blueprint, and close the stream (the .rrd file is complete after; not
        ``kept``, removed: an earlier .rrd at its path stays)."""
        if not self._stop.is_set():
            self._stop.set()
            self._worker.join()
            if self._error is None:  # the 3-D views now look at everything that was drawn
                self._send_blueprint()
            try:
                close_stream(self.stream, self._output, complete=self._error is None, kept=kept)
            except RuntimeError as error:  # the viewer went away, or the .rrd could not be written whole
                self._error = error
        if self._error is not None:
            said = str(self._error) if isinstance(self._error, RuntimeError) else repr(self._error)
            raise RerunError(f"the Rerun sink stopped: {said}") from self._error

    def _run(self) -> None:
        try:
            while not self._stop.wait(self.config.flush_every_s):
                self._flush()
            self._flush()
        except BaseException as error:  # reported by feed and close, in the caller's thread
            self._error = error

    def _flush(self) -> None:
        blocks: dict[tuple[str, str], tuple[list[bytes], list[int]]] = {}
        pending = self._pending
        for _ in range(len(pending)):  # what is queued now: a busy feeder must not keep the send waiting
            key, type_name, payloads, times = pending.popleft()
            block = blocks.get((key, type_name))
            if block is None:
                blocks[key, type_name] = (list(payloads), list(times))  # the feeder's lists stay its own
            else:
                block[0].extend(payloads)
                block[1].extend(times)
            self._taken += len(payloads)
        for (key, type_name), (payloads, times) in blocks.items():  # per key, in order: mapped a block at a time
            self.mapper.add_many(key, type_name, payloads, times)
        self.mapper.send(self.stream)
        layout = self.mapper.layout()
        if layout != self._layout:
            self._send_blueprint(layout)

    def _send_blueprint(self, layout=None) -> None:
        self._layout = layout or self.mapper.layout()
        keys = self.keys or self.mapper.keys()
        self.stream.send_blueprint(blueprint(self.config.blueprint, self._layout, keys, self.mapper.extent))
