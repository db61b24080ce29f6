"""The runtime: one thread per operator, wired over Zenoh keys, ended by end of stream.

Each operator input of a key published in another process is a Zenoh subscriber with a
bounded channel (FifoChannel for ``block``: a full queue blocks the publisher, so
nothing is lost; RingChannel for ``drop_oldest``: the newest win, gaps in sequence
numbers count the drops). An input of a key that an operator of this process publishes
takes it from that operator directly (:class:`Handoff`), as ROS 2's intra-process
communication does; every sample still goes out on Zenoh, for the other groups, taps,
``flow echo`` and any Zenoh client. The operator's thread takes what is queued with
``try_recv`` (which keeps the GIL) and blocks in ``recv`` when nothing is: measured
against a bare Zenoh callback a bare thread costs 1.06-1.16x in latency, where an
asyncio loop costs 2.2-2.5x.

A run that records (``record:`` or ``flow run --record``) starts its :mod:`~flowcore.recorder` before any
operator exists, and ends once the recorder has seen the end of every pipeline key it records and has closed
the file. The recorder and the Rerun views (:mod:`flowcore.viewer.process`) are taps in processes of their own
(:mod:`flowcore.tap`), handed the samples published here by their operators (:meth:`Runner.observe`) and
subscribed to the others.

Event-time order: an operator with several inputs gets their samples merged by
event time, ties broken by port order. An input's watermark is the latest time
it is known to have passed: its last sample, or a watermark punctuation that a
producer sends on an output it has left idle for a while (so a merge never waits
on a producer that is blocked behind it). The merge delivers the earliest head
once every other input has a head or a watermark past it.

Demand (credit-based flow control): a ``block`` input whose key an operator of the pipeline publishes tells that
producer how far it has taken the stream (the producer's sequence number, on a ``@flowcore/.../taken/...`` key,
every quarter queue and whenever its operator is about to block for input; a producer in the input's own process
reads it from the input), and the producer sends at most a queue's worth past it, in this process or another
(Zenoh's buffers between two processes let it run thousands of samples ahead). A queue's worth is its ``size``, or
fewer samples when they are large: no more than the input's ``max_bytes`` over the largest payload sent so far
(:func:`room`), so a queue of camera frames holds 64 MiB, not 4096 frames. The channel then never fills, so Zenoh's
receiving thread never blocks on it: a full bounded channel wakes that thread for every sample taken out of it,
which on a saturated edge between processes took that thread 2.2-2.5 us of CPU a sample instead of 1.1-1.4. Zenoh's
own backpressure still bounds what plain Zenoh publishers send.
"""

from __future__ import annotations

import queue
import signal
import sys
import threading
import time
import traceback
from array import array
from collections import deque
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Callable

import zenoh

from flowcore import bus, messages, recorder
from flowcore.operator import Operator
from flowcore.pipeline import Node, Pipeline, QueueSpec
from flowcore.viewer import run_views
from flowcore.wire import DATA, END, HEADER, HEADER_SIZE, WATERMARK, Sample, header_of, zenoh_time_ns

PUNCTUATE_EVERY = 16  # samples emitted (or handled, emitting none) between watermarks on idle outputs
ACKS_PER_QUEUE = 4  # how often a block input says how far it has taken its stream: every quarter queue
"""Every operator about to block also says it, for every input (an arrival merge, for each input that runs dry):
its producers then have exactly a queue's room, as a full FIFO channel gave them. With only the quarterly word they
could be held back with up to a quarter queue less waiting, and the watermark a producer told an output that
emitted lately can be two punctuations old: a merge of a busy and a sparse output of one producer, with the
smallest queue, waited on it for ever."""
TIMING_WINDOW = 1 << 16  # handler durations kept for the p99
TIMING_SLOTS = TIMING_WINDOW - 1  # a handler call's slot in the ring: its number, masked
REPORT_FIRST = 3  # faults of one kind printed per operator before only counting
NEVER = -(1 << 63)
RAN_DRY = object()  # what an arrival merge's reader hands over when its input has nothing queued
UNLIMITED = (1 << 63) - 1  # the sequence limit of an output no block input of the pipeline takes
DEMAND_LOOK_S = (5e-5, 1e-3)  # a producer with no room looks again after 50 us, then twice as long, up to 1 ms
STOP_LOOK_S = 0.2  # how often a waiting run looks whether it was stopped
CLOSE_WAIT_S = 2.0  # how long a stopped run waits for its operators' threads to return
DEADLOCK_S = 1.0  # how long operators must have waited on each other in a ring before the run fails
UNDO_A_BURST = ("(queue: {size: N}, or {size: N, max_bytes: B} for large samples), or order: arrival if event-time "
                "order does not matter")  # ends what a deadlock says
STALL_NOTICE_S = 10.0  # how long a merge may wait on an operator of another group that feeds two of its inputs, unsaid
GONE_GRACE_S = 1.0  # how long an operator of another group may be gone before its missing end of stream fails the run


@dataclass
class Fault:
    operator: str
    message: str

    def __str__(self) -> str:
        return f"operator '{self.operator}': {self.message}"


@dataclass
class Stats:
    """What one operator did: the rows of the run summary."""

    received: int = 0
    emitted: int = 0
    dropped: int = 0
    invalid: int = 0
    errors: int = 0
    handled: int = 0  # handler calls: samples received, less the invalid, less what a merge still holds
    handler_ns_total: int = 0
    handler_ns: array = field(default_factory=lambda: array("q"))
    """The durations of the last TIMING_WINDOW handler calls, a ring the receiving loop writes at the call's
    number (made by :meth:`keep_timings`): one store a call, where a method that appended until full took 0.9 k
    instructions a sample more."""

    def keep_timings(self) -> array:
        self.handler_ns = array("q", bytes(8 * TIMING_WINDOW))
        return self.handler_ns

    def mean_us(self) -> float:
        return self.handler_ns_total / max(self.handled, 1) / 1e3

    def p99_us(self) -> float:
        if not self.handled:
            return 0.0
        ordered = sorted(self.handler_ns[:self.handled])
        return ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))] / 1e3


class _Input:
    """The state of one input port: its channel, watermark, end and, in a merge, its head sample."""

    __slots__ = ("port", "key", "taker", "type", "channel", "head", "watermark", "ended", "last_seq", "demanded",
                 "acks", "told", "ack_at", "ack_every")

    def __init__(self, port: str, key: str, taker: str, type_name: str, channel: Any, demanded: bool,
                 acks: zenoh.Publisher | None, queue_size: int):
        """``taker``: its name in demand, ``operator/port`` (:func:`_taker`); ``demanded``: a block input whose
        producer is an operator of the pipeline, which waits for its word; ``acks``: where the word goes when that
        producer runs in another process (one in this one reads :attr:`told`)."""
        self.port, self.key, self.taker, self.channel = port, key, taker, channel
        self.type = messages.get(type_name)
        self.head: Sample | None = None
        self.watermark = NEVER
        self.ended = False
        self.last_seq = -1
        self.demanded, self.acks = demanded, acks
        self.told = -1  # the sequence number it said it has taken last
        self.ack_every = max(1, queue_size // ACKS_PER_QUEUE)
        self.ack_at = self.ack_every - 1 if demanded else UNLIMITED

    def acknowledge(self) -> None:
        """Tell the producer the sequence number taken last: it may send a queue's worth past it."""
        self.told = self.last_seq
        if self.acks is not None:
            self.acks.put(self.last_seq.to_bytes(8, "little", signed=True))
        self.ack_at = self.last_seq + self.ack_every

    def acknowledge_all(self) -> None:
        """Tell the producer of what has been taken since the last word, if anything."""
        if self.demanded and self.last_seq > self.told:
            self.acknowledge()


class Handoff:
    """An input's channel from an operator of the same process: the producer hands over each sample's header and
    payload, the very bytes it publishes on Zenoh, without their trip through Zenoh's routing and its channel.

    A thread blocked on an empty handoff waits on a SimpleQueue, which the producer rings only when it waits:
    measured one way with 1 ms between samples, that wakes the taking thread in 39-41 us, Zenoh's FifoChannel in
    58-64 us; and no payload is copied into Zenoh's buffers and out again. ``size`` bounds a drop_oldest input (the
    oldest go, and the gap in sequence numbers counts them); a block input's producer keeps within its queue by
    demand, as it would across processes. It stands in for a Zenoh channel, down to its end: closed when the run
    stops, its ``recv`` raises ZError as a closed subscriber's does, so the operator ends the same way (its
    ``on_end`` runs) whatever feeds it.
    """

    __slots__ = ("_samples", "_bell", "_waiting", "_closed")

    def __init__(self, size: int | None = None):
        self._samples: deque = deque(maxlen=size)
        self._bell: queue.SimpleQueue = queue.SimpleQueue()
        self._waiting = self._closed = False

    def put(self, header: bytes, payload: bytes) -> None:
        """Hand over one sample (the producer's thread, under its emit lock)."""
        self._samples.append((header, payload))
        if self._waiting:
            self._waiting = False
            self._bell.put(None)

    def try_recv(self) -> tuple[bytes, bytes] | None:
        return self._samples.popleft() if self._samples else None

    def recv(self) -> tuple[bytes, bytes]:
        """The next sample, waiting for it; ZError once the run has stopped. Says it waits before it looks a last
        time, so a sample handed over in between rings the bell (a ring for a sample taken anyway only makes one
        wait return at once)."""
        while not self._samples:
            if self._closed:
                raise zenoh.ZError("the run stopped")
            self._waiting = True
            if self._samples:
                self._waiting = False
                break
            self._bell.get()
        return self._samples.popleft()

    def close(self) -> None:
        self._closed = True
        self._bell.put(None)


class _Relay:
    """An input's channel in an arrival merge: the one sample its reader thread has just taken from the input's
    own channel, for the merge's thread to fold at once."""

    __slots__ = ("sample",)

    def __init__(self):
        self.sample = None

    def try_recv(self):
        sample, self.sample = self.sample, None
        return sample


class Runner:
    """Runs one operator on its own thread."""

    def __init__(self, node: Node, session: zenoh.Session, stop: threading.Event, go: threading.Event,
                 fail: Callable[[Fault], None], log: Callable[[str], None], demand: dict[str, dict[str, QueueSpec]],
                 presence: str, local: set[str], here: set[str]):
        """``demand``: full key -> {``operator/port``: queue} of the block inputs that tell how far they have
        taken that key's stream (:func:`demand_of`); ``presence``: the pipeline's liveliness prefix, under which
        they tell it (``taken/operator/port``) and their operators' tokens are (``ready/operator``); ``local``: the
        keys operators of this process publish, which its inputs take through a :class:`Handoff` (wired by the
        runtime) rather than a Zenoh subscriber, and whose producer reads what they said last rather than hearing
        it; ``here``: the names of the operators of this process."""
        self.node, self.name = node, node.name
        self.stop, self.go, self.fail, self.log = stop, go, fail, log
        self.stats = Stats()
        self.operator = self._make_operator()
        self.ready = threading.Event()
        self.current_time = 0
        self.watermark = NEVER
        self._since_punctuation = 0
        self._faults: dict[str, int] = {}
        self._emitting = threading.Lock()
        self._ended: set[str] = set()  # the output ports that have sent their end of stream
        self._publishers = {}  # port -> publisher, next sequence number, busy, observers, encode, limit, takers,
        for port, key in node.output_keys.items():  # and the largest payload so far (never larger, without takers)
            takers = _Takers(session, presence, demand[key], here) if demand.get(key) else None
            self._publishers[port] = [
                session.declare_publisher(key, encoding=bus.encoding(node.output_types[port]),
                                          congestion_control=zenoh.CongestionControl.BLOCK), 0, False, (),
                messages.get(node.output_types[port]).encode, takers.limit(0) if takers else UNLIMITED, takers,
                0 if takers else UNLIMITED]
        queue = node.spec.queue
        make_channel = zenoh.handlers.FifoChannel if queue.policy == "block" else zenoh.handlers.RingChannel

        def channel(key: str):
            if key in local:
                return Handoff(None if queue.policy == "block" else queue.size)
            return session.declare_subscriber(key, make_channel(queue.size))

        def demanded(port: str, key: str) -> bool:  # not a drop_oldest input, nor a key published outside
            return _taker(self.name, port) in demand.get(key, {})

        def acks(port: str, key: str) -> zenoh.Publisher | None:
            if not demanded(port, key) or key in local:
                return None  # no word, or one that its producer, in this process, reads from the input
            return session.declare_publisher(f"{presence}/taken/{_taker(self.name, port)}", express=True,
                                             congestion_control=zenoh.CongestionControl.BLOCK)

        self.inputs = [
            _Input(port, key, _taker(self.name, port), node.input_types[port], channel(key), demanded(port, key),
                   acks(port, key), queue.size)
            for port, key in node.input_keys.items()]
        self.awaiting: tuple[_Input, float] | None = None  # the input its thread blocks on, and since when
        self._own_threads: set[threading.Thread] = set()  # threads the operator started, or that emitted for it
        self.held_back: tuple[list, float] | None = None  # the output whose block inputs have no room, and since when
        self.ended = threading.Event()  # its thread is done, however it ended
        self.thread = threading.Thread(target=self._main, name=f"flowcore:{self.name}", daemon=True)

    def _make_operator(self) -> Operator:
        operator = self.node.cls(self.node.params, name=self.name, emit=self._emit, stop=self.stop)
        operator.emit = self._emit  # the hot path: one Python call per sample less than Operator.emit
        return operator

    # --- output -----------------------------------------------------------------------

    def _emit(self, port: str, data: Any, time_ns: int | None = None) -> None:
        entry = self._publishers.get(port)
        if entry is None:
            if port in self.node.output_types:
                return  # declared but not wired in this pipeline
            raise KeyError(f"operator '{self.name}' has no output port '{port}'; "
                           f"its outputs: {', '.join(self.node.output_types) or 'none'}")
        if self.stop.is_set():
            return
        if self.awaiting is not None:  # its handler's thread waits: this is a thread of the operator's own
            self._own_threads.add(threading.current_thread())
        if time_ns is None:
            time_ns = self.current_time
        payload = data if isinstance(data, bytes) else entry[4](data)
        emitting = self._emitting  # an operator may emit from a thread of its own (a wall-clock simulation)
        emitting.acquire()  # not `with`: a lock's __exit__ takes its arguments as a tuple, 0.1 us a sample more
        try:
            publisher, seq, _, observers, _, limit, _, largest = entry
            if len(payload) > largest:
                limit = self._grown(entry, len(payload))
            if seq > limit and not self._await_demand(entry, time_ns):
                return
            source = not self.inputs  # a source's own time is its watermark
            header = HEADER.pack(DATA, time_ns, seq, time_ns if source else self.watermark)
            for observe in observers:  # the operators of this process that take it first: they wait for it
                observe(header, payload)
            publisher.put(payload, attachment=header)
            entry[1], entry[2] = seq + 1, True
            self.stats.emitted += 1
            if source:
                self.watermark = time_ns
            self._since_punctuation += 1  # a burst on one output must not leave a merge waiting on an idle one
            if self._since_punctuation >= PUNCTUATE_EVERY:
                self._punctuate()
        finally:
            emitting.release()

    def hand_over(self, source: _Input) -> None:
        """Feed ``source``, an input of this process, through its handoff; if it is a block input, wait for it by
        reading what it said last (:attr:`_Input.told`)."""
        self.observe({source.key: source.channel.put})
        takers = next(self._publishers[port][6] for port, key in self.node.output_keys.items() if key == source.key)
        if takers is not None and source.taker in takers.queues:
            takers.inputs[source.taker] = source

    def observe(self, observers: dict[str, Callable[[bytes, bytes], None]]) -> None:
        """Also hand what this operator publishes on these keys (header, payload) to their observers, before it
        goes to Zenoh: an input of this process (:class:`Handoff`) or an in-process tap then costs an append a
        sample instead of taking each one back from Zenoh."""
        for port, key in self.node.output_keys.items():
            if key in observers:
                self._publishers[port][3] += (observers[key],)

    def _punctuate(self) -> None:
        """Every PUNCTUATE_EVERY samples handled or emitted, tell idle outputs how far this operator has got."""
        self._since_punctuation = 0
        for entry in self._publishers.values():
            if not entry[2] and self.watermark != NEVER:
                self._put_control(entry, WATERMARK, self.watermark)
            entry[2] = False

    def _put_control(self, entry: list, kind: int, time_ns: int) -> None:
        publisher, seq, _, observers, _, limit, _, _ = entry
        if seq > limit and not self._await_demand(entry, time_ns):
            return
        header = HEADER.pack(kind, time_ns, seq, time_ns)
        for observe in observers:  # the recorder counts gaps in sequence numbers as losses: it sees watermarks too
            observe(header, b"")
        publisher.put(b"", attachment=header)
        entry[1] = seq + 1

    # --- demand -----------------------------------------------------------------------

    def _grown(self, entry: list, size: int) -> int:
        """The limit of an output about to send a payload of ``size`` bytes, larger than any before: its block
        inputs may now hold fewer samples (:func:`room`)."""
        takers = entry[6]
        entry[7] = takers.largest = size
        entry[5] = takers.limit(entry[1])
        return entry[5]

    def _await_demand(self, entry: list, time_ns: int) -> bool:
        """Wait until every block input that takes this output has room for its next sample, of event time
        ``time_ns``, telling the other outputs meanwhile (:meth:`_tell`); False if the run stopped first. Only the
        emitting thread looks, so what the inputs say is polled, not called back: a callback runs on a Python
        thread of Zenoh's, whose fight for the interpreter lock cost a saturated producer a third more CPU."""
        takers, delay, untold = entry[6], DEMAND_LOOK_S[0], None
        watermark = min(self.watermark, time_ns)
        try:
            while not self.stop.is_set():
                try:
                    if (limit := takers.hear(entry[1])) >= entry[1]:
                        entry[5] = limit
                        return True
                    if untold is None:  # held back, not only out of date: only now are the others worth a look
                        self.held_back = entry, time.monotonic()
                        untold = [other for port, other in self._publishers.items()
                                  if other is not entry and port not in self._ended]
                    if untold and watermark != NEVER:
                        untold = self._tell(untold, watermark)
                except zenoh.ZError:  # the run stopped while it looked: its session is closed
                    if self.stop.is_set():
                        return False
                    raise
                time.sleep(delay)
                delay = min(2 * delay, DEMAND_LOOK_S[1])
            return False
        finally:
            self.held_back = None

    def _tell(self, outputs: list[list], watermark: int) -> list[list]:
        """While an output is held back, tell these other outputs, each once it has room, that this operator emits
        nothing on them before ``watermark``; those that have no room yet. A merge that takes the held output and
        one of these may wait for it to pass the held samples, and the next punctuation (PUNCTUATE_EVERY samples)
        may be further off than the held output has room for (large samples, :func:`room`). The watermark is the
        held sample's time where that is earlier than the operator's: a handler may stamp what it emits earlier
        than its input (a simulation catching up to it), in time order across its outputs."""
        untold = []
        for entry in outputs:
            if entry[1] > entry[5]:  # no room when it last looked: look again (one without room would wait here)
                entry[5] = entry[6].hear(entry[1])
            if entry[1] <= entry[5]:
                self._put_control(entry, WATERMARK, watermark)
            else:
                untold.append(entry)
        return untold

    # --- input ------------------------------------------------------------------------

    def _stream(self, source: _Input, channel: Any = None, before_waiting: Callable[[], None] | None = None):
        """The input's samples as its channel (or ``channel``: an arrival merge's relay) gives them, each folded
        into the input's state (its watermark, its end): a Sample for each that carries data, None for one that only
        moves the state. A channel gives Zenoh samples or handed-over (header, payload). What is queued is taken
        without giving up the GIL; with nothing queued it calls ``before_waiting`` and blocks, giving it up. One
        generator an input folds each sample in one frame, its names looked up once: a method called for each
        sample cost 1.3 k instructions more (callgrind, a prefilled channel), against 6.2 k for all the engine
        does now."""
        stats, read, key, port, unpack = self.stats, source.type.read, source.key, source.port, HEADER.unpack
        try_recv = (channel or source.channel).try_recv
        while True:
            zsample = try_recv()
            if zsample is None:
                if before_waiting is not None:
                    before_waiting()
                zsample = self._wait_for(source)
            if type(zsample) is tuple:
                header, payload = zsample
            else:  # header_of, inlined: a call a sample less
                attachment, payload = zsample.attachment, zsample.payload.to_bytes()
                header = attachment.to_bytes() if attachment is not None else b""
            if len(header) == HEADER_SIZE:
                kind, time_ns, seq, producer_watermark = unpack(header)
            else:  # a plain Zenoh publisher: event time = its timestamp or now
                kind, seq, time_ns, producer_watermark = DATA, source.last_seq + 1, zenoh_time_ns(zsample), NEVER
            last, sample = source.last_seq, None
            if seq > last + 1:
                stats.dropped += seq - last - 1
            source.last_seq = seq
            if seq >= source.ack_at or (seq <= last and source.acks):  # back: its producer's group was started anew
                source.acknowledge()
            if kind == DATA:
                stats.received += 1
                if time_ns > source.watermark:
                    source.watermark = time_ns
                try:
                    sample = Sample(key, port, time_ns, read(payload), payload)
                except ValueError as error:  # what the type's reader raises
                    self._invalid(source, time_ns, source.type.why(error))
            elif kind == WATERMARK:
                source.watermark = max(source.watermark, producer_watermark)
            elif kind == END:
                source.ended = True
            else:  # a 25-byte attachment of someone else's, or a newer flowcore's kind
                self._invalid(source, time_ns, f"a header of kind {kind}, which is none of data, watermark, end")
            yield sample
            if source.ended:
                return

    def _acknowledge_all(self) -> None:
        """Before this operator blocks for input, tell each producer how far it has taken: one held back by what
        it has taken goes on. Without it, a producer with room for fewer samples than the inputs' quarter queue
        between words (large ones, :func:`room`), or a merge's producer feeding the input that does not lag, would
        wait on this operator as it waits on them. (An arrival merge says it for each input that runs dry, since
        the others may never let it block.)"""
        for source in self.inputs:
            source.acknowledge_all()

    def _invalid(self, source: _Input, time_ns: int, why: str) -> None:
        self.stats.invalid += 1
        self._report("invalid", f"input '{source.port}' key '{source.key}' at event time {time_ns}: {why}; sample "
                                f"counted and skipped")

    def _in_time_order(self):
        """The inputs' samples merged by event time: the earliest head that no input can still undercut, pulling
        as needed."""
        inputs = self.inputs
        streams = {source.port: self._stream(source, before_waiting=self._acknowledge_all) for source in inputs}
        while True:
            best = None
            for source in inputs:
                if source.head is not None and (best is None or source.head.time_ns < best.head.time_ns):
                    best = source
            lagging = None  # of the inputs that could still undercut, the one furthest behind
            for index, source in enumerate(inputs):
                if source.head is None and not source.ended and (
                        best is None or source.watermark < best.head.time_ns
                        or (source.watermark == best.head.time_ns and index < inputs.index(best))) and (
                        lagging is None or source.watermark < lagging.watermark):
                    lagging = source
            if lagging is not None:  # pulling another would wait on a producer blocked on this one's full queue
                lagging.head = next(streams[lagging.port])
                continue
            if best is None:
                return
            sample, best.head = best.head, None
            yield sample

    def _wait_for(self, source: _Input) -> zenoh.Sample:
        """Block for the input's next sample, saying meanwhile what this operator waits on (the run looks for
        operators that wait on each other)."""
        self.awaiting = source, time.monotonic()
        try:
            return source.channel.recv()
        finally:
            self.awaiting = None

    def _arrivals(self):
        """The inputs' samples as they arrive: a reader thread an input takes each from its channel, and this one
        folds it (:meth:`_stream`, through a :class:`_Relay`), in the order they came."""
        arrived: queue.SimpleQueue = queue.SimpleQueue()

        def read(source: _Input) -> None:
            channel = source.channel
            try:
                while True:  # CPython 3.11 specialises a function entered once only at unconditional jumps back
                    if (zsample := channel.try_recv()) is None:
                        arrived.put((source, RAN_DRY))  # this input's producer may be waiting to hear how far it is
                        zsample = channel.recv()
                    arrived.put((source, zsample))
                    header = zsample[0] if type(zsample) is tuple else header_of(zsample)
                    if header is not None and header[0] == END:
                        return
            except zenoh.ZError:
                arrived.put((source, None))

        relays = {source.port: _Relay() for source in self.inputs}
        streams = {source.port: self._stream(source, relays[source.port]) for source in self.inputs}
        for source in self.inputs:
            threading.Thread(target=read, args=(source,), daemon=True, name=f"flowcore:{self.name}:{source.port}").start()
        open_inputs = len(self.inputs)
        while open_inputs:
            source, zsample = arrived.get()
            if zsample is RAN_DRY:  # all it had is folded: say so, whatever the other inputs bring
                source.acknowledge_all()
                continue
            if zsample is None:
                raise zenoh.ZError("session closed")
            relays[source.port].sample = zsample
            sample = next(streams[source.port])
            if source.ended:
                open_inputs -= 1
            if sample is not None:
                yield sample

    def _samples(self):
        """What the handler gets: the one input's samples (None for one that only moved its state: nothing to
        merge, the fast path), or the inputs' merged."""
        if len(self.inputs) == 1:
            return self._stream(self.inputs[0], before_waiting=self._acknowledge_all)
        return self._arrivals() if self.node.spec.order == "arrival" else self._in_time_order()

    # --- the thread ---------------------------------------------------------------------

    def _main(self) -> None:
        try:
            self._work()
        finally:
            self.ended.set()

    def _work(self) -> None:
        operator = self.operator
        try:
            self._set_up(operator)
        except Exception as error:
            self.fail(Fault(self.name, f"setup failed: {error!r}\n{traceback.format_exc()}"))
            return
        self.ready.set()
        try:
            if self.inputs:
                self._consume()
            else:
                self.go.wait()
                if not self.stop.is_set():
                    operator.run()
        except _Stopped:
            return
        except zenoh.ZError as error:
            if not self.stop.is_set():
                self.fail(Fault(self.name, f"lost its Zenoh session: {error}"))
                return
        except Exception as error:
            self.fail(Fault(self.name, f"raised {error!r}\n{traceback.format_exc()}"))
            return
        self._finish()

    def _consume(self) -> None:
        operator, stats = self.operator, self.stats
        clock, stopping, timings = time.perf_counter_ns, self.stop.is_set, stats.keep_timings()
        for sample in self._samples():
            if sample is None:
                continue
            if stopping():
                return  # what is still queued after Ctrl-C is not worked through
            self.current_time = self.watermark = sample.time_ns
            emitted = stats.emitted
            started = clock()
            try:
                operator.on_sample(sample.port, sample)
            except Exception as error:
                failure = error
            else:
                failure = None
            took, call = clock() - started, stats.handled
            stats.handler_ns_total += took
            timings[call & TIMING_SLOTS] = took
            stats.handled = call + 1
            if failure is not None:
                operator = self._after_error(failure, sample)
                failure = None  # it holds this frame (its traceback does): a cycle only the collector would free
            if stats.emitted == emitted:  # a sample that emitted was counted by its emits
                self._since_punctuation += 1
            if self._since_punctuation >= PUNCTUATE_EVERY:
                with self._emitting:
                    self._punctuate()

    def _after_error(self, error: Exception, sample: Sample) -> Operator:
        """Apply the operator's ``on_error`` to a handler that raised ``error``: the operator that handles the next
        sample, or _Stopped once the run is stopping."""
        if self.stop.is_set():  # the run stopped under the handler (its emit met the closed session): no fault
            raise _Stopped from None
        where = f"on input '{sample.port}' key '{sample.key}' at event time {sample.time_ns}"
        policy, most = self.node.spec.on_error, self.node.spec.max_restarts
        restarts = self.operator.counters["restarts"]
        if policy == "skip":
            self.stats.errors += 1
            self._report("error", f"raised {error!r} {where}; skipped (on_error: skip)")
            return self.operator
        trace = "".join(traceback.format_exception(error))
        if policy == "restart" and restarts < most:
            self.stats.errors += 1
            self.log(f"operator '{self.name}': raised {error!r} {where}; skipped, and made anew (restart "
                     f"{restarts + 1} of {most}, on_error: restart)\n{trace}")
            return self._restart()
        spent = f"; no restarts left (max_restarts: {most})" if policy == "restart" else ""
        self.fail(Fault(self.name, f"raised {error!r} {where}{spent}\n{trace}"))
        raise _Stopped from None

    def _set_up(self, operator: Operator) -> None:
        """``operator.setup()``, noting the threads it starts: while one lives, the operator may emit unprompted.
        Threads another operator starts meanwhile may be taken for its own too; that only makes the deadlock
        watch miss a ring through it, never see one that is not there."""
        before = set(threading.enumerate())
        operator.setup()
        self._own_threads |= {thread for thread in set(threading.enumerate()) - before
                              if not thread.name.startswith("flowcore:")}  # the engine's threads emit for no one

    def may_emit_unprompted(self) -> bool:
        """Whether a thread of the operator's own lives, which may emit while its handler's thread waits."""
        return any(thread.is_alive() for thread in self._own_threads)

    def _restart(self) -> Operator:
        """A new instance of the operator, set up, in place of one that raised; its counters carry over and count
        the restart. The old instance is retired (:meth:`Operator.retire`): the operator keeps nothing of its
        state, and threads of its own stop publishing."""
        old, operator = self.operator, self._make_operator()
        operator.counters = old.counters
        with self._emitting:  # what its threads emit from now on goes nowhere (one emit already under way may not)
            old.retire()
        operator.count("restarts")
        self.operator = operator
        try:
            self._set_up(operator)
        except Exception as error:
            self.fail(Fault(self.name, f"setup failed on restart: {error!r}\n{traceback.format_exc()}"))
            raise _Stopped from None
        return operator

    def _finish(self) -> None:
        try:
            self.operator.on_end()
        except Exception as error:
            self.fail(Fault(self.name, f"on_end raised {error!r}\n{traceback.format_exc()}"))
            return
        if not self.stop.is_set():
            with self._emitting:  # after a thread of the operator's own that still emits, never before it
                for port, entry in self._publishers.items():
                    self._put_control(entry, END, self.watermark)
                    self._ended.add(port)  # its end is the last it sends: no watermark after it

    def _report(self, kind: str, message: str) -> None:
        seen = self._faults.get(kind, 0)
        self._faults[kind] = seen + 1
        if seen < REPORT_FIRST:
            self.log(f"operator '{self.name}': {message}")
        elif seen == REPORT_FIRST:
            self.log(f"operator '{self.name}': more {kind} samples; only counting them now")


def _ring(start: Runner, waits: dict[Runner, list[tuple[Runner, str]]]) -> list[tuple[Runner, str]] | None:
    """Round a ring of waits from ``start`` back to it: each operator that waits, with what it waits for; None if
    there is no such ring."""
    path: list[tuple[Runner, str]] = []
    dead_ends: set[Runner] = set()  # followed all the way: no way back to start from them

    def follow(runner: Runner) -> list[tuple[Runner, str]] | None:
        for then, why in waits[runner]:
            path.append((runner, why))
            if then is start or (then not in dead_ends and then not in (waiting for waiting, _ in path)
                                 and follow(then)):
                return path
            path.pop()
        dead_ends.add(runner)
        return None

    return follow(start)


class _Takers:
    """The block inputs that take one output's stream: how far each has taken it, and which have gone (not waited
    for until they speak again: a group started anew). Of an input in another process, from the newest
    acknowledgement it sent (a one-sample ring: what it says is cumulative, and a ring never blocks Zenoh's thread);
    of one in this process (:attr:`inputs`, wired by the runtime), from what the input said last (:attr:`_Input.told`,
    as often as it would have sent it: a producer let go for every sample taken would wake for each), so that no
    other run of the same pipeline on the machine, which says the same on the same keys, can move it."""

    def __init__(self, session: zenoh.Session, presence: str, queues: dict[str, QueueSpec], here: set[str]):
        self.queues = dict(queues)  # operator/port -> its queue
        self.waited = set(queues)  # those waited for
        self.taken = dict.fromkeys(queues, -1)
        self.largest = 0  # the largest payload sent so far, bytes
        self.inputs: dict[str, _Input] = {}  # operator/port -> the input, of the consumers in this process
        remote = [consumer for consumer in queues if consumer.partition("/")[0] not in here]
        self.acks = {consumer: session.declare_subscriber(f"{presence}/taken/{consumer}", zenoh.handlers.RingChannel(1))
                     for consumer in remote}
        self.tokens = {consumer: session.liveliness().declare_subscriber(
            f"{presence}/ready/{consumer.partition('/')[0]}", zenoh.handlers.RingChannel(1)) for consumer in remote}

    def room(self, consumer: str) -> int:
        """How many samples the consumer may have been sent and not yet taken, of payloads the size of the largest."""
        return room(self.queues[consumer], self.largest)

    def room_text(self, consumer: str) -> str:
        """The consumer's room, as the pipeline's author would set it."""
        queue, room = self.queues[consumer], self.room(consumer)
        fewer = f", room for {room} samples of {self.largest} bytes within max_bytes {queue.max_bytes}"
        return f"queue {queue.size}" + (fewer if room < queue.size else "")

    def limit(self, next_seq: int) -> int:
        """The last sequence number every one of them has room for; with some gone, at most a queue past
        ``next_seq``, to listen again for one that comes back."""
        limit = min((self.taken[consumer] + self.room(consumer) for consumer in self.waited), default=UNLIMITED)
        if len(self.waited) == len(self.queues):
            return limit
        return min(limit, next_seq + min(self.room(consumer) for consumer in self.queues))

    def hear(self, next_seq: int) -> int:
        """Read how far those in this process have taken the stream; take in what the others have said since (one
        that speaks is waited for again), and forget those whose operator has gone (its token was deleted: its
        process died or was stopped); the new limit."""
        for consumer, source in self.inputs.items():
            self.taken[consumer] = source.told
        for consumer, acks in self.acks.items():
            if (ack := acks.try_recv()) is not None:  # the newest: it may be of a stream before this
                self.taken[consumer] = int.from_bytes(ack.payload.to_bytes(), "little", signed=True)
                self.waited.add(consumer)
            if (token := self.tokens[consumer].try_recv()) is not None and token.kind == zenoh.SampleKind.DELETE:
                self.waited.discard(consumer)
        return self.limit(next_seq)


def room(queue: QueueSpec, largest: int) -> int:
    """How many samples a block input with ``queue`` holds of payloads up to ``largest`` bytes: its size, fewer when
    they would pass its max_bytes, and at least one (a payload larger than max_bytes goes alone)."""
    return min(queue.size, max(1, queue.max_bytes // largest)) if largest else queue.size


def _taker(operator: str, port: str) -> str:
    """The name of an input in demand: what its producer knows it by, and where it says how far it has taken."""
    return f"{operator}/{port}"


def demand_of(pipeline: Pipeline) -> dict[str, dict[str, QueueSpec]]:
    """Full key -> {``operator/port``: queue} of the ``block`` inputs that take the key, for every key an operator
    of the pipeline publishes: the consumers whose producers wait for room (see the module's Demand)."""
    published = {key for node in pipeline.nodes for key in node.output_keys.values()}
    demand: dict[str, dict[str, QueueSpec]] = {}
    for node in pipeline.nodes:
        if node.spec.queue.policy == "block":
            for port, key in node.input_keys.items():
                if key in published:
                    demand.setdefault(key, {})[_taker(node.name, port)] = node.spec.queue
    return demand


class _Stopped(Exception):
    """An operator failed with on_error: stop; the pipeline is being stopped."""


class Runtime:
    """Runs the operators of one group (or all) of a pipeline until end of stream."""

    def __init__(self, pipeline: Pipeline, groups: list[str] | None = None,
                 log: Callable[[str], None] = lambda line: print(line, file=sys.stderr, flush=True),
                 record_path: str | None = None, rerun: tuple[str, str | None] | None = None):
        """``record_path`` records every key of the pipeline there, in place of its ``record:`` section;
        ``rerun`` (mode, path or URL) sends its Rerun views there, in place of its ``rerun:`` destination."""
        self.pipeline, self.log = pipeline, log
        self.groups = groups or pipeline.groups
        self.stop_event, self.go = threading.Event(), threading.Event()
        self.faults: list[Fault] = []
        self._lock = threading.Lock()
        views = run_views.view_config(pipeline, self.groups, rerun, record_path)
        self.session = bus.open_session(pipeline.spec.zenoh)
        self.recorders: list = []  # taps: the recorder and the views, ready before any operator exists
        self._published = {key for node in self._nodes() for key in node.output_keys.values()}  # handed over here
        self._here = {node.name for node in self._nodes()}
        self._producers = {key: node for node in pipeline.nodes if node.spec.group not in self.groups
                           for key in node.output_keys.values()}  # key -> the other group's operator publishing it
        try:
            if tap := recorder.for_run(pipeline, self.session, self.groups, record_path, self._published, log):
                self.recorders.append(tap)
            if views:
                self.recorders.append(run_views.viewer_for_run(pipeline, self.session, views, self._published, log))
        except Exception:
            for tap in self.recorders:
                tap.close()
            self.session.close()
            raise
        demand = demand_of(pipeline)
        self.runners = [Runner(node, self.session, self.stop_event, self.go, self._fail, log, demand, self._presence,
                               self._published, self._here) for node in self._nodes()]
        self._publisher_of = {key: runner for runner in self.runners for key in runner.node.output_keys.values()}
        self._handed_over = [source for runner in self.runners for source in runner.inputs
                             if isinstance(source.channel, Handoff)]  # the inputs an operator here feeds
        for source in self._handed_over:  # observers before the taps: these wait, the taps do not
            self._publisher_of[source.key].hand_over(source)
        for runner in self.runners:
            for tap in self.recorders:
                runner.observe(tap.local)
        self._tokens: list = []
        self._noticed: set[tuple[str, float]] = set()  # the merges' waits told of (merge, since)

    def _nodes(self) -> list[Node]:
        """The operators this process runs: those of its groups."""
        return [node for node in self.pipeline.nodes if node.spec.group in self.groups]

    def _fail(self, fault: Fault) -> None:
        with self._lock:
            self.faults.append(fault)
        self.log(str(fault))
        self.stop()

    def stop(self) -> None:
        """Stop every operator: sources return, blocked inputs wake, recordings close."""
        if not self.stop_event.is_set():
            self.stop_event.set()
            self.go.set()
            self.session.close()
            for source in self._handed_over:
                source.channel.close()

    def run(self) -> int:
        """Run to the end; return the exit code (0 done, 1 an operator, the recorder or the views failed)."""
        for runner in self.runners:
            runner.thread.start()
        for tap in self.recorders:
            tap.start()
        if not self._wait_ready():
            return self._close()
        self.go.set()
        self._watch(lambda: next((runner.ended for runner in self.runners if not runner.ended.is_set()), None),
                    lambda: {key for runner in self.runners if not runner.ended.is_set()
                             for key in runner.node.input_keys.values()})
        self._wait_consumers()
        self._watch(lambda: next((tap.done for tap in self.recorders if tap.awaiting_ends), None),
                    lambda: set().union(*(tap.awaited for tap in self.recorders if tap.awaiting_ends)))
        return self._close()

    def _watch(self, pending: Callable[[], threading.Event | None], awaited: Callable[[], set[str]]) -> None:
        """Wait until ``pending()`` (an event that will be set) is None: the operators have ended, or the taps.

        In a pipeline split over processes it also fails the run when an operator of another group that publishes
        one of the ``awaited()`` keys goes away before it has ended (its process died or was stopped): that key's
        end of stream would never come, and the run would hang. In one process it only waits on the events, and
        looks every ``STOP_LOOK_S`` whether the run was stopped (Ctrl-C, a fault), so that an operator busy in a
        long handler, or a publisher blocked on a full queue, cannot keep the run from closing."""
        watched = bool(self._tokens and self._producers)
        ended: set[str] = set()
        gone_since: dict[str, float] = {}
        while (event := pending()) is not None and not self.stop_event.is_set():
            if fault := self._deadlock():
                self._fail(fault)
                return
            if event.wait(0.5 if watched else STOP_LOOK_S) or not watched:
                continue
            awaiting = {self._producers[key].name: self._producers[key] for key in awaited() if key in self._producers}
            ended |= self._present("ended") & awaiting.keys()
            now = time.monotonic()
            for name in sorted(awaiting.keys() - ended - self._present("ready")):
                if now - gone_since.setdefault(name, now) >= GONE_GRACE_S:
                    node = awaiting[name]
                    keys = sorted(key for key in awaited() if self._producers.get(key) is node)
                    self._fail(Fault(name, f"went away before the end of stream of {', '.join(keys)} (its process "
                                           f"died or was stopped); this group's run stops: start group "
                                           f"{node.spec.group} and this one again (`flow run {self.pipeline.path} "
                                           f"--group {node.spec.group}`)"))
                    return

    def _deadlock(self) -> Fault | None:
        """Operators of this process that have waited on each other in a ring for DEADLOCK_S: an input that blocks
        on the operator publishing it, an output held back by a block input that does not take, round to the first.
        None can go on. It happens when an operator emits more than a merge's queue on one output before it tells
        another output the merge takes, however indirectly, that it has passed their time. When the producer runs
        in another group, which this process cannot look into, a merge that has blocked for STALL_NOTICE_S on it
        while holding the next sample of another of its outputs is told of once."""
        now = time.monotonic()
        waits = {runner: self._waits_of(runner, now) for runner in self.runners}
        for runner in sorted(self.runners, key=lambda runner: len(runner.inputs) < 2):  # told from a merge
            if ring := _ring(runner, waits):
                merge = next((waiting for waiting, _ in ring if len(waiting.inputs) > 1), runner)
                return Fault(merge.name, "; ".join(why for _, why in ring) + (
                    ": each waits on the next, so none can go on. An operator that emits more than a merge's queue "
                    "on one output before it tells another, which the merge takes too, that it has passed their time "
                    "does this; give the merge a queue that holds the burst " + UNDO_A_BURST))
        self._notice_stalls(now)
        return None

    def _waits_of(self, runner: Runner, now: float) -> list[tuple[Runner, str]]:
        """The operators of this process that ``runner`` has waited on for DEADLOCK_S, each with what it waits for."""
        waits = []
        if (awaiting := runner.awaiting) and now - awaiting[1] >= DEADLOCK_S:
            source = awaiting[0]
            if (producer := self._publisher_of.get(source.key)) and not producer.may_emit_unprompted():
                waits.append((producer, f"'{runner.name}' waits for input '{source.port}' (key {source.key}) from "
                                        f"'{producer.name}'"))
        if (held := runner.held_back) and now - held[1] >= DEADLOCK_S:
            entry, takers = held[0], held[0][6]
            for consumer in self.runners:
                for source in consumer.inputs:
                    taker = source.taker
                    if taker in takers.waited and takers.taken[taker] + takers.room(taker) < entry[1]:
                        waits.append((consumer, f"'{runner.name}' waits for '{consumer.name}' to take more of "
                                                f"{source.key} (input '{source.port}', {takers.room_text(taker)})"))
        return waits

    def _notice_stalls(self, now: float) -> None:
        """Tell of a merge blocked for STALL_NOTICE_S on an operator of another group that also feeds the input
        holding its next sample (once a wait)."""
        for merge in self.runners:
            if (awaiting := merge.awaiting) is None or now - awaiting[1] < STALL_NOTICE_S:
                continue
            waited, since = awaiting
            if (node := self._producers.get(waited.key)) is None or (merge.name, since) in self._noticed:
                continue
            for source in merge.inputs:
                if source.head is not None and source.key in node.output_keys.values():
                    self._noticed.add((merge.name, since))
                    self.log(f"operator '{merge.name}': has waited {now - since:.0f} s for input '{waited.port}' (key "
                             f"{waited.key}) to pass event time {source.head.time_ns}; '{node.name}' (group "
                             f"{node.spec.group}) publishes it and input '{source.port}''s key {source.key}. If "
                             f"'{node.name}' emits more on {source.key} than the queue holds ({self._holds(merge)}) "
                             f"before it tells {waited.key} it has passed their time, the two wait on each other; "
                             f"give '{merge.name}' a queue that holds them " + UNDO_A_BURST)
                    break

    @staticmethod
    def _holds(runner: Runner) -> str:
        """What the runner's queue holds, as the pipeline's author would set it."""
        queue = runner.node.spec.queue
        return f"{queue.size} samples" + (f", or {queue.max_bytes} bytes of them" if queue.policy == "block" else "")

    def _wait_ready(self) -> bool:
        """Wait until every operator, in this process and in the other groups, can take samples."""
        while pending := [runner for runner in self.runners if not runner.ready.wait(0.05)]:
            if self.stop_event.is_set() or not any(runner.thread.is_alive() for runner in pending):
                return False
        everyone = {node.name for node in self.pipeline.nodes}
        if self._here == everyone:
            return True
        liveliness = self.session.liveliness()
        self._tokens = [liveliness.declare_token(f"{self._presence}/ready/{name}") for name in self._here]
        last_notice = time.monotonic()
        while not self.stop_event.is_set():
            missing = everyone - self._present("ready") - self._here - self._heard_from()
            if not missing or not any(runner.thread.is_alive() for runner in self.runners):
                return True  # all here; or the others came and went, and this group has already run to its end
            if time.monotonic() - last_notice > 5:
                groups = sorted({n.spec.group for n in self.pipeline.nodes if n.name in missing})
                self.log(f"waiting for operators {', '.join(sorted(missing))}: start them with "
                         + " and ".join(f"`flow run {self.pipeline.path} --group {g}`" for g in groups))
                last_notice = time.monotonic()
            time.sleep(0.1)
        return False

    def _wait_consumers(self) -> None:
        """Once this group's operators have ended, say so (an "ended" token each) and wait until the operators of
        other groups that take this group's keys have ended too (or their process has gone). Closing the session
        sooner could drop samples, and the end of stream, still on their way."""
        if not self._tokens or self.stop_event.is_set():
            return  # the whole pipeline runs in this process, or the run is stopping (its session is closed)
        liveliness = self.session.liveliness()
        self._tokens += [liveliness.declare_token(f"{self._presence}/ended/{runner.name}") for runner in self.runners]
        consumers = {node.name for node in self.pipeline.nodes if node.spec.group not in self.groups
                     and self._published & set(node.input_keys.values())}
        last_notice = time.monotonic()
        while consumers and not self.stop_event.is_set():
            consumers = (consumers - self._present("ended")) & self._present("ready")
            if not consumers:
                return
            if time.monotonic() - last_notice > 5:
                self.log(f"waiting for operators {', '.join(sorted(consumers))} of other groups to take the end "
                         "of stream of this group's keys (Ctrl-C stops)")
                last_notice = time.monotonic()
            time.sleep(0.1)

    def _heard_from(self) -> set[str]:
        """The operators of other groups whose samples have reached an operator here: they were up, even if their
        token has not been seen (or has gone since; then :meth:`_watch` finds them gone)."""
        return {self._producers[source.key].name for runner in self.runners for source in runner.inputs
                if source.last_seq >= 0 and source.key in self._producers}

    @property
    def _presence(self) -> str:
        """The liveliness key prefix of the pipeline's operators' tokens: ``ready/NAME`` from when the operator can
        take samples until its process closes its session, ``ended/NAME`` once it has ended."""
        return f"@flowcore/{self.pipeline.spec.namespace or '_'}/{self.pipeline.spec.name}"

    def _present(self, state: str) -> set[str]:
        """The operators (of any group) whose ``state`` token (ready, ended) is up now; none once the run has
        stopped (its session is closed)."""
        try:
            replies = self.session.liveliness().get(f"{self._presence}/{state}/*", timeout=0.5)
            return {str(reply.ok.key_expr).rsplit("/", 1)[-1] for reply in replies if reply.ok is not None}
        except zenoh.ZError:
            return set()

    def _close(self) -> int:
        self.stop()
        deadline = time.monotonic() + CLOSE_WAIT_S
        for runner in self.runners:  # one busy in a long handler is left behind (a daemon thread)
            runner.thread.join(max(0.0, deadline - time.monotonic()))
        for tap in self.recorders:
            tap.close()
        return 1 if self.faults or any(tap.failure for tap in self.recorders) else 0

    def summary(self) -> str:
        """A table per operator: samples in and out, drops, invalid, errors, handler time."""
        rows = [("operator", "type", "in", "out", "dropped", "invalid", "errors", "mean us", "p99 us", "counters")]
        for runner in self.runners:
            s = runner.stats
            counters = ", ".join(f"{k}={v}" for k, v in sorted(runner.operator.counters.items()))
            rows.append((runner.name, runner.node.spec.type, str(s.received), str(s.emitted), str(s.dropped),
                         str(s.invalid), str(s.errors), f"{s.mean_us():.1f}", f"{s.p99_us():.1f}", counters))
        widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
        table = "\n".join("  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in rows)
        return "\n".join([table] + [tap.report() for tap in self.recorders])


@contextmanager
def stopped_by_signals(stop: Callable[[], None]):
    """Within the block, Ctrl-C and SIGTERM call ``stop`` (in the main thread; elsewhere nothing changes)."""
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for signum in (signal.SIGINT, signal.SIGTERM):
            previous[signum] = signal.signal(signum, lambda *_: stop())
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def run_pipeline(pipeline: Pipeline, groups: list[str] | None = None, summary: bool = True,
                 record_path: str | None = None, rerun: tuple[str, str | None] | None = None) -> int:
    """Run ``pipeline`` in this process with Ctrl-C and SIGTERM stopping it cleanly."""
    runtime = Runtime(pipeline, groups, record_path=record_path, rerun=rerun)
    with stopped_by_signals(runtime.stop):
        code = runtime.run()
    if summary:
        print(runtime.summary(), file=sys.stderr, flush=True)
    return code
