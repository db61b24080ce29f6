"""Merging: the one stream of samples an operator's handler gets from its inputs (:func:`samples`).

One input gives its samples as they come. Several are merged by event time (``order: event_time``, the default,
:func:`by_event_time`), ties broken by port order: an input's watermark is the latest time it is known to have passed
(its last sample, or a watermark punctuation that a producer sends on an output it has left idle for a while, so a
merge never waits on a producer that is blocked behind it), and the merge takes the earliest head once every other
input has a head or a watermark past it. Feedback inputs take part in that merge by the loop's rule
(:mod:`flowcore.runtime.loops`). ``order: arrival`` takes them as they come (:func:`by_arrival`), for live sensors,
where waiting for a silent input would stall. Each input's own samples come from :meth:`Inputs.stream
<flowcore.runtime.inputs.Inputs.stream>`, which folds them into its state.
"""

from __future__ import annotations

import queue
import threading

import zenoh

from flowcore.runtime.inputs import PARKED, Input, Inputs
from flowcore.wire import END, header_of

RAN_DRY = object()  # what an arrival merge's reader hands over when its input has nothing queued


def samples(inputs: Inputs):
    """What the handler gets: the one input's samples (None for one that only moved its state: nothing to
    merge, the fast path), or the inputs' merged."""
    if len(inputs.inputs) == 1:
        return inputs.stream(inputs.inputs[0], before_waiting=acknowledging(inputs))
    if inputs.order == "arrival":
        return by_arrival_in_turn(inputs) if inputs.shared else by_arrival(inputs)
    return by_event_time(inputs)


def acknowledging(inputs: Inputs):
    """What the operator does before it waits for input: acknowledge what it has taken, if any of its inputs gives
    credit (:meth:`Inputs.acknowledge_all`); None if none does."""
    return inputs.acknowledge_all if any(source.gives_credit for source in inputs.inputs) else None


def by_event_time(inputs: Inputs):
    """The inputs' samples merged by event time: the earliest head that no input can still undercut, pulling
    as needed. A feedback input that has answered everything the operator sent round its loop cannot undercut
    any head, and is not pulled (it would wait for an output the operator has yet to make); once the other
    inputs have ended, its samples later than their end are dropped and counted (:mod:`flowcore.runtime.loops`)."""
    sources, loop = inputs.inputs, inputs.loop
    numbered = tuple(enumerate(sources))
    driving = [source for source in sources if not source.feedback]
    before_waiting = acknowledging(inputs)
    streams = {source.port: inputs.stream(source, before_waiting=before_waiting) for source in sources}
    end = None  # once the inputs that drive the loop have all ended: the latest of their ends
    while True:
        best, best_index, best_time = None, -1, 0
        for index, source in numbered:
            if (head := source.head) is not None and (best is None or head.time_ns < best_time):
                best, best_index, best_time = source, index, head.time_ns
        lagging = None  # of the inputs that could still undercut, the one furthest behind
        for index, source in numbered:
            if source.head is not None or source.ended:
                continue
            watermark = source.watermark
            if best is not None and (watermark > best_time or (watermark == best_time and index > best_index)):
                continue  # it has passed the best head
            if source.feedback and watermark > loop.last_output:
                continue  # the loop has settled: what comes next on it answers an output still to be made
            if lagging is None or watermark < lagging.watermark:
                lagging = source
        if lagging is not None:  # pulling another would wait on a producer blocked on this one's full queue
            lagging.head = sample = next(streams[lagging.port])
            if sample is PARKED:  # on a shared thread, nothing queued for it yet
                lagging.head = None
                yield PARKED
                continue
            if lagging.ended and end is None and driving and all(source.ended for source in driving):
                end = max(source.watermark for source in driving)  # the last of them ended: their watermarks stay
            if sample is not None and lagging.feedback and not loop.answers(sample.time_ns):
                lagging.head = None
                loop.early_feedback += 1
                inputs.report(
                    "early feedback",
                    f"feedback input '{lagging.port}' key '{lagging.key}': a sample "
                    f"at event time {sample.time_ns}, no later than the oldest output still waiting for "
                    f"its answer (event time {loop.pending[0][0]}); refused and counted. A loop's delay must "
                    f"be positive, one answer to each output: whatever takes an output of event time t "
                    f"emits one sample later than t (a plant's step)",
                )
            continue
        if best is None:
            return
        sample, best.head = best.head, None
        if best.feedback and end is not None and sample.time_ns > end:
            loop.after_end += 1  # after the end of what drives the loop
            continue
        yield sample


def by_arrival(inputs: Inputs):
    """The inputs' samples as they arrive: each input has a reader thread that takes its samples from its
    channel, and this thread folds them (:meth:`Inputs.stream`, through a :class:`Relay`), in the order they came. It ends when the inputs that
    are not feedback have ended; what is still coming back round a loop then is not taken."""
    arrived: queue.SimpleQueue = queue.SimpleQueue()

    def read(source: Input) -> None:
        channel = source.channel
        try:
            while True:  # CPython 3.11 specialises a function entered once only at unconditional jumps back
                if (zsample := channel.try_recv()) is None:
                    arrived.put((source, RAN_DRY))  # this input's producer may be waiting for its credit
                    zsample = channel.recv()
                arrived.put((source, zsample))
                if (zsample[0] if type(zsample) is tuple else header_of(zsample))[0] == END:
                    return
        except zenoh.ZError:
            arrived.put((source, None))

    relays = {source.port: Relay() for source in inputs.inputs}
    streams = {source.port: inputs.stream(source, relays[source.port]) for source in inputs.inputs}
    for source in inputs.inputs:
        threading.Thread(target=read, args=(source,), daemon=True, name=f"flowcore:{inputs.name}:{source.port}").start()
    open_inputs, loop = sum(not source.feedback for source in inputs.inputs), inputs.loop
    while open_inputs:
        source, zsample = arrived.get()
        if zsample is RAN_DRY:  # all it had is folded: say so, whatever the other inputs bring
            source.acknowledge_all()
            continue
        if zsample is None:
            raise zenoh.ZError("session closed")
        relays[source.port].sample = zsample
        sample = next(streams[source.port])
        if source.ended and not source.feedback:
            open_inputs -= 1
        if sample is not None:
            if source.feedback:
                loop.answers(sample.time_ns)  # live, the loop's delay is the wall clock's: only its round trip
            yield sample


def by_arrival_in_turn(inputs: Inputs):
    """:func:`by_arrival` on a shared thread: the inputs' samples in the order they were queued for it (each
    input's channel notes its sample in :attr:`Inputs.arrivals`), with no reader threads. It ends when the inputs that
    are not feedback have ended; what is still coming back round a loop then is not taken."""
    arrivals, loop = inputs.arrivals, inputs.loop
    streams = {source.port: inputs.stream(source) for source in inputs.inputs}
    open_inputs = sum(not source.feedback for source in inputs.inputs)
    while open_inputs:
        if not arrivals:
            inputs.acknowledge_all()
            inputs.parked_on, inputs.parked_input = arrivals, None
            yield PARKED
            continue
        source = arrivals.popleft()
        sample = next(streams[source.port])
        if sample is PARKED:  # a drop_oldest channel dropped the sample this arrival noted
            continue
        if source.ended and not source.feedback:
            open_inputs -= 1
        if sample is not None:
            if source.feedback:
                loop.answers(sample.time_ns)
            yield sample


class Relay:
    """An input's channel in an arrival merge: the one sample its reader thread has just taken from the input's
    own channel, for the merge's thread to fold at once."""

    __slots__ = ("sample",)

    def __init__(self):
        self.sample = None

    def try_recv(self):
        sample, self.sample = self.sample, None
        return sample
