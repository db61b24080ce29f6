"""The runtime of one process: the operators of its groups started, watched until they have ended, and closed."""

from __future__ import annotations

import json
import signal
import sys
import threading
import time
from contextlib import contextmanager
from typing import Callable

from flowcore import bus, recorder
from flowcore.pipeline import Node, Pipeline
from flowcore.runtime.context import RunContext, senders_of
from flowcore.runtime.credit import credit_of
from flowcore.runtime.handoff import Handoff
from flowcore.runtime.inputs import Input
from flowcore.runtime.presence import Presence, producers_elsewhere
from flowcore.runtime.runner import Runner
from flowcore.runtime.runs import FLOW_RUN, SPAWN_GROUPS, Announcement, RunConflict, new_run_id, presence_prefix
from flowcore.runtime.shared_thread import shared_threads
from flowcore.runtime.stats import Fault, table
from flowcore.runtime.watchdog import Watchdog
from flowcore.viewer import run_views

STOP_LOOK_S = 0.2  # how often a waiting run looks whether it was stopped
PRESENCE_LOOK_S = 0.5  # how often a run split over processes looks whether the other groups' operators are there
CLOSE_WAIT_S = 2.0  # how long a stopped run waits for its operators' threads to return
REFUSED = 2  # the exit code of a refused run: another run of its groups, or of one of its keys, is there
SIGNALLED = 128  # the exit code of a run a signal stopped, less the signal's number (the shell's convention)


class Runtime:
    """Runs the operators of one group (or all) of a pipeline until end of stream.

    A run that records (``record:`` or ``flow run --record``) starts its :mod:`~flowcore.recorder` before any
    operator exists, and ends once the recorder has seen the end of every pipeline key it records and has closed
    the file. The recorder and the Rerun views (:mod:`flowcore.viewer.process`) are taps in processes of their own
    (:mod:`flowcore.tap`), handed the samples published here by their operators and subscribed to the others. A
    run that stops before its sources go (a tap that cannot start, a run refused, Ctrl-C while it waits for its
    operators) records nothing: an earlier recording and .rrd at its paths stay as they were."""

    def __init__(
        self,
        pipeline: Pipeline,
        groups: list[str] | None = None,
        log: Callable[[str], None] = lambda line: print(line, file=sys.stderr, flush=True),
        record_path: str | None = None,
        rerun: tuple[str, str | None] | None = None,
        supervised: bool = False,
        rejoin: bool = False,
        run_id: str | None = None,
        started_by: str = FLOW_RUN,
    ):
        """``record_path`` records every key of the pipeline there, in place of its ``record:`` section;
        ``rerun`` (mode, path or URL) sends its Rerun views there, in place of its ``rerun:`` destination;
        ``supervised``: the groups run under ``flow run --spawn-groups`` (:mod:`~flowcore.runtime.supervisor`);
        ``rejoin``: these groups were started anew there, and take the running streams from where they join;
        ``run_id``: the run these groups belong to (the supervisor's; a run of its own by default); ``started_by``:
        how it was started, for a refusal's advice (:class:`~flowcore.runtime.runs.Announcement`). Before anything
        starts, a run of these groups that another process of the pipeline began earlier refuses this one
        (:class:`~flowcore.runtime.runs.RunConflict`, :mod:`~flowcore.runtime.runs`)."""
        self.pipeline, self.log = pipeline, log
        self.groups = groups or pipeline.groups
        self.stop_event, self.go = threading.Event(), threading.Event()
        self.faults: list[Fault] = []
        self.interrupted: int | None = None  # the signal that stopped the run (SIGPIPE: its stdout was closed)
        self.refused = False  # an earlier run of its groups, or of one of its keys, was seen: it stopped
        self._lock = threading.Lock()
        nodes = self._nodes()
        views = run_views.view_config(pipeline, self.groups, rerun, record_path)
        self.session = bus.open_session(bus.merge(lease(pipeline, self.groups), pipeline.spec.zenoh))
        try:
            started_by = SPAWN_GROUPS if supervised else started_by
            self.announcement = Announcement(
                self.session, pipeline, self.groups, run_id or new_run_id(), "group", started_by
            )
            self.announcement.claim()
        except RunConflict:
            self.session.close()
            raise
        self.context = RunContext(
            pipeline=pipeline,
            session=self.session,
            stop=self.stop_event,
            go=self.go,
            fail=self._fail,
            log=log,
            credit=credit_of(pipeline),
            presence_prefix=presence_prefix(pipeline),
            local_keys=frozenset(key for node in nodes for key in node.output_keys.values()),
            here=frozenset(node.name for node in nodes),
            senders=senders_of(pipeline),
            rejoin=rejoin,
        )
        self.taps = self._open_taps(record_path, views)  # ready before any operator exists
        threads = shared_threads(self.context, nodes)  # those that operators share (thread: NAME)
        self.runners = [Runner(self.context, node, threads.get(node.spec.thread)) for node in nodes]
        self._handed_over = self._wire()
        self.presence = Presence(self.context, self.runners, supervised)
        self.watchdog = Watchdog(self.runners, producers_elsewhere(pipeline, self.groups), log)
        if not supervised:  # the supervisor watches for the run, and stops its groups
            self.announcement.watch(self._conflicted)

    def _open_taps(self, record_path: str | None, views) -> list:
        """The run's taps: its Rerun views and its recorder, each in a process of its own, handed directly what the
        operators here publish. If one cannot start, those started and the session are closed, told nothing of a
        start, so they keep nothing (an earlier recording and .rrd there stay as they were). The views start first:
        refused (no display to spawn on, no viewer at the URL, an .rrd over the run's recording), no recorder is
        started at all."""
        pipeline, context, taps = self.pipeline, self.context, []
        try:
            if views:
                taps.append(
                    run_views.viewer_for_run(
                        pipeline, self.session, views, context.local_keys, context.log, record_path
                    )
                )
            if tap := recorder.for_run(
                pipeline, self.session, self.groups, record_path, context.local_keys, context.log
            ):
                taps.insert(0, tap)  # its report first in the summary, as ever
        except Exception:
            for tap in taps:
                tap.close()  # told nothing of a start: an earlier recording there stays as it was
            self.session.close()
            raise
        return taps

    def _wire(self) -> list[Input]:
        """Hand what each operator publishes to the inputs of this process that take it, then to the taps (the
        inputs first: they wait, the taps do not); the inputs so fed, whose channels the run's stop closes."""
        publisher_of = {key: runner for runner in self.runners for key in runner.node.output_keys.values()}
        handed_over = [
            source for runner in self.runners for source in runner.inputs.inputs if isinstance(source.channel, Handoff)
        ]
        for source in handed_over:
            publisher_of[source.key].outputs.hand_over(source)
        for runner in self.runners:
            for tap in self.taps:
                runner.outputs.observe(tap.local)
        return handed_over

    def _nodes(self) -> list[Node]:
        """The operators this process runs: those of its groups."""
        return [node for node in self.pipeline.nodes if node.spec.group in self.groups]

    def _fail(self, fault: Fault) -> None:
        if fault.signum is not None:  # no fault of the operator's: the run was told to end
            self.stop(fault.signum)
            return
        with self._lock:
            self.faults.append(fault)
        self.log(str(fault))
        self.stop()

    def _conflicted(self) -> None:
        """(Zenoh's thread) An earlier run of these groups, or of one of their keys, is seen after the claim (it
        was cut off from this one, or slow to meet it): the run is refused as it goes, its stop made on a thread
        of its own, as it closes the session whose callback this is."""
        if not self.refused and not self.stop_event.is_set():
            threading.Thread(target=self._refuse, name="flowcore-refused", daemon=True).start()

    def _refuse(self) -> None:
        """Say why the run may not go on (:attr:`~flowcore.runtime.runs.Announcement.conflict`) and stop it, once:
        its exit code is then :data:`REFUSED`."""
        with self._lock:
            why = self.announcement.refusal(sent=self.go.is_set())
            if why is None or self.refused or self.stop_event.is_set():
                return
            self.refused = True
        self.log(f"{self.pipeline.path}: {why}")  # as `flow run` and `flow replay` say a refusal at the start
        self.stop()

    def stop(self, signum: int | None = None) -> None:
        """Stop every operator: sources return, blocked inputs wake, recordings close. ``signum``: the signal that
        stops it (Ctrl-C's SIGINT, SIGTERM, or SIGPIPE for a closed stdout), which sets the exit code."""
        if not self.stop_event.is_set():
            self.interrupted = signum
            self.stop_event.set()
            self.go.set()
            self.session.close()
            for source in self._handed_over:
                source.channel.close()

    def run(self) -> int:
        """Run to the end; return the exit code: 0 done, 1 an operator, the recorder or the views failed, 2 refused
        (an earlier run of these groups, or of one of their keys, was seen: before anything was sent, or as it ran,
        when it stops at once as a stop does, its recording kept), 128 + the
        signal's number when one stopped it (130 Ctrl-C, 143 SIGTERM, 141 a closed stdout), as a shell reports a
        command a signal ended."""
        for thread in dict.fromkeys(runner.thread for runner in self.runners):  # a shared thread once
            thread.start()
        for tap in self.taps:
            tap.start()
        if not self.presence.wait_ready():
            return self._close()
        if self.announcement.conflict:  # an earlier run, seen only since the claim: nothing sent yet
            self._refuse()
            return self._close()
        for tap in self.taps:  # before any sample: what they write is kept from now on
            tap.went()
        self.go.set()
        self._watch(
            lambda: next((runner.ended for runner in self.runners if not runner.ended.is_set()), None),
            lambda: {
                key for runner in self.runners if not runner.ended.is_set() for key in runner.node.input_keys.values()
            },
        )
        self.presence.wait_consumers()
        self._watch(
            lambda: next((tap.done for tap in self.taps if tap.awaiting_ends), None),
            lambda: set().union(*(tap.awaited for tap in self.taps if tap.awaiting_ends)),
        )
        return self._close()

    def _watch(self, pending: Callable[[], threading.Event | None], awaited: Callable[[], set[str]]) -> None:
        """Wait until ``pending()`` (an event that will be set) is None: the operators have ended, or the taps.

        Meanwhile the watchdog fails the run on operators of this process that wait on each other in a ring; in a
        pipeline split over processes, so does an operator of another group that publishes one of the
        ``awaited()`` keys and goes away before it has ended (its process died or was stopped): that key's end of
        stream would never come, and the run would hang. It looks every ``STOP_LOOK_S`` whether the run was stopped
        (Ctrl-C, a fault), so that an operator busy in a long handler, or a publisher blocked on a full queue,
        cannot keep the run from closing."""
        split = self.presence.split and bool(self.presence.producers)
        while (event := pending()) is not None and not self.stop_event.is_set():
            if fault := self.watchdog.deadlock():
                self._fail(fault)
                return
            if event.wait(PRESENCE_LOOK_S if split else STOP_LOOK_S) or not split:
                continue
            if fault := self.presence.gone(awaited()):
                self._fail(fault)
                return

    def _close(self) -> int:
        self.stop()
        deadline = time.monotonic() + CLOSE_WAIT_S
        for runner in self.runners:  # one busy in a long handler is left behind (a daemon thread)
            runner.thread.join(max(0.0, deadline - time.monotonic()))
        for tap in self.taps:
            tap.close()
        if self.interrupted is not None:
            return SIGNALLED + self.interrupted
        if self.refused:
            return REFUSED
        if any(runner.stats.foreign and runner.node.spec.on_error != "skip" for runner in self.runners):
            return 1  # it took one run's samples of a key that another run publishes too: said, counted
        if any(tap.foreign for tap in self.taps):
            return 1  # its recorder, likewise, left another run's samples out of the recording
        if any(
            source.invalid_sent and self.context.senders[source.key][1] != "skip"
            for runner in self.runners
            for source in runner.inputs.inputs
        ):
            return 1  # an operator of the pipeline sent invalid samples (its emit checks only some): its on_error
        return 1 if self.faults or any(tap.failure for tap in self.taps) else 0

    def summary(self) -> str:
        """A table per operator: samples in and out, drops, invalid, errors, handler time; a line per loop, and per
        consumer of another group that went away, what it missed; the taps' reports."""
        return "\n".join([table([SUMMARY_HEADER] + self.summary_rows())] + self.summary_lines())

    def summary_rows(self) -> list[tuple[str, ...]]:
        """The summary table's rows, one per operator of this process (:data:`SUMMARY_HEADER` names the cells)."""
        rows = []
        for runner in self.runners:
            s = runner.stats
            counters = ", ".join(f"{k}={v}" for k, v in sorted(runner.operator.counters.items()))
            rows.append(
                (
                    runner.name,
                    runner.node.spec.type,
                    str(s.received),
                    str(s.emitted),
                    str(s.dropped),
                    str(s.invalid),
                    str(s.errors),
                    f"{s.mean_us():.1f}",
                    f"{s.p99_us():.1f}",
                    counters,
                )
            )
        return rows

    def summary_lines(self) -> list[str]:
        """The summary's lines below its table: loops, what consumers that went away missed, the taps' reports."""
        loops = [line for runner in self.runners if runner.loop and (line := runner.loop.summary(runner.name))]
        missed = [
            f"operator '{runner.name}': {line}"
            for runner in self.runners
            for port, output in runner.outputs.outputs.items()
            if output.consumers
            for line in output.consumers.missed_text(runner.node.output_keys[port], output.next_seq)
        ]
        foreign = [
            f"operator '{runner.name}': input '{source.port}' key '{source.key}': left out {count} samples of "
            f"{run[1]}, which publishes the key too (the input took {source.producer[1]}'s)"
            for runner in self.runners
            for source in runner.inputs.inputs
            for run, count in source.foreign.items()
        ]
        return loops + missed + foreign + [tap.report() for tap in self.taps]


SUMMARY_HEADER = ("operator", "type", "in", "out", "dropped", "invalid", "errors", "mean us", "p99 us", "counters")


def lease(pipeline: Pipeline, groups: list[str]) -> dict:
    """The Zenoh link lease of a process that runs ``groups``: the shortest ``lease_s`` of theirs. What the others
    take for it once it has gone silent that long (hung, stopped, cut off) is its going away."""
    lease_s = min(pipeline.group(group).lease_s for group in groups)
    return {"transport": {"link": {"tx": {"lease": round(lease_s * 1000)}}}}


@contextmanager
def stopped_by_signals(stop: Callable[[int], None]):
    """Within the block, Ctrl-C and SIGTERM call ``stop`` with the signal's number (in the main thread; elsewhere
    nothing changes)."""
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for signum in (signal.SIGINT, signal.SIGTERM):
            previous[signum] = signal.signal(signum, lambda received, _: stop(received))
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def run_pipeline(
    pipeline: Pipeline,
    groups: list[str] | None = None,
    summary: bool = True,
    record_path: str | None = None,
    rerun: tuple[str, str | None] | None = None,
    supervised: bool = False,
    rejoin: bool = False,
    summary_to: str | None = None,
    run_id: str | None = None,
) -> int:
    """Run ``pipeline`` in this process with Ctrl-C and SIGTERM stopping it cleanly. ``summary_to``: write the
    summary's rows and lines there as JSON (for the supervisor's summary of the whole pipeline), not to stderr."""
    code, runtime = run_to_end(
        pipeline, groups, record_path=record_path, rerun=rerun, supervised=supervised, rejoin=rejoin, run_id=run_id
    )
    if summary_to:  # a new file only (the supervisor's, in its own folder): never one that is there already
        with open(summary_to, "x") as file:
            file.write(json.dumps({"rows": runtime.summary_rows(), "lines": runtime.summary_lines()}))
    elif summary:
        print(runtime.summary(), file=sys.stderr, flush=True)
    return code


def run_to_end(pipeline: Pipeline, groups: list[str] | None = None, **options) -> tuple[int, Runtime]:
    """Run ``pipeline`` (``groups`` of it, all by default) in this process, Ctrl-C and SIGTERM stopping it cleanly:
    its exit code and its runtime, whose operators' counts make the summary. ``options``: :class:`Runtime`'s."""
    runtime = Runtime(pipeline, groups, **options)
    with stopped_by_signals(runtime.stop):
        return runtime.run(), runtime
