"""The runner: one operator on a thread of its own, from ``setup`` to its end of stream, and its error policy."""

from __future__ import annotations

import os
import select
import signal
import sys
import threading
import time
import traceback
from typing import TYPE_CHECKING, Any, Callable

import zenoh

from flowcore.errors import InputError
from flowcore.operator import Operator
from flowcore.pipeline import Node, allowed_cpu
from flowcore.runtime import merge
from flowcore.runtime.credit import consumer_name
from flowcore.runtime.handoff import Handoff
from flowcore.runtime.inputs import PARKED, Input, Inputs, subscribe_with_end_kept
from flowcore.runtime.loops import Loop
from flowcore.runtime.outputs import PUNCTUATE_EVERY, Outputs
from flowcore.runtime.stats import TIMING_SLOTS, Fault, Reports, Stats

if TYPE_CHECKING:
    from flowcore.runtime.context import RunContext
    from flowcore.runtime.shared_thread import SharedThread


class Stopped(Exception):
    """An operator failed with on_error: stop; the pipeline is being stopped."""


class Runner:
    """Runs one operator on its own thread, or on a thread it shares (:mod:`~flowcore.runtime.shared_thread`)."""

    def __init__(self, context: RunContext, node: Node, shared: SharedThread | None = None):
        """``shared``: the thread it shares with other operators (``thread: NAME``), which then runs it, each input's
        channel a mailbox of that thread's."""
        self.context, self.node, self.name = context, node, node.name
        self.stats = Stats()
        self.report = Reports(self.name, context.log)
        self.loop = Loop() if node.in_loop else None
        self.inputs = Inputs(context, node, inputs_of(context, node, shared), self.loop, self.stats, self.report)
        self.outputs = Outputs(context, node, self.inputs, self.loop, self.stats, self.report)
        self.operator = self._make_operator()
        self._held: list | None = []  # what setup emitted, until the pipeline is subscribed; None after
        self._holding = threading.Lock()
        self.ready = threading.Event()
        self.ended = threading.Event()  # its thread is done, however it ended
        self.thread = threading.Thread(target=self._main, name=f"flowcore:{self.name}", daemon=True)
        self.shared = shared
        if shared is not None:
            shared.enlist(self)

    def _make_operator(self) -> Operator:
        emit = self.outputs.emit
        operator = self.node.cls(
            self.node.params, name=self.name, emit=emit, stop=self.context.stop, wanted=self.outputs.taken
        )
        operator.emit = emit  # the hot path: one Python call per sample less than Operator.emit
        return operator

    def may_emit_unprompted(self) -> bool:
        """Whether a thread of the operator's own lives, which may emit while its handler's thread waits."""
        return any(thread.is_alive() for thread in self.outputs.own_threads)

    def _main(self) -> None:
        self.outputs.handler_thread = threading.get_ident()
        try:
            if (cpu := self.node.spec.cpu) is not None:  # before setup: the threads it starts share the CPU
                try:
                    os.sched_setaffinity(0, {allowed_cpu(cpu)})
                except (OSError, IndexError) as error:
                    self.context.fail(
                        Fault(
                            self.name,
                            f"cannot run on cpu {cpu} ({error}); this process may run on CPUs "
                            f"{sorted(os.sched_getaffinity(0))}: give the index of one, or leave "
                            f"cpu out",
                        )
                    )
                    return
            self._work()
        finally:
            self.ended.set()

    def _work(self) -> None:
        emit = self.set_up()
        if emit is None:
            return
        try:
            self.release(emit)
            if self.inputs.inputs:
                for _ in self.steps():
                    pass
            elif not self.context.stop.is_set():
                self.operator.run()
        except Exception as error:
            if not self.ended_by(error):
                return
        self.finish()

    def set_up(self) -> Callable | None:
        """Set the operator up, holding what it emits until the pipeline is subscribed; then, in a group started
        anew, subscribe its inputs from Zenoh (:meth:`Inputs.subscribe`); then it is ready. Its emit (for
        :meth:`release`), or None when setup failed (the run is failed) or the run stopped meanwhile."""
        operator, emit = self.operator, self.operator.emit
        operator.emit = self._hold_until_go(emit)
        try:
            self._set_up(operator)
        except Exception as error:
            self.context.fail(Fault(self.name, f"setup failed: {_what_raised(error)}"))
            return None
        try:
            self.inputs.subscribe()  # in a group started anew: only now, before its ready token
        except zenoh.ZError as error:  # its session is closed: the run stopped during the setup, or it was lost
            if not self.context.stop.is_set():
                self.context.fail(Fault(self.name, f"lost its Zenoh session during its setup: {error}"))
            return None
        self.ready.set()
        return emit

    def ended_by(self, error: Exception) -> bool:
        """The operator's run ended by ``error``: fail the run for it unless the run is stopping; whether the
        operator still ends as at its end of stream (its ``on_end``), as one whose session closed under it does."""
        if isinstance(error, Stopped):
            return False
        if isinstance(error, zenoh.ZError):
            if not self.context.stop.is_set():
                self.context.fail(Fault(self.name, f"lost its Zenoh session: {error}"))
                return False
            return True
        self.context.fail(_closed_stdout(self.name, error) or Fault(self.name, _what_raised(error)))
        return False

    def steps(self):
        """Handle the operator's samples until its inputs end or the run stops. On its own thread this generator
        gives nothing; on a shared thread it gives PARKED where it would block for input, and None after a handler
        call that left another of its operators to run first (:meth:`SharedThread.goes_on`)."""
        stats, outputs = self.stats, self.outputs
        handle = self.operator.on_sample
        clock, stopping, timings = time.perf_counter_ns, self.context.stop.is_set, stats.keep_timings()
        goes_on = self.shared.goes_on if self.shared is not None else None
        for sample in merge.samples(self.inputs):
            if sample is None:
                continue
            if sample is PARKED:
                yield PARKED
                continue
            if stopping():
                return  # what is still queued after Ctrl-C is not worked through
            outputs.current_time = outputs.watermark = sample.time_ns
            emitted = stats.emitted
            started = clock()
            try:
                handle(sample.port, sample)
            except Exception as error:
                failure = error
            else:
                failure = None
            took, call = clock() - started, stats.handled
            stats.handler_ns_total += took
            timings[call & TIMING_SLOTS] = took
            stats.handled = call + 1
            if failure is not None:
                handle = self._after_error(failure, sample).on_sample
                failure = None  # it holds this frame (its traceback does): a cycle only the collector would free
            if stats.emitted == emitted:  # a sample that emitted was counted by its emits
                outputs.since_punctuation += 1
            if outputs.since_punctuation >= PUNCTUATE_EVERY:
                with outputs.lock:
                    outputs.punctuate()
            if goes_on is not None and not goes_on(self):
                yield None

    def _after_error(self, error: Exception, sample) -> Operator:
        """Apply the operator's ``on_error`` to a handler that raised ``error``: the operator that handles the next
        sample, or Stopped once the run is stopping."""
        if self.context.stop.is_set():  # the run stopped under the handler (its emit met the closed session): no fault
            raise Stopped from None
        if closed := _closed_stdout(self.name, error):
            self.context.fail(closed)
            raise Stopped from None
        where = f"on input '{sample.port}' key '{sample.key}' at event time {sample.time_ns}"
        policy, most = self.node.spec.on_error, self.node.spec.max_restarts
        restarts = self.operator.counters["restarts"]
        if policy == "skip":
            self.stats.errors += 1
            self.report("error", f"raised {error!r} {where}; skipped (on_error: skip)")
            return self.operator
        trace = "".join(traceback.format_exception(error))
        if policy == "restart" and restarts < most:
            self.stats.errors += 1
            self.context.log(
                f"operator '{self.name}': raised {error!r} {where}; skipped, and made anew (restart "
                f"{restarts + 1} of {most}, on_error: restart)\n{trace}"
            )
            return self._restart()
        spent = (
            f"; no restarts left (max_restarts: {most})"
            if policy == "restart"
            else "; the run stops (on_error: stop; `on_error: skip` or `restart` on the operator goes on: "
            "docs/pipelines.md, 'Faults')"
        )
        self.stats.errors += 1
        self.context.fail(Fault(self.name, f"raised {error!r} {where}{spent}\n{trace}"))
        raise Stopped from None

    def _hold_until_go(self, emit: Callable) -> Callable:
        """An emit for setup's time: what the handler's thread emits (a plant's initial state) is held, what a thread
        that setup started emits waits, until every operator of the pipeline is subscribed (:meth:`release`)."""

        def hold(port: str, data, time_ns: int | None = None) -> None:
            if threading.get_ident() != self.outputs.handler_thread:
                self.context.go.wait()
            with self._holding:
                if self._held is not None:
                    self._held.append((port, data, time_ns))
                    return
            emit(port, data, time_ns)

        return hold

    def release(self, emit: Callable) -> None:
        """After setup: a source, or an operator whose setup emitted, waits for the whole pipeline; then what was held
        goes out, in order, before anything the operator's threads emit from now on."""
        if self._held or not self.inputs.inputs:
            self.context.go.wait()
        with self._holding:
            for port, data, time_ns in self._held:
                emit(port, data, time_ns)
            self._held = None
            self.operator.emit = emit

    def _set_up(self, operator: Operator) -> None:
        """``operator.setup()``, noting the threads it starts: while one lives, the operator may emit unprompted.
        What setup, and the threads it starts, emit the first time waits until every operator of the pipeline is
        subscribed (:meth:`_hold_until_go`).
        Threads another operator starts meanwhile may be taken for its own too; that only makes the deadlock
        watch miss a ring through it, never see one that is not there."""
        before = set(threading.enumerate())
        operator.setup()
        self.outputs.own_threads |= {
            thread for thread in set(threading.enumerate()) - before if not thread.name.startswith("flowcore:")
        }  # the engine's emit for no one

    def _restart(self) -> Operator:
        """A new instance of the operator, set up, in place of one that raised; its counters carry over and count
        the restart. The old instance is retired (:meth:`Operator.retire`): the operator keeps nothing of its
        state, and threads of its own stop publishing."""
        old, operator = self.operator, self._make_operator()
        operator.counters = old.counters
        with self.outputs.lock:  # what its threads emit from now on goes nowhere (one emit under way may not)
            old.retire()
        operator.count("restarts")
        self.operator = operator
        try:
            self._set_up(operator)
        except Exception as error:
            self.context.fail(Fault(self.name, f"setup failed on restart: {_what_raised(error)}"))
            raise Stopped from None
        return operator

    def finish(self) -> None:
        if not self.context.stop.is_set():
            self.inputs.release()
        try:
            self.operator.on_end()
        except Exception as error:
            self.context.fail(Fault(self.name, f"on_end raised {error!r}\n{traceback.format_exc()}"))
            return
        if not self.context.stop.is_set():
            self.outputs.end()


def inputs_of(context: RunContext, node: Node, shared: SharedThread | None) -> list[Input]:
    """The inputs of ``node``'s ports, each with its channel: a :class:`~flowcore.runtime.handoff.Handoff` for a key
    an operator of this process publishes (wired by the runtime), a Zenoh subscriber for any other (a bounded
    FifoChannel for ``block``, a RingChannel for ``drop_oldest``), a mailbox of ``shared`` on a shared thread; and,
    for a block input whose producer runs in another process, the publisher of its acknowledgements. In a group
    started anew (``context.rejoin``) a Zenoh subscriber is declared only once the operator is set up
    (:attr:`Input.declare`)."""
    session, queue, local_keys = context.session, node.spec.queue, context.local_keys
    make_channel = zenoh.handlers.FifoChannel if queue.policy == "block" else zenoh.handlers.RingChannel

    def channel(key: str) -> tuple[Any, Callable[[], Any] | None]:
        """The input's channel, and for one from Zenoh what declares its subscriber and gives the channel then."""

        def declare() -> zenoh.Subscriber:
            return session.declare_subscriber(key, make_channel(queue.size))

        if key in local_keys:
            if shared is not None:
                return shared.mailbox(key, queue, True, declare), None
            return Handoff(None if queue.policy == "block" else queue.size), None
        subscribe = subscribe_with_end_kept(session, key, declare) if context.rejoin else declare
        if shared is not None:
            mailbox = shared.mailbox(key, queue, False, subscribe)
            return mailbox, mailbox.listen
        return None, subscribe

    def acknowledgements(consumer: str, key: str) -> zenoh.Publisher | None:
        if key in local_keys:
            return None  # its producer, in this process, reads its credit from the input
        return session.declare_publisher(
            f"{context.presence_prefix}/taken/{consumer}",
            express=True,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )

    inputs = []
    for port, key in node.input_keys.items():
        consumer = consumer_name(node.name, port)
        gives_credit = consumer in context.credit.get(key, {})  # not a drop_oldest input, nor a key published outside
        given, declare = channel(key)
        source = Input(
            port,
            key,
            consumer,
            node.input_types[port],
            given,
            port in node.feedback,
            gives_credit,
            acknowledgements(consumer, key) if gives_credit else None,
            queue.size,
        )
        source.joins_late = context.rejoin  # what came before it joined is no drop of its
        if declare is not None and context.rejoin:
            source.declare = declare
        elif declare is not None:
            source.channel = declare()
        inputs.append(source)
    return inputs


def _what_raised(error: Exception) -> str:
    """A fault's account of ``error``, which an operator raised outside a handler: an :class:`InputError` (what it
    was given cannot be used, a recording that cannot be read among them: bad input, not a bug) by its message, which
    names the file and the fix; any other error, a bug, by its repr and its traceback."""
    if isinstance(error, InputError):
        return str(error)
    return f"raised {error!r}\n{''.join(traceback.format_exception(error))}"


def _closed_stdout(operator: str, error: Exception) -> Fault | None:
    """The end of the run, as SIGPIPE ends a Unix tool, when ``error`` is the broken pipe of a stdout whose reader
    has closed it (``flow run ... | head``); None for any other error, a broken socket's included."""
    if not isinstance(error, BrokenPipeError):
        return None
    try:
        poller = select.poll()
        poller.register(sys.stdout.fileno(), select.POLLOUT)  # a pipe without a reader polls POLLERR
        closed = any(events & select.POLLERR for _, events in poller.poll(0))
    except (OSError, ValueError, AttributeError):  # stdout closed, replaced or not a file
        return None
    return Fault(operator, "its stdout was closed by its reader", signum=signal.SIGPIPE) if closed else None
