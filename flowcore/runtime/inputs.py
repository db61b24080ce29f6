"""Inputs: an operator's input ports, each sample folded into its port's state (watermark, end, sequence,
credit) and checked (its type, its producer) as it comes; :mod:`flowcore.runtime.merge` merges the ports' samples
into the one stream the handler gets.

An input's channel is a Zenoh subscriber (a bounded FifoChannel for ``block``, a RingChannel for ``drop_oldest``:
the newest win, gaps in sequence numbers count the drops), or a :class:`~flowcore.runtime.handoff.Handoff` from an
operator of the same process. What is queued is taken with ``try_recv``, which keeps the GIL; with nothing queued
the operator's thread blocks in ``recv``.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import InitVar, dataclass, field
from typing import TYPE_CHECKING, Any, Callable

import zenoh

from flowcore import messages
from flowcore.producers import Stream
from flowcore.runtime.credit import ACKNOWLEDGEMENTS_PER_QUEUE, UNLIMITED
from flowcore.runtime.stats import Fault, Reports, Stats
from flowcore.wire import (
    DATA,
    END,
    HEADER,
    HEADER_SIZE,
    NEVER,
    WATERMARK,
    Sample,
    header_of,
    received,
    samples_lost,
)

if TYPE_CHECKING:
    from flowcore.pipeline import Node
    from flowcore.runtime.context import RunContext
    from flowcore.runtime.loops import Loop

PARKED = object()
"""What an operator's samples give on a shared thread (:mod:`flowcore.runtime.shared_thread`) where it would block
for input: its thread runs another operator meanwhile, and asks again once :attr:`Inputs.parked_on` holds a sample."""


@dataclass(slots=True, eq=False)
class Input(Stream):
    """The state of one input port: its channel, watermark, end, what it has acknowledged and, in a merge, its head
    sample.

    ``consumer``: its name in credit, ``operator/port``; ``type_name``: its message type's; ``feedback``: it closes a
    loop; ``gives_credit``: a block input whose producer is an operator of the pipeline, which waits for its
    acknowledgements; ``acknowledgements``: where they go when that producer runs in another process (one in this one
    reads :attr:`acknowledged`); ``queue_size``: its queue's, a quarter of which it acknowledges at a time."""

    port: str
    key: str
    consumer: str
    type_name: InitVar[str]
    channel: Any
    feedback: bool
    gives_credit: bool
    acknowledgements: zenoh.Publisher | None
    queue_size: InitVar[int]
    type: messages.MessageType = field(init=False)
    head: Sample | None = field(default=None, init=False)
    watermark: int = field(default=NEVER, init=False)
    ended: bool = field(default=False, init=False)
    last_seq: int = field(default=-1, init=False)
    joins_late: bool = field(default=False, init=False)
    """Its operator rejoins a running stream (its group was started anew): what came before its first sample is no
    drop of its, but its producer's to count as missed (:meth:`~flowcore.runtime.credit.Consumers.missed_text`)."""
    invalid_sent: int = field(default=0, init=False)
    """Invalid samples that the pipeline's operator publishing its key sent."""
    acknowledged: int = field(default=-1, init=False)
    """The sequence number it acknowledged last."""
    acknowledge_every: int = field(init=False)
    acknowledge_at: int = field(init=False)
    declare: Callable[[], Any] | None = field(default=None, init=False)
    """Of an input from Zenoh in a group started anew: what declares its subscriber and gives its channel, once its
    operator is set up (:meth:`Inputs.subscribe`); None once done, and for any other input."""

    def __post_init__(self, type_name: str, queue_size: int) -> None:
        self.type = messages.get(type_name)
        self.acknowledge_every = max(1, queue_size // ACKNOWLEDGEMENTS_PER_QUEUE)
        self.acknowledge_at = self.acknowledge_every - 1 if self.gives_credit else UNLIMITED

    def acknowledge(self, seq: int | None = None) -> None:
        """Tell the producer the sequence number taken last (or ``seq``): it may send a queue's worth past it."""
        self.acknowledged = self.last_seq if seq is None else seq
        if self.acknowledgements is not None:
            self.acknowledgements.put(self.acknowledged.to_bytes(8, "little", signed=True))
        self.acknowledge_at = self.last_seq + self.acknowledge_every

    def acknowledge_all(self) -> None:
        """Tell the producer of what has been taken since the last acknowledgement, if anything."""
        if self.gives_credit and self.last_seq > self.acknowledged:
            self.acknowledge()

    def release(self) -> None:
        """Its operator has ended: its producer waits for it no longer (a loop's producer may still be sending)."""
        if self.gives_credit and not self.ended:
            self.acknowledge(UNLIMITED)


class EndFirst:
    """The channel of an input of a group started anew whose stream ended while its operator was set up, before
    it subscribed: the ends of stream that a watch of the key kept meanwhile (:func:`subscribe_with_end_kept`), in
    the order they came, then what the subscriber gets."""

    __slots__ = ("_ends", "_subscriber")

    def __init__(self, ends: deque, subscriber: zenoh.Subscriber):
        self._ends, self._subscriber = ends, subscriber

    def try_recv(self) -> zenoh.Sample | None:
        return self._ends.popleft() if self._ends else self._subscriber.try_recv()

    def recv(self) -> zenoh.Sample:
        return self._ends.popleft() if self._ends else self._subscriber.recv()


def subscribe_with_end_kept(session: zenoh.Session, key: str, declare: Callable[[], zenoh.Subscriber]):
    """For an input of a group started anew, whose subscriber ``declare`` makes only once its operator is set up
    (:meth:`Inputs.subscribe`): a watch of ``key`` from now until then, which keeps an end of stream sent
    meanwhile (its producer ended during the setup; thrown away, the input would wait for it for ever), and what
    makes the input's channel then: the subscriber, after that end if one came (:class:`EndFirst`)."""
    ends: deque = deque()
    watch = session.declare_subscriber(key, lambda zsample: header_of(zsample)[0] == END and ends.append(zsample))

    def subscribe() -> Any:
        subscriber = declare()  # then the watch goes: no end falls between the two
        watch.undeclare()
        return EndFirst(ends, subscriber) if ends else subscriber

    return subscribe


@dataclass(frozen=True)
class Wait:
    """An operator's thread blocked on an input, since a ``time.monotonic()``."""

    input: Input
    since: float


class Inputs:
    """An operator's inputs: each one's samples as they come (:meth:`stream`), folded into its state, and what its
    thread waits on; :func:`flowcore.runtime.merge.samples` makes of them the stream its handler gets."""

    def __init__(
        self, context: RunContext, node: Node, inputs: list[Input], loop: Loop | None, stats: Stats, report: Reports
    ):
        """``inputs``: one per input port of ``node``, in its order; ``loop``: the operator's loop state, when it has
        feedback inputs."""
        self.context, self.name, self.inputs, self.order = context, node.name, inputs, node.spec.order
        self.loop, self.stats, self.report = loop, stats, report
        self.awaiting: Wait | None = None  # the input the operator's thread blocks on
        self.shared = False  # its thread runs other operators too: where it would block, it gives PARKED instead
        self.parked_on: Any = None  # on a shared thread: what has to hold a sample before it can go on
        self.parked_input: Input | None = None  # and the input it waits on, if one (not for an arrival merge)
        self.arrivals: deque | None = (
            None  # an arrival merge on a shared thread: its inputs, in the order they got a sample
        )

    def acknowledge_all(self) -> None:
        """Before this operator blocks for input, tell each producer how far it has taken: one held back by what
        it has taken goes on. Without it, a producer with credit for fewer samples than the inputs' quarter queue
        between acknowledgements (large ones), or a merge's producer feeding the input that does not lag, would
        wait on this operator as it waits on them. (An arrival merge says it for each input that runs dry, since
        the others may never let it block.)"""
        for source in self.inputs:
            source.acknowledge_all()

    def subscribe(self) -> None:
        """In a group started anew, once its operator is set up and before its ready token goes up: declare the
        Zenoh subscribers of its inputs (:attr:`Input.declare`). Until the token is back its producers do not wait
        for it and count what they send meanwhile as missed; a subscriber declared before a long setup filled its
        queue during it and lost the rest on its side too, which the input then counted again as its drops. An end of
        stream sent during the setup is kept for the input (:func:`subscribe_with_end_kept`)."""
        for source in self.inputs:
            if source.declare is not None:
                source.channel, source.declare = source.declare(), None

    def release(self) -> None:
        """The operator has ended: no producer waits for its inputs any more."""
        for source in self.inputs:
            source.release()

    def stream(self, source: Input, channel: Any = None, before_waiting: Callable[[], None] | None = None):
        """The input's samples as its channel (or ``channel``: an arrival merge's relay) gives them, each folded
        into the input's state (its watermark, its end): a Sample for each that carries data, None for one that only
        moves the state. A channel gives Zenoh samples or handed-over (header, payload). What is queued is taken
        without giving up the GIL; with nothing queued it calls ``before_waiting`` and blocks, giving it up. Each
        input has one such generator, which folds every sample in one frame with its names looked up once
        (docs/performance.md)."""
        stats, read, key, port, unpack = self.stats, source.type.read, source.key, source.port, HEADER.unpack
        new_sample = object.__new__
        try_recv = (channel or source.channel).try_recv
        while True:
            zsample = try_recv()
            if zsample is None:
                if before_waiting is not None:
                    before_waiting()
                if self.shared:  # its thread runs another operator meanwhile, and resumes this one to look again
                    self.parked_on, self.parked_input = source.channel.queued, source
                    yield PARKED
                    continue
                zsample = self._wait_for(source)
            last, sample = source.last_seq, None
            if type(zsample) is tuple:  # handed over by an operator of this process: always our header
                header, payload = zsample
                kind, time_ns, seq, producer_watermark = unpack(header)
            else:
                payload = zsample.payload.to_bytes()
                attachment = zsample.attachment  # our header, read here: received() is two calls for each sample
                header = attachment.to_bytes() if attachment is not None else b""
                if len(header) == HEADER_SIZE:
                    kind, time_ns, seq, producer_watermark = unpack(header)
                else:  # a plain Zenoh client's
                    kind, time_ns, seq, producer_watermark = received(zsample, last + 1)
                if seq > UNLIMITED:  # no producer numbers so far, and no input could acknowledge it (a signed int64)
                    stats.received += kind == DATA
                    self._invalid(
                        source,
                        time_ns,
                        f"a header with sequence number {seq}, past any a producer gives "
                        f"(at most {UNLIMITED}): someone else's; left out of the sequence",
                    )
                    yield None
                    continue
                if (
                    seq != last + 1
                    or source.checking
                    or ((stamp := zsample.timestamp) is not None and stamp.get_id() != source.producer_id)
                ) and self._foreign(source, zsample):  # Stream.theirs, inlined: a call less on every sample
                    yield None
                    continue
            if seq > last + 1 and not (last < 0 and source.joins_late):  # its producer counts what it missed
                stats.dropped += samples_lost(last, seq)
            source.last_seq = seq
            if seq >= source.acknowledge_at or (seq <= last and source.acknowledgements):  # its group started anew
                source.acknowledge()
            if kind == DATA:
                stats.received += 1
                if time_ns > source.watermark:
                    source.watermark = time_ns
                try:
                    data = read(payload)
                except ValueError as error:  # what the type's reader raises
                    self._invalid(source, time_ns, source.type.why(error) + self._sent_by(source, zsample))
                else:  # Sample(...) without its __init__: CPython 3.11 calls a class's Python __init__ unspecialised
                    sample = new_sample(Sample)
                    sample.key = key
                    sample.port = port
                    sample.time_ns = time_ns
                    sample.data = data
                    sample.payload = payload
            elif kind == WATERMARK or kind == END:
                source.watermark = max(source.watermark, producer_watermark)
                source.ended = kind == END
            else:  # a 25-byte attachment of someone else's, or a newer flowcore's kind
                self._invalid(source, time_ns, f"a header of kind {kind}, which is none of data, watermark, end")
            yield sample
            if source.ended:
                return

    def _foreign(self, source: Input, zsample: zenoh.Sample) -> bool:
        """Whether a sample out of sequence (or the first, or one another session stamped) comes from another run
        than the one whose samples the input takes (:meth:`~flowcore.producers.Stream.other_run`): another run of
        the pipeline, or another program, that publishes its key. Such samples are left out and counted apart, not
        taken for drops; the first of each other run's is said."""
        run = source.other_run(zsample, self.context.run_of)
        if run is None:
            return False
        self.stats.foreign += 1
        if source.foreign[run] == 1:
            self.report(
                "foreign",
                f"input '{source.port}' key '{source.key}' receives samples from two producers: "
                f"{source.producer[1]}, whose stream it takes, and {run[1]}; the second's are left "
                f"out and counted apart, not as drops. Two runs share the key: give one "
                f"another namespace (flow run --namespace NAME)",
            )
        return True

    def _sent_by(self, source: Input, zsample: Any) -> str:
        """Who sent an invalid sample, in words, when it is the operator of the pipeline that publishes its key (a
        sample handed over in this process, or one of its process's Zenoh session); counted. A plain client's is
        nobody's fault here."""
        sender = self.context.senders.get(source.key)
        if sender is None or not (
            type(zsample) is tuple
            or (zsample.timestamp is not None and str(zsample.timestamp.get_id()) == source.producer_zid)
        ):
            return ""
        source.invalid_sent += 1
        if sender[1] == "stop" and source.invalid_sent == 1:  # its on_error, as at its emit (which checks some)
            self.context.fail(
                Fault(
                    self.name,
                    f"input '{source.port}' key '{source.key}' got what its type refuses from {sender[0]}, "
                    f"whose on_error: stop stops the run",
                )
            )
        return f"; sent by {sender[0]}, which emitted what its type refuses"

    def _invalid(self, source: Input, time_ns: int, why: str) -> None:
        self.stats.invalid += 1
        self.report(
            "invalid",
            f"input '{source.port}' key '{source.key}' at event time {time_ns}: {why}; sample counted and skipped",
        )

    def _wait_for(self, source: Input) -> zenoh.Sample:
        """Block for the input's next sample, saying meanwhile what this operator waits on (the watchdog looks for
        operators that wait on each other)."""
        self.awaiting = Wait(source, time.monotonic())
        try:
            return source.channel.recv()
        finally:
            self.awaiting = None
