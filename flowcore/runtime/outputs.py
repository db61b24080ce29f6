"""Outputs: what an operator emits, published on Zenoh, handed to the consumers of its own process, punctuated with
watermarks, held within the credit of its block consumers (:mod:`flowcore.runtime.credit`), and ended."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable

import zenoh

from flowcore import bus, messages
from flowcore.pipeline import Node
from flowcore.runtime.credit import LOOK_AGAIN_S, UNLIMITED, Consumers
from flowcore.runtime.inputs import Input, Inputs
from flowcore.runtime.loops import Loop
from flowcore.runtime.stats import Reports, Stats
from flowcore.wire import DATA, END, HEADER, NEVER, NPY_MEDIA, WATERMARK

_pack = HEADER.pack  # bound once: an emit packs a header for every sample

if TYPE_CHECKING:
    from flowcore.runtime.context import RunContext

PUNCTUATE_EVERY = 16  # samples emitted (or handled, emitting none) between watermarks on idle outputs
CHECK_FIRST = 64  # an output's first samples are validated on every emit
CHECK_EVERY = 16  # later, one in this many: validating costs more than encoding (docs/pipelines.md, Faults)


class InvalidEmit(messages.InvalidPayload):
    """An operator emitted a payload its output's message type refuses: raised from its emit, into its handler,
    whose ``on_error`` applies (as to any error it raises), so the producer is named, not only its consumers'
    ``invalid`` count."""


class Output:
    """One output port: its publisher and what it has sent."""

    __slots__ = (
        "port",
        "key",
        "publisher",
        "next_seq",
        "busy",
        "observers",
        "type",
        "encode",
        "read",
        "checks_all",
        "limit",
        "consumers",
        "largest",
        "loop",
        "heard",
        "hearing",
    )

    def __init__(
        self,
        port: str,
        key: str,
        publisher: zenoh.Publisher,
        message_type: messages.MessageType,
        consumers: Consumers | None,
        loop: Loop | None,
    ):
        """``message_type``: what its payloads are, encoded and validated as its consumers validate them; ``loop``:
        the loop state its samples go round and come back to, if they do."""
        self.port, self.key, self.publisher, self.consumers, self.loop = port, key, publisher, consumers, loop
        self.type, self.read = message_type, message_type.read
        # a JSON type that keeps the base encoding: the module's function, one Python call less a sample
        plain = getattr(message_type.encode, "__func__", None) is messages.MessageType.encode
        self.encode = messages.encode if plain else message_type.encode
        self.checks_all = message_type.media_type == NPY_MEDIA  # a Tensor's check reads its header only: a few us
        self.next_seq = 0  # the sequence number of the next sample, watermark or end
        self.busy = False  # it sent a sample since the last punctuation
        self.observers: tuple[Callable[[bytes, bytes], None], ...] = ()  # handed each (header, payload) first
        self.limit = consumers.limit(0) if consumers else UNLIMITED  # the last sequence number it has credit for
        self.largest = 0 if consumers else UNLIMITED  # the largest payload so far (never larger, without consumers)
        if consumers:
            consumers.on_change = self.look_at_credit
        # whether a Zenoh subscriber matches its key, so that a data sample put on Zenoh reaches someone: the
        # status now, then each change as Zenoh's routing makes it (in a ring, no Python thread of Zenoh's)
        self.hearing = publisher.declare_matching_listener(zenoh.handlers.RingChannel(1))
        self.heard = publisher.matching_status.matching  # (matching_status itself is always truthy)

    def look_at_credit(self) -> None:
        """(any thread) Make the next send look at its consumers' credit: one came or went."""
        self.limit = -1


@dataclass(frozen=True)
class Hold:
    """An output held back by consumers without credit for its next sample, since a ``time.monotonic()``."""

    output: Output
    since: float


class Outputs:
    """An operator's outputs, and its emit (:meth:`emit`)."""

    def __init__(
        self, context: RunContext, node: Node, inputs: Inputs, loop: Loop | None, stats: Stats, report: Reports
    ):
        """``inputs``: the operator's (its emit looks whether their thread waits); ``loop``: its loop state, when
        some of its outputs go round a loop."""
        self.name, self.stop, self.inputs, self.stats, self.loop, self.report = (
            node.name,
            context.stop,
            inputs,
            stats,
            loop,
            report,
        )
        self.declared = node.output_types
        self.outputs: dict[str, Output] = {}
        for port, key in node.output_keys.items():
            consumers = Consumers(context, key) if context.credit.get(key) else None
            publisher = context.session.declare_publisher(
                key, encoding=bus.encoding(node.output_types[port]), congestion_control=zenoh.CongestionControl.BLOCK
            )
            self.outputs[port] = Output(
                port,
                key,
                publisher,
                messages.get(node.output_types[port]),
                consumers,
                loop if port in node.loop_outputs else None,
            )
        self.keys = node.output_keys
        taken = [zenoh.KeyExpr(key) for other in context.pipeline.nodes for key in other.input_keys.values()]
        self.consumed = {
            port for port, key in self.keys.items() if any(k.intersects(zenoh.KeyExpr(key)) for k in taken)
        }
        self.is_source = not node.input_keys  # a source's own time is its watermark
        self.current_time = 0  # the event time of the sample being handled: an emit's default
        self.watermark = NEVER  # how far the operator has got: no emit of its will be earlier
        self.since_punctuation = 0
        self.lock = threading.Lock()  # an operator may emit from a thread of its own (a wall-clock simulation)
        self.ended: set[str] = set()  # the ports that have sent their end of stream
        self.ends: dict[str, tuple[Output, bytes]] = {}  # key -> its output and the header of the end of stream sent
        self.ended_at: float | None = None  # when (time.monotonic()) the ends of stream went
        self.held_back: Hold | None = None
        self.own_threads: set[threading.Thread] = set()  # threads the operator started, or that emitted for it
        self.handler_thread: int | None = None  # the ident of the thread that runs the operator's handlers

    def emit(self, port: str, data: Any, time_ns: int | None = None) -> None:
        """Publish ``data`` on ``port`` at event time ``time_ns`` (that of the sample being handled by default). For
        an operator on a loop, a handler's emit earlier than the sample it handles is refused and counted, so the loop
        stays in event-time order (:mod:`flowcore.runtime.loops`)."""
        if (
            time_ns is not None
            and self.loop is not None
            and time_ns < self.watermark
            and threading.get_ident() == self.handler_thread
        ):
            self._refuse_late(port, time_ns)
            return
        output = self.outputs.get(port)
        if output is None:
            if port in self.declared:
                return  # declared but not wired in this pipeline
            raise self._no_port(port)
        if self.stop.is_set():
            return
        if self.inputs.awaiting is not None:  # its handler's thread waits: this is a thread of the operator's own
            self.own_threads.add(threading.current_thread())
        if time_ns is None:
            time_ns = self.current_time
        payload = data if isinstance(data, bytes) else output.encode(data)
        if output.checks_all or (seq := output.next_seq) < CHECK_FIRST or not seq % CHECK_EVERY:
            try:
                output.read(payload)  # its consumers' own validator: what they would refuse, refused at its source
            except ValueError as error:
                raise InvalidEmit(f"output '{port}' key '{output.key}': {output.type.why(error)}; not sent") from None
        lock = self.lock
        lock.acquire()  # not `with`: a lock's __exit__ takes its arguments as a tuple (docs/performance.md)
        try:
            if len(payload) > output.largest:
                self._grown(output, len(payload))
            seq = output.next_seq
            if seq > output.limit and not self._await_credit(output, time_ns):
                return
            source = self.is_source
            header = _pack(DATA, time_ns, seq, time_ns if source else self.watermark)
            for observe in output.observers:  # the operators of this process that take it first: they wait for it
                observe(header, payload)
            try:
                if (status := output.hearing.try_recv()) is not None:
                    output.heard = status.matching
                if output.heard:  # a put that no subscriber matches reaches no one, and costs a few times this look
                    output.publisher.put(payload, attachment=header)
            except zenoh.ZError:
                if self.stop.is_set():  # the run stopped since the look above, closing the session: no fault
                    return
                raise
            output.next_seq, output.busy = seq + 1, True
            if output.loop is not None:  # under the lock, once sent: what the loop waits to have answered
                output.loop.sent(time_ns)
            self.stats.emitted += 1
            if source:
                self.watermark = time_ns
            self.since_punctuation += 1  # a burst on one output must not leave a merge waiting on an idle one
            if self.since_punctuation >= PUNCTUATE_EVERY:
                self.punctuate()
        finally:
            lock.release()

    def taken(self, port: str) -> bool:
        """(the operator's :meth:`~flowcore.operator.Operator.wanted`) Whether a sample emitted on ``port`` now reaches
        anyone: an operator of the pipeline takes its key (in this process or another), an observer here is handed
        it (a tap: the recorder, a view), or a Zenoh subscriber matches its key; false for a declared port that is
        not wired. For now only: a subscriber may come or go."""
        output = self.outputs.get(port)
        if output is None:
            if port in self.declared:
                return False
            raise self._no_port(port)
        if output.observers or port in self.consumed:
            return True
        with self.lock:  # as in emit, which reads the same ring: its latest status wins
            if (status := output.hearing.try_recv()) is not None:
                output.heard = status.matching
            return output.heard

    def _no_port(self, port: str) -> KeyError:
        """The error for a port the operator does not declare, with the ones it does."""
        return KeyError(
            f"operator '{self.name}' has no output port '{port}'; its outputs: {', '.join(self.declared) or 'none'}"
        )

    def _refuse_late(self, port: str, time_ns: int) -> None:
        """Count and say an emit of an operator on a loop earlier than the sample its handler handles."""
        self.loop.late_emits += 1
        self.report(
            "late emit",
            f"output '{port}': an emit at event time {time_ns}, earlier than the sample it "
            f"handles (event time {self.watermark}); refused and counted. An operator on a "
            f"loop emits at or after the time of what it handles, so the loop stays in order",
        )

    def observe(self, observers: dict[str, Callable[[bytes, bytes], None]]) -> None:
        """Also hand what this operator publishes on these keys (header, payload) to their observers, before it
        goes to Zenoh: an input of this process (a Handoff) or an in-process tap then costs an append a sample
        instead of taking each one back from Zenoh."""
        for port, key in self.keys.items():
            if key in observers:
                self.outputs[port].observers += (observers[key],)

    def hand_over(self, source: Input) -> None:
        """Feed ``source``, an input of this process, through its handoff; if it is a block input, let it give its
        credit by what it acknowledged last (:attr:`Input.acknowledged`)."""
        self.observe({source.key: source.channel.put})
        output = next(self.outputs[port] for port, key in self.keys.items() if key == source.key)
        if output.consumers is not None:
            output.consumers.in_process(source)

    def punctuate(self) -> None:
        """Every PUNCTUATE_EVERY samples handled or emitted, tell idle outputs how far this operator has got (under
        the emit lock)."""
        self.since_punctuation = 0
        for output in self.outputs.values():
            if not output.busy and self.watermark != NEVER:
                self._put_control(output, WATERMARK, self.watermark)
            output.busy = False

    def end(self) -> None:
        """Send every output's end of stream, the last it sends (after a thread of the operator's own that still
        emits, never before it)."""
        with self.lock:
            self.ended_at = time.monotonic()
            for port, output in self.outputs.items():
                if header := self._put_control(output, END, self.watermark):
                    self.ends[output.key] = output, header
                self.ended.add(port)

    def end_again(self, keys: set[str]) -> None:
        """Send again, as they went, the ends of stream sent on ``keys``: for a consumer that subscribed only after
        they went, a group started anew (:meth:`~flowcore.runtime.presence.Presence.wait_consumers`). An input
        takes the first end of stream it gets; the recorder and other consumers see the same sequence number again,
        which is no loss. Its credit tokens' changes are taken in first, as a send would: the consumer came back,
        having missed what went while it was away."""
        with self.lock:
            for key in keys & self.ends.keys():
                output, header = self.ends[key]
                if output.consumers is not None:
                    output.consumers.refresh(output.next_seq - 1)  # as the end of stream, sent as next_seq - 1, did
                try:
                    output.publisher.put(b"", attachment=header)
                except zenoh.ZError:
                    if not self.stop.is_set():
                        raise

    def _put_control(self, output: Output, kind: int, time_ns: int) -> bytes | None:
        """Send a watermark or an end of stream on ``output`` (once it has the credit); the header sent, or None
        where none went (the run stopped)."""
        seq = output.next_seq
        if seq > output.limit and not self._await_credit(output, time_ns):
            return None
        header = HEADER.pack(kind, time_ns, seq, time_ns)
        for observe in output.observers:  # the recorder counts gaps in sequence numbers as losses: it sees these too
            observe(header, b"")
        try:
            output.publisher.put(b"", attachment=header)
        except zenoh.ZError:
            if not self.stop.is_set():  # as in emit: a stopped run's closed session ends it quietly
                raise
            return None
        output.next_seq = seq + 1
        return header

    def _grown(self, output: Output, size: int) -> None:
        """An output is about to send a payload of ``size`` bytes, larger than any before: its block consumers may
        now hold fewer samples (:func:`~flowcore.runtime.credit.credit_window`)."""
        output.largest = output.consumers.largest = size
        output.limit = output.consumers.limit(output.next_seq)

    def _await_credit(self, output: Output, time_ns: int) -> bool:
        """Wait until every block input that takes this output has credit for its next sample, of event time
        ``time_ns``, telling the other outputs meanwhile how far the operator has got (:meth:`_tell`); False if the
        run stopped first. Only the emitting thread looks, so what the inputs acknowledge is polled, not called
        back: a callback would run on a Python thread of Zenoh's, fighting the emitting thread for the interpreter
        lock."""
        consumers, delay, untold = output.consumers, LOOK_AGAIN_S[0], None
        watermark = min(self.watermark, time_ns)
        try:
            while not self.stop.is_set():
                try:
                    if (limit := consumers.refresh(output.next_seq)) >= output.next_seq:
                        output.limit = limit
                        return True
                    if untold is None:  # held back, not only out of date: only now are the others worth a look
                        self.held_back = Hold(output, time.monotonic())
                        untold = [
                            other
                            for port, other in self.outputs.items()
                            if other is not output and port not in self.ended
                        ]
                    if untold and watermark != NEVER:
                        untold = self._tell(untold, watermark)
                except zenoh.ZError:  # the run stopped while it looked: its session is closed
                    if self.stop.is_set():
                        return False
                    raise
                time.sleep(delay)
                delay = min(2 * delay, LOOK_AGAIN_S[1])
            return False
        finally:
            self.held_back = None

    def _tell(self, outputs: list[Output], watermark: int) -> list[Output]:
        """While an output is held back, tell these other outputs, each once it has credit, that this operator emits
        nothing on them before ``watermark``; those that have no credit yet. A merge that takes the held output and
        one of these may wait for it to pass the held samples, and the next punctuation (PUNCTUATE_EVERY samples)
        may be further off than the held output has credit for (large samples). The watermark is the held sample's
        time where that is earlier than the operator's: a handler may stamp what it emits earlier than its input (a
        simulation catching up to it), in time order across its outputs."""
        untold = []
        for output in outputs:
            if output.next_seq > output.limit:  # no credit when it last looked: look again (one without would wait)
                output.limit = output.consumers.refresh(output.next_seq)
            if output.next_seq <= output.limit:
                self._put_control(output, WATERMARK, watermark)
            else:
                untold.append(output)
        return untold
