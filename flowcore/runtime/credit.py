"""Credit (flow control): how far a producer may run ahead of the ``block`` inputs that take its output.

A ``block`` input whose key an operator of the pipeline publishes acknowledges how far it has taken the stream: the
producer's sequence number, every quarter queue and whenever its operator is about to block for input. Between
processes it says so on a ``@flowcore/.../taken/OPERATOR/PORT`` key that wildcard subscribers do not see; a producer
in the input's own process reads it from the input. The producer sends at most a queue's worth past what every such
input has acknowledged (without credit, Zenoh's buffers between two processes let it run thousands of samples
ahead). A queue's worth is its ``size``, or fewer samples when they are large: no more than the input's
``max_bytes`` over the largest payload sent so far (its credit window, :func:`credit_window`), so a queue of camera frames holds 64 MiB, not
4096 frames. The channel then never fills, so Zenoh's receiving thread never blocks on it (a full bounded channel
wakes that thread for every sample taken out of it). Zenoh's own backpressure still bounds what plain Zenoh
publishers send.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable

import zenoh

from flowcore.pipeline import Pipeline, QueueSpec

if TYPE_CHECKING:
    from flowcore.runtime.context import RunContext
    from flowcore.runtime.inputs import Input

UNLIMITED = (1 << 63) - 1  # the sequence limit of an output no block input of the pipeline takes
ACKNOWLEDGEMENTS_PER_QUEUE = 4  # how often a block input acknowledges what it has taken: every quarter queue
"""Every operator about to block also acknowledges, for every input (an arrival merge, for each input that runs
dry): its producers then have exactly a queue's credit, as a full FIFO channel gave them. With only the quarterly
acknowledgements they could be held back with up to a quarter queue less waiting, and the watermark a producer gave
an output that emitted lately can be two punctuations old: a merge of a busy and a sparse output of one producer,
with the smallest queue, waited on it for ever."""
LOOK_AGAIN_S = (5e-5, 1e-3)  # a producer without credit looks again after 50 us, then twice as long, up to 1 ms


@dataclass(eq=False)
class Consumer:
    """One block input that takes an output's stream, as its producer sees it."""

    name: str
    """Its name in credit, ``operator/port``."""
    queue: QueueSpec
    taken: int = -1
    """The sequence number it acknowledged last."""
    waited: bool = True
    """Whether the producer waits for it (not while it is gone: a group started anew)."""
    missed: int = 0
    """At most how many samples were sent while it was gone, over the times it came back."""
    gone_after: int | None = None
    """While it is gone: what it had acknowledged when it went."""
    input: Input | None = None
    """Of a consumer in this process (wired by the runtime): the input, which the producer reads."""
    acknowledgements: zenoh.Subscriber | None = None
    """Of a consumer in another process: the newest acknowledgement it sent (a one-sample ring)."""
    token: zenoh.Subscriber | None = None
    """And its operator's liveliness token, which says whether it is there. Zenoh tells of the key, not of each token
    on it: the first put, and the deletion of the last one; a second process's token on the key while the first
    one's is up is neither, so it is not told apart from the first. No group is started anew so: `flow run` refuses
    to start a group while it meets an earlier process's tokens of that group (:mod:`~flowcore.runtime.runs`), and
    the supervisor starts one anew once the old process has exited, which ends its tokens at once (its links
    close; no lease to wait)."""
    token_changes: deque = field(default_factory=deque)
    """Every change of that token not yet read, in order: appended by Zenoh's thread, taken by the producer's. All of
    them, not the newest only: a group gone and started anew between two of the producer's looks (one that sends
    seldom) is a deletion and a put, and the deletion says what the consumer that went had not acknowledged."""

    def window(self, largest: int) -> int:
        """How many samples it may have been sent and not yet taken, of payloads of ``largest`` bytes."""
        return credit_window(self.queue, largest)


class Consumers:
    """The block inputs that take one output's stream (a :class:`Consumer` each): how far each has acknowledged it,
    and which have gone (not waited for until their token is back: a group started anew). Of an input in another
    process, from the newest acknowledgement it sent (a one-sample ring: what it says is cumulative, and a ring
    never blocks Zenoh's thread); of one in this process (:meth:`in_process`, wired by the runtime), from what the
    input acknowledged last (:attr:`Input.acknowledged`, as often as it would have sent it: a producer let go for
    every sample taken would wake for each), so that no other run of the same pipeline on the machine, which says
    the same on the same keys, can move it."""

    def __init__(self, context: RunContext, key: str):
        """The consumers of ``key``, a full key that an operator of this process publishes."""
        self.consumers = {name: Consumer(name, queue) for name, queue in context.credit[key].items()}
        self.largest = 0  # the largest payload sent so far, bytes
        self.on_change: Callable[[], None] = lambda: None  # a token came or went: the output looks at credit again
        session, presence_prefix = context.session, context.presence_prefix
        for consumer in self.consumers.values():
            operator = consumer.name.partition("/")[0]
            if operator in context.here:
                continue
            consumer.acknowledgements = session.declare_subscriber(
                f"{presence_prefix}/taken/{consumer.name}", zenoh.handlers.RingChannel(1)
            )
            consumer.token = session.liveliness().declare_subscriber(
                f"{presence_prefix}/ready/{operator}",
                lambda token, consumer=consumer: self._token(consumer, token),
                history=True,  # without, a client of a router could miss a token there before it and then its going
            )
        self._remote = [consumer for consumer in self.consumers.values() if consumer.acknowledgements is not None]

    def in_process(self, source: Input) -> None:
        """Read the credit of ``source``, an input of this process, from the input, if it is one of these."""
        if (consumer := self.consumers.get(source.consumer)) is not None:
            consumer.input = source

    def _token(self, consumer: Consumer, token: zenoh.Sample) -> None:
        """(Zenoh's thread) the consumer's operator came (its group started, or started anew) or went."""
        consumer.token_changes.append(token.kind)
        self.on_change()

    def window(self, consumer: str) -> int:
        """How many samples the consumer may have been sent and not yet taken, of payloads the size of the largest."""
        return self.consumers[consumer].window(self.largest)

    def window_text(self, consumer: str) -> str:
        """The consumer's credit window, as the pipeline's author would set it."""
        queue, window = self.consumers[consumer].queue, self.window(consumer)
        fewer = f", credit for {window} samples of {self.largest} bytes within max_bytes {queue.max_bytes}"
        return f"queue {queue.size}" + (fewer if window < queue.size else "")

    def limit(self, next_seq: int) -> int:
        """The last sequence number every one of them has credit for; with some gone, at most a queue past
        ``next_seq``, to listen again for one that comes back."""
        consumers, largest = self.consumers.values(), self.largest
        limit = min(
            (consumer.taken + consumer.window(largest) for consumer in consumers if consumer.waited), default=UNLIMITED
        )
        if all(consumer.waited for consumer in consumers):
            return limit
        return min(limit, next_seq + min(consumer.window(largest) for consumer in consumers))

    def refresh(self, next_seq: int) -> int:
        """Read how far those in this process have taken the stream; take in what the others have acknowledged since,
        forget those whose operator has gone (its token was deleted: its process died or was stopped) and wait again
        for one whose token is back; the new limit. Every change of a token since the last look counts, in order: one
        gone and back since then missed what it had not acknowledged when it went, and the new one is waited for
        from ``next_seq`` on, not for samples it was never sent. An acknowledgement waits for no one again: one that a
        consumer sent before it died can be read after its token's deletion."""
        for consumer in self.consumers.values():
            if consumer.input is not None:
                consumer.taken = consumer.input.acknowledged
        for consumer in self._remote:
            if (ack := consumer.acknowledgements.try_recv()) is not None:  # the newest: it may be of a stream before
                consumer.taken = int.from_bytes(ack.payload.to_bytes(), "little", signed=True)
            while consumer.token_changes:  # only this thread takes
                if consumer.token_changes.popleft() == zenoh.SampleKind.DELETE:
                    consumer.waited = False
                    if consumer.gone_after is None:
                        consumer.gone_after = consumer.taken
                elif consumer.gone_after is not None:  # back: it takes the stream from here on
                    consumer.missed += max(0, next_seq - 1 - consumer.gone_after)
                    consumer.gone_after = None
                    consumer.taken = max(consumer.taken, next_seq - 1)
                    consumer.waited = True
        return self.limit(next_seq)

    def missed_text(self, key: str, next_seq: int) -> list[str]:
        """What each consumer that went away missed of ``key``'s stream (sent after what it had acknowledged, until
        it came back; to the end, for one still gone), in words; none for those that missed nothing."""
        lines = []
        for name, consumer in sorted(self.consumers.items()):
            gone = consumer.gone_after is not None
            count = consumer.missed + (max(0, next_seq - 1 - consumer.gone_after) if gone else 0)
            if count:
                lines.append(
                    f"'{name}' missed at most {count} samples of {key} while it was gone"
                    + (" (it did not come back)" if gone else "")
                )
        return lines

    def out_of_credit(self, consumer: str, next_seq: int) -> bool:
        """Whether ``consumer`` is one of these, waited for, and has no credit for the sample numbered ``next_seq``."""
        found = self.consumers.get(consumer)
        return found is not None and found.waited and found.taken + found.window(self.largest) < next_seq


def credit_window(queue: QueueSpec, largest: int) -> int:
    """How many samples a block input with ``queue`` holds of payloads up to ``largest`` bytes: its size, fewer when
    they would pass its max_bytes, and at least one (a payload larger than max_bytes goes alone)."""
    return min(queue.size, max(1, queue.max_bytes // largest)) if largest else queue.size


def consumer_name(operator: str, port: str) -> str:
    """The name of an input in credit: what its producer knows it by, and where it acknowledges what it has taken."""
    return f"{operator}/{port}"


def credit_of(pipeline: Pipeline) -> dict[str, dict[str, QueueSpec]]:
    """Full key -> {``operator/port``: queue} of the ``block`` inputs that take the key, for every key an operator
    of the pipeline publishes: the consumers whose producers wait for credit. An input whose producer shares its
    thread (``thread:``) gives none: that producer could not wait for it (:mod:`~flowcore.runtime.shared_thread`)."""
    producers = {key: node for node in pipeline.nodes for key in node.output_keys.values()}
    credit: dict[str, dict[str, QueueSpec]] = {}
    for node in pipeline.nodes:
        if node.spec.queue.policy == "block":
            for port, key in node.input_keys.items():
                if key in producers and not (
                    node.spec.thread is not None and producers[key].spec.thread == node.spec.thread
                ):
                    credit.setdefault(key, {})[consumer_name(node.name, port)] = node.spec.queue
    return credit
