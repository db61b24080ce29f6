"""Loops: what an operator on a loop of keys keeps to run it deterministically, and what the summary says of it.

A loop is declared by marking the input that closes it as feedback (``inputs: {state: {key: robot/state, feedback:
true}}``). Two rules make a loop as deterministic as a chain in lockstep:

- an operator on a loop never emits an event time earlier than that of the sample it is handling (an emit that
  does is refused and counted);
- what comes back on a feedback input carries a later time than the output that caused it: the loop's delay is
  positive, as a plant's step is (a feedback sample no later than the oldest output still waiting for its answer is
  refused and counted).

The operator with the feedback input merges its inputs by event time with one change (:mod:`flowcore.runtime.inputs`):
before it takes a sample of its other inputs, it waits until each feedback input has passed the time of its own
last output that goes round the loop (the loop has settled: everything it sent has been answered), rather than the
sample's own time, which the loop could only pass after the operator handled it. A feedback sample waits for the
other inputs' watermarks like any other sample. So the order in which it sees its samples depends on their event
times alone, given the loop's contract: what comes back on a feedback input answers the operator's own outputs, in
order, one sample for the outputs of one event time (a plant's state for a command), from one producer. A producer
that answers with several samples, or on its own clock, would let the loop settle before its last answer is in:
the run would then depend on timing, and the later answers are refused as early. Before its first output a loop
has nothing to settle, and the operator waits for the feedback input's first sample (a plant's initial state)
before it takes any other.

An operator with feedback inputs ends when its other inputs have ended. The feedback samples up to the latest of
their ends are still handled, in order; once the loop has settled, it ends, and the feedback samples that came back
later than that end are dropped and counted: the same run drops the same ones.
"""

from __future__ import annotations

from array import array
from collections import deque
from time import perf_counter_ns

from flowcore.runtime.stats import TIMING_SLOTS, TIMING_WINDOW, percentile
from flowcore.wire import NEVER


class Loop:
    """The loop state of one operator on a loop: the time of its last output that goes round it, the outputs still
    waiting for their answer (for the round-trip times), and what the loop's rules refused."""

    __slots__ = ("last_output", "pending", "round_trips", "answered", "late_emits", "early_feedback", "after_end")

    def __init__(self):
        self.last_output = NEVER  # the latest event time emitted on an output that comes back
        self.pending: deque = deque(maxlen=TIMING_WINDOW)  # (event time, perf_counter ns) of outputs not yet answered
        self.round_trips = array("q", bytes(8 * TIMING_WINDOW))  # ring of the latest round trips, ns
        self.answered = 0  # outputs whose answer has come back
        self.late_emits = 0  # emits refused: earlier than the sample being handled
        self.early_feedback = 0  # feedback samples refused: no later than the output they would answer
        self.after_end = 0  # feedback samples later than the end of the other inputs: dropped

    def sent(self, time_ns: int) -> None:
        """An output that goes round the loop was emitted at event time ``time_ns``."""
        if time_ns > self.last_output:
            self.last_output = time_ns
            self.pending.append((time_ns, perf_counter_ns()))

    def answers(self, time_ns: int) -> bool:
        """Take in a feedback sample of event time ``time_ns``: it answers every output still waiting that is earlier
        than it (each one's round trip is kept). False when outputs wait and it is no later than the oldest: it is
        no answer to them, but a zero-delay echo or a second answer to an output already answered, either of which
        breaks the loop's contract."""
        pending = self.pending
        if not pending:
            return True
        if pending[0][0] >= time_ns:
            return False
        now, trips, answered = perf_counter_ns(), self.round_trips, self.answered
        while pending and pending[0][0] < time_ns:
            trips[answered & TIMING_SLOTS] = now - pending.popleft()[1]
            answered += 1
        self.answered = answered
        return True

    def summary(self, operator: str) -> str | None:
        """The summary's line of this loop, or None when there is nothing to say."""
        parts = []
        if self.answered:
            trips = self.round_trips[: min(self.answered, TIMING_WINDOW)]
            parts.append(
                f"round trip p50 {percentile(trips, 0.5) / 1e3:.1f} us, p99 "
                f"{percentile(trips, 0.99) / 1e3:.1f} us over {self.answered} outputs answered"
            )
        for count, noun, what in (
            (self.late_emits, "emit", "refused, earlier than the sample handled"),
            (self.early_feedback, "feedback sample", "refused, no later than the output it answers"),
            (self.after_end, "feedback sample", "after the end of the other inputs, dropped"),
        ):
            if count:
                parts.append(f"{count} {noun}{'s' * (count != 1)} {what}")
        return f"loop at '{operator}': " + "; ".join(parts) if parts else None
