"""The watchdog: operators of this process that wait on each other in a ring, so that none can go on, fail the run;
a merge that waits long on another group, and a handler stuck in one call, are reported."""

from __future__ import annotations

import time
from dataclasses import dataclass

from flowcore.pipeline import Node
from flowcore.runtime.inputs import Wait
from flowcore.runtime.runner import Runner
from flowcore.runtime.stats import Fault
from flowcore.wire import NEVER

DEADLOCK_S = 1.0  # how long operators must have waited on each other in a ring before the run fails
STALL_NOTICE_S = 10.0  # how long a merge may wait on an operator of another group that feeds two of its inputs, unsaid
STUCK_NOTICE_S = 5.0  # how long one handler call (on_sample, on_end) may run before it is named
UNDO_A_BURST = (
    "(queue: {size: N}, or {size: N, max_bytes: B} for large samples), or order: arrival if event-time "
    "order does not matter"
)  # ends what a deadlock of a burst says
LOOP_WITHOUT_DELAY = (
    "A loop must always have a sample on its way: whatever takes an output of event time t emits "
    "later than t (a plant's step), and the producer of a feedback input emits before the first "
    "output it answers (an initial state: the mujoco operator's initial_state: true)"
)


@dataclass(frozen=True)
class Waiting:
    """One operator of this process waiting on another: ``waiter`` on ``on``, ``why`` in words; ``feedback``: for
    a feedback input (a loop with no sample on its way)."""

    waiter: Runner
    on: Runner
    why: str
    feedback: bool = False


@dataclass(frozen=True)
class Progress:
    """How far an operator's handler has got, by its counts: a handler stuck in one call changes neither."""

    handled: int
    received: int


@dataclass(frozen=True)
class Seen:
    """An operator's progress as the watchdog saw it, and since when (``time.monotonic()``)."""

    progress: Progress
    since: float


class Watchdog:
    """Looks at what the operators of this process wait on (:meth:`deadlock`)."""

    def __init__(self, runners: list[Runner], producers: dict[str, Node], log):
        """``producers``: key -> the operator of another group that publishes it."""
        self.runners, self.producers, self.log = runners, producers, log
        self.publisher_of = {key: runner for runner in runners for key in runner.node.output_keys.values()}
        self.noticed: set[Wait] = set()  # the merges' waits reported
        self._seen: dict[Runner, Seen] = {}
        self._stuck_said: dict[Runner, Progress] = {}  # the call whose length was said, by its progress

    def deadlock(self) -> Fault | None:
        """Operators of this process that have waited on each other in a ring for DEADLOCK_S: an input that blocks
        on the operator publishing it, an output held back by a block input that does not take, round to the first.
        None can go on. It happens when an operator emits more than a merge's queue on one output before it tells
        another output the merge takes, however indirectly, that it has passed their time; or when a loop has no
        sample on its way. When the producer runs in another group, which this process cannot look into, a merge
        that has blocked for STALL_NOTICE_S on it while holding the next sample of another of its outputs, or on a
        feedback input, is reported once."""
        now = time.monotonic()
        waits = {runner: self._waits_of(runner, now) for runner in self.runners}
        for runner in sorted(self.runners, key=lambda runner: len(runner.inputs.inputs) < 2):  # reported from a merge
            if ring := _ring(runner, waits):
                merge = next((wait.waiter for wait in ring if len(wait.waiter.inputs.inputs) > 1), runner)
                says = "; ".join(wait.why for wait in ring) + ": each waits on the next, so none can go on. "
                if any(wait.feedback for wait in ring):
                    return Fault(merge.name, says + LOOP_WITHOUT_DELAY)
                return Fault(
                    merge.name,
                    says
                    + (
                        "An operator that emits more than a merge's queue on one output before it tells another, which "
                        "the merge takes too, that it has passed their time does this; give the merge a queue that holds "
                        "the burst " + UNDO_A_BURST
                    ),
                )
        self._notice_stalls(now)
        self._notice_stuck(now)
        for shared in dict.fromkeys(runner.shared for runner in self.runners if runner.shared):
            shared.notice_hold(now, self.log)
        return None

    def _waits_of(self, runner: Runner, now: float) -> list[Waiting]:
        """What ``runner`` has waited on for DEADLOCK_S: operators of this process."""
        waits = []
        if runner.shared and (behind := runner.shared.held_up(runner, now)):  # another's handler holds its thread
            waits.append(behind)
        if (awaiting := runner.inputs.awaiting) and now - awaiting.since >= DEADLOCK_S:
            source = awaiting.input
            if (producer := self.publisher_of.get(source.key)) and not producer.may_emit_unprompted():
                if source.feedback:
                    why = f"'{runner.name}' waits for {_answer(runner, source, producer.name)}"
                else:
                    why = f"'{runner.name}' waits for input '{source.port}' (key {source.key}) from '{producer.name}'"
                waits.append(Waiting(runner, producer, why, source.feedback))
        if (held := runner.outputs.held_back) and now - held.since >= DEADLOCK_S:
            output, consumers = held.output, held.output.consumers
            for consumer in self.runners:
                for source in consumer.inputs.inputs:
                    if consumers.out_of_credit(source.consumer, output.next_seq):
                        why = (
                            f"'{runner.name}' waits for '{consumer.name}' to take more of {source.key} (input "
                            f"'{source.port}', {consumers.window_text(source.consumer)})"
                        )
                        waits.append(Waiting(runner, consumer, why))
        return waits

    def _notice_stuck(self, now: float) -> None:
        """Name, once a call, an operator (on a thread of its own) whose handler has run one call for STUCK_NOTICE_S:
        it has handled and received nothing more meanwhile, and it waits neither for input nor for credit. Watched
        from outside, by its counts: the handler's own path costs nothing for it."""
        for runner in self.runners:
            if (
                runner.shared
                or not runner.inputs.inputs
                or not runner.ready.is_set()
                or runner.ended.is_set()
                or (runner.inputs.awaiting is not None or runner.outputs.held_back is not None)
            ):
                self._seen.pop(runner, None)
                continue
            progress = Progress(runner.stats.handled, runner.stats.received)
            seen = self._seen.get(runner)
            if seen is None or seen.progress != progress:
                self._seen[runner] = Seen(progress, now)
                continue
            if now - seen.since < STUCK_NOTICE_S or self._stuck_said.get(runner) == progress:
                continue
            self._stuck_said[runner] = progress
            ended = all(source.ended for source in runner.inputs.inputs)
            what = "on_end" if ended else f"on_sample (the sample at event time {runner.outputs.current_time})"
            self.log(
                f"operator '{runner.name}': in {what} for {now - seen.since:.0f} s; a handler that blocks holds up "
                f"its operator and those it feeds (Ctrl-C stops the run)"
            )

    def _notice_stalls(self, now: float) -> None:
        """Tell of a merge blocked for STALL_NOTICE_S on an operator of another group that also feeds the input
        holding its next sample (once a wait)."""
        for merge in self.runners:
            if (awaiting := merge.inputs.awaiting) is None or now - awaiting.since < STALL_NOTICE_S:
                continue
            waited, since = awaiting.input, awaiting.since
            if (node := self.producers.get(waited.key)) is None or awaiting in self.noticed:
                continue
            if waited.feedback:  # a loop split over groups: this process cannot see the other side wait
                self.noticed.add(awaiting)
                self.log(
                    f"operator '{merge.name}': has waited {now - since:.0f} s for "
                    f"{_answer(merge, waited, node.name)}, in group {node.spec.group}. {LOOP_WITHOUT_DELAY}"
                )
                continue
            for source in merge.inputs.inputs:
                if source.head is not None and source.key in node.output_keys.values():
                    self.noticed.add(awaiting)
                    self.log(
                        f"operator '{merge.name}': has waited {now - since:.0f} s for input '{waited.port}' (key "
                        f"{waited.key}) to pass event time {source.head.time_ns}; '{node.name}' (group "
                        f"{node.spec.group}) publishes it and input '{source.port}''s key {source.key}. If "
                        f"'{node.name}' emits more on {source.key} than the queue holds ({_holds(merge)}) "
                        f"before it tells {waited.key} it has passed their time, the two wait on each other; "
                        f"give '{merge.name}' a queue that holds them " + UNDO_A_BURST
                    )
                    break


def _answer(runner: Runner, source, producer: str) -> str:
    """What an operator waits for on a feedback input, in words."""
    what = (
        "its first sample (the operator has sent nothing yet)"
        if runner.loop.last_output == NEVER
        else f"the answer to its last output (event time {runner.loop.last_output})"
    )
    return f"feedback input '{source.port}' (key {source.key}) from '{producer}' to bring {what}"


def _holds(runner: Runner) -> str:
    """What the runner's queue holds, as the pipeline's author would set it."""
    queue = runner.node.spec.queue
    return f"{queue.size} samples" + (f", or {queue.max_bytes} bytes of them" if queue.policy == "block" else "")


def _ring(start: Runner, waits: dict[Runner, list[Waiting]]) -> list[Waiting] | None:
    """Round a ring of waits from ``start`` back to it, each operator's wait on the next; None if there is no such
    ring."""
    path: list[Waiting] = []
    dead_ends: set[Runner] = set()  # followed all the way: no way back to start from them

    def follow(runner: Runner) -> list[Waiting] | None:
        for wait in waits[runner]:
            path.append(wait)
            then = wait.on
            if then is start or (
                then not in dead_ends and all(then is not seen.waiter for seen in path) and follow(then)
            ):
                return path
            path.pop()
        dead_ends.add(runner)
        return None

    return follow(start)
