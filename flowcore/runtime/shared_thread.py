"""Operators that share a thread (``thread: NAME``): one thread of their process runs all their handlers, one after
another, so a sample from one of them to another is a call on that thread rather than a hand-over between two.

Each operator keeps what it has on a thread of its own: its inputs merged by the same rules (event time, ties by port
order; arrival where ``order: arrival``; a loop's rules, :mod:`flowcore.runtime.loops`), its ``on_error``, restarts,
counts and handler times, and its outputs, which still go to the taps, to operators on other threads and on Zenoh to any
subscriber of their keys. What changes is how an operator waits: where it would block for input, its samples give
:data:`~flowcore.runtime.inputs.PARKED` and the thread runs another of its operators. An emit to an operator on the same
thread appends the sample to that operator's :class:`Mailbox` and returns; the consumer's handler runs after the
producer's has returned, never inside it, so nothing recurses. The thread takes one sample at a time, of the
operator furthest downstream that has one (feedback inputs aside, which close loops): what one handler call emitted
is handled before its producer takes its next sample, so a mailbox holds at most what one call emitted, and a burst
queues rather than growing without bound. A mailbox between two operators of one thread gives no credit (its
producer cannot wait for a consumer that only its own thread runs) and drops nothing; credit and ``drop_oldest``
hold as before for consumers elsewhere.

With every operator parked the thread sleeps until a sample comes: from an operator on another thread of the
process (its emit rings the thread's bell), or from Zenoh (a reader thread moves each sample of an input published
in another process into the input's mailbox, at most a queue of them). The watchdog sees the operators parked on
inputs as waiting on them, as it sees a blocked thread's, and an operator whose handler holds the thread as holding
up the others (:meth:`SharedThread.held_up`, :meth:`SharedThread.notice_hold`).
"""

from __future__ import annotations

import os
import threading
import time
from collections import deque
from queue import SimpleQueue
from typing import TYPE_CHECKING, Callable

import zenoh

from flowcore.pipeline import Node, QueueSpec, allowed_cpu
from flowcore.runtime.handoff import Handoff
from flowcore.runtime.inputs import Wait
from flowcore.runtime.stats import Fault
from flowcore.runtime.watchdog import Waiting
from flowcore.wire import END, header_of

if TYPE_CHECKING:
    from flowcore.runtime.context import RunContext
    from flowcore.runtime.inputs import Input
    from flowcore.runtime.runner import Runner

HOLD_NOTICE_S = 1.0  # how long one handler call may hold a shared thread before the watchdog names it
CLOSED = object()  # what a reader thread queues once its subscriber has closed: the run stopped under it


class Mailbox(Handoff):
    """An input's channel on a shared thread from an operator of this process: the producer appends each sample's
    header and payload, and rings the thread's bell if it sleeps. From an operator of the same thread it is
    unbounded (it holds what one handler call emitted); from one on another thread it is bounded as a
    :class:`~flowcore.runtime.handoff.Handoff` is (credit for ``block``, ``size`` for ``drop_oldest``)."""

    __slots__ = ("_thread", "arrivals", "source", "queued")

    def __init__(self, thread: SharedThread, size: int | None):
        super().__init__(size)
        self._thread = thread
        self.arrivals: deque | None = None  # an arrival merge's: which input got each sample, in order
        self.source: Input | None = None
        self.queued = self._samples  # what is queued for the input: the thread takes it up again once this is not empty

    def put(self, header: bytes, payload: bytes) -> None:
        """Queue one sample (the producer's thread, under its emit lock)."""
        self._samples.append((header, payload))
        if self.arrivals is not None:
            self.arrivals.append(self.source)
        if self._thread.waiting:
            self._thread.wake()

    def close(self) -> None:
        self._closed = True
        self._thread.wake()


class ZenohMailbox:
    """An input's channel on a shared thread for a key published in another process, or outside the pipeline: a
    Zenoh subscriber as an operator of its own would have, whose samples a reader thread moves here, at most
    ``size`` at a time (it waits for room, so Zenoh's channel fills and pushes back as it would). Its subscriber is
    the one ``subscribe`` declares (:meth:`listen`): as the input is made (:func:`~flowcore.runtime.runner.inputs_of`)
    or, in a group started anew, once its operator is set up."""

    __slots__ = ("_thread", "_subscribe", "_subscriber", "_samples", "_room", "arrivals", "source", "queued")

    def __init__(self, thread: SharedThread, subscribe: Callable[[], zenoh.Subscriber], size: int):
        self._thread, self._subscribe = thread, subscribe
        self._subscriber: zenoh.Subscriber | None = None
        self._samples: deque = deque()
        self._room = threading.Semaphore(size)
        self.arrivals: deque | None = None
        self.source: Input | None = None
        self.queued = self._samples  # as a Mailbox's

    def listen(self) -> ZenohMailbox:
        """Declare its subscriber: samples come from now on (before its reader thread starts)."""
        self._subscriber = self._subscribe()
        return self

    def try_recv(self):
        if not self._samples:
            return None
        zsample = self._samples.popleft()
        if zsample is CLOSED:
            raise zenoh.ZError("the run stopped")
        self._room.release()
        return zsample

    def read(self) -> None:
        """(its reader thread) Move the subscriber's samples here until their end of stream or the run's."""
        zsample = None
        while zsample is not CLOSED:
            try:
                zsample = self._subscriber.recv()
            except zenoh.ZError:
                zsample = CLOSED
            else:
                self._room.acquire()
            self._samples.append(zsample)
            if self.arrivals is not None:
                self.arrivals.append(self.source)
            if self._thread.waiting:
                self._thread.wake()
            if zsample is not CLOSED and header_of(zsample)[0] == END:
                return


class SharedThread:
    """One thread of a process named by operators' ``thread:``, and the operators it runs (:meth:`enlist`)."""

    def __init__(self, context: RunContext, name: str, nodes: list[Node]):
        """``nodes``: its operators, in the pipeline's order."""
        self.context, self.name, self.stop = context, name, context.stop
        self.keys = {key for node in nodes for key in node.output_keys.values()}  # what its operators publish
        self.cpu = next((node.spec.cpu for node in nodes if node.spec.cpu is not None), None)
        self.rank = {node.name: index for index, node in enumerate(_downstream_first(nodes))}
        self.members: list[Runner] = []
        self.live: list[Runner] = []  # the members that have not ended, furthest downstream first
        self.readers: list[ZenohMailbox] = []
        self.waiting = False  # it sleeps on its bell: whoever queues a sample for it rings it
        self._bell: SimpleQueue = SimpleQueue()
        self.running: Runner | None = None  # the operator whose handler it runs
        self.calls = 0  # steps taken: the watchdog tells one long call from many by it
        self._seen = (0, 0.0)  # the step the watchdog saw running last, and since when (time.monotonic())
        self._noticed = 0  # the step whose long call was said
        self.thread = threading.Thread(target=self._main, name=f"flowcore:thread:{name}", daemon=True)

    def mailbox(self, key: str, queue: QueueSpec, local_key: bool, subscribe: Callable[[], zenoh.Subscriber]):
        """The channel of an input of ``key`` with ``queue``: from an operator of this process (``local_key``) or,
        through the subscriber ``subscribe`` declares (:meth:`ZenohMailbox.listen`), from Zenoh."""
        if not local_key:
            mailbox = ZenohMailbox(self, subscribe, queue.size)
            self.readers.append(mailbox)
            return mailbox
        bounded = key not in self.keys and queue.policy == "drop_oldest"
        return Mailbox(self, queue.size if bounded else None)

    def enlist(self, runner: Runner) -> None:
        """Run ``runner``'s operator on this thread: its inputs give PARKED where they would block."""
        inputs = runner.inputs
        inputs.shared = True
        if inputs.order == "arrival" and len(inputs.inputs) > 1:
            inputs.arrivals = deque()
        for source in inputs.inputs:
            source.channel.arrivals, source.channel.source = inputs.arrivals, source
        runner.thread = self.thread
        self.members.append(runner)
        self.members.sort(key=lambda member: self.rank[member.name])

    def wake(self) -> None:
        """(any thread) A sample was queued for one of its operators, or the run stopped: look again."""
        self.waiting = False
        self._bell.put(None)

    def held_up(self, runner: Runner, now: float) -> Waiting | None:
        """For the watchdog: the operator whose handler has held this thread for HOLD_NOTICE_S while ``runner`` waits
        behind it, with what that is in words; None if there is none."""
        running, since = self.running, self._running_since(now)
        if running is None or running is runner or now - since < HOLD_NOTICE_S:
            return None
        return Waiting(
            runner, running, f"'{runner.name}' waits on thread '{self.name}' for the handler of '{running.name}'"
        )

    def notice_hold(self, now: float, log: Callable[[str], None]) -> None:
        """Say once of a handler call that has held this thread for HOLD_NOTICE_S which operators it holds up."""
        running, since = self.running, self._running_since(now)
        if running is None or now - since < HOLD_NOTICE_S or self._noticed == self.calls:
            return
        self._noticed = self.calls
        others = ", ".join(f"'{member.name}'" for member in self.members if member is not running)
        log(
            f"operator '{running.name}': its handler has held thread '{self.name}' for {now - since:.1f} s, holding "
            f"up {others}, which run on it too. An operator whose handler blocks or runs long belongs on a thread of "
            f"its own: leave its thread out"
        )

    def _running_since(self, now: float) -> float:
        """(the watchdog's thread) Since when, as far as the watchdog has seen, the step under way has run."""
        if self._seen[0] != self.calls:
            self._seen = (self.calls, now)
        return self._seen[1]

    def _main(self) -> None:
        ident = threading.get_ident()
        for member in self.members:
            member.outputs.handler_thread = ident
        try:
            if self.cpu is not None:  # before setup, as an operator's own thread: the threads it starts share it
                try:
                    os.sched_setaffinity(0, {allowed_cpu(self.cpu)})
                except (OSError, IndexError) as error:
                    self.context.fail(
                        Fault(
                            self.members[0].name,
                            f"thread '{self.name}' cannot run on cpu "
                            f"{self.cpu} ({error}); this process may run on CPUs "
                            f"{sorted(os.sched_getaffinity(0))}: give the index of one, or "
                            f"leave cpu out",
                        )
                    )
                    return
            self._run()
        finally:
            self.running = None
            for member in self.members:
                member.ended.set()

    def _run(self) -> None:
        emits = []
        for member in self.members:
            if (emit := member.set_up()) is None:
                return
            emits.append(emit)
        for reader in self.readers:
            threading.Thread(
                target=reader.read, daemon=True, name=f"flowcore:thread:{self.name}:{reader.source.consumer}"
            ).start()
        live, steps = self.live, {}
        for member, emit in zip(self.members, emits):
            try:
                member.release(emit)
            except Exception as error:
                self._ended(member, error)
                continue
            live.append(member)
            steps[member] = member.steps()
        stopping = self.stop.is_set
        while live:  # an operator that goes on sees the run stop in its steps; one that is parked, here
            for member in live:  # the furthest downstream that can go on
                parked = member.inputs.parked_on
                if parked is None or parked:
                    break
            else:
                if stopping():
                    for member in live:  # as an operator whose blocked input closes: it ends, its on_end runs
                        self._ended(member, None)
                    return
                self._sleep(live)
                continue
            member.inputs.parked_on = None
            self.running, self.calls = member, self.calls + 1
            try:
                next(steps[member])  # PARKED, or None once it has handled a sample and another goes first
            except StopIteration:
                live.remove(member)
                self._ended(member, None)
            except Exception as error:
                live.remove(member)
                self._ended(member, error)
            finally:
                self.running = None

    def goes_on(self, member: Runner) -> bool:
        """(its handler's step, between two samples) Whether ``member``, which has just handled one, is still the one
        to take the next: no operator further downstream can go on. It then takes it at once, as this thread's next
        step, rather than handing the thread back only to be picked again."""
        for other in self.live:
            if other is member:
                self.calls += 1
                return True
            parked = other.inputs.parked_on
            if parked is None or parked:
                return False
        return False

    def _ended(self, member: Runner, error: Exception | None) -> None:
        """``member``'s inputs have ended (``error`` None) or ``error`` ended it: end it as its own thread would."""
        self.running = None
        if error is None or member.ended_by(error):
            member.finish()
        member.ended.set()

    def _sleep(self, live: list[Runner]) -> None:
        """Every operator is parked: wait for a sample to come for one, saying meanwhile what each waits on."""
        since = time.monotonic()
        for member in live:
            if member.inputs.parked_input is not None:
                member.inputs.awaiting = Wait(member.inputs.parked_input, since)
        self.waiting = True
        if not any(member.inputs.parked_on for member in live) and not self.stop.is_set():
            self._bell.get()
        self.waiting = False
        for member in live:
            member.inputs.awaiting = None


def shared_threads(context: RunContext, nodes: list[Node]) -> dict[str, SharedThread]:
    """The shared threads of ``nodes``, the operators this process runs, by name."""
    names = dict.fromkeys(node.spec.thread for node in nodes if node.spec.thread is not None)
    return {name: SharedThread(context, name, [node for node in nodes if node.spec.thread == name]) for name in names}


def _downstream_first(nodes: list[Node]) -> list[Node]:
    """``nodes`` with each after every one it feeds (through inputs that are not feedback), ties in their order."""
    feeds = {
        node.name: [
            other
            for other in nodes
            if other is not node
            and any(
                key in node.output_keys.values() for port, key in other.input_keys.items() if port not in other.feedback
            )
        ]
        for node in nodes
    }
    placed: list[Node] = []

    def place(node: Node, path: set[str]) -> None:
        if node in placed or node.name in path:
            return
        for consumer in feeds[node.name]:
            place(consumer, path | {node.name})
        placed.append(node)

    for node in nodes:
        place(node, set())
    return placed
