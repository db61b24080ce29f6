"""The supervisor of ``flow run --spawn-groups``: every group of a pipeline in a process of its own, watched, and
dealt with by its ``on_failure`` when it dies or hangs; one summary and one exit code for the whole pipeline.

A group fails when its process exits with a code other than 0 (killed by kill -9, an operator that raised), or
hangs: its operators' liveliness tokens went away (its Zenoh link lease, the group's ``lease_s``, ran out: stopped
by SIGSTOP, cut off) before they said they had ended, and its process is still there; the supervisor then kills it.
What follows is its group's ``on_failure`` (:class:`~flowcore.pipeline.GroupSpec`):

- ``stop``: every other group is stopped (SIGTERM), and the run exits 1;
- ``restart``: the group starts anew after a backoff (:func:`restart_delay`: doubled each time, up to
  ``RESTART_BACKOFF_MAX_S``) and rejoins the
  running streams; its producers count what it missed (at most what they sent after its last acknowledgement, until
  it was back); once ``max_restarts`` are spent, as ``stop``;
- ``continue``: the others run on; the groups that take its keys end those streams themselves
  (:mod:`~flowcore.runtime.presence`); the run exits 1, since part of it did not run to its end.

The group that records the pipeline (:func:`flowcore.recorder.recording_group_of`) cannot be restarted (its recording
would start anew): a run that asks for it is refused.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import zenoh

from flowcore import bus
from flowcore.pipeline import Pipeline
from flowcore.recorder import recording_group_of
from flowcore.runtime.process import REFUSED, SIGNALLED, SUMMARY_HEADER, lease, stopped_by_signals
from flowcore.runtime.runs import SPAWN_GROUPS, Announcement, RunConflict, new_run_id, presence_prefix
from flowcore.runtime.stats import table

LOOK_S = 0.05  # how often the supervisor looks at its groups' processes
RESTART_BACKOFF_S = 0.5  # the wait before a group's first restart; doubled for each next one
RESTART_BACKOFF_MAX_S = 4.0  # and never longer: max_restarts allows up to 1000, which doubling would spread over ages
HUNG_GRACE_S = 1.0  # how long a group whose tokens went away may take to exit before it is taken as hung
STOP_WAIT_S = 10.0  # how long stopped groups may take to close their recordings before they are killed


def restart_delay(restart: int) -> float:
    """The wait before a group's ``restart``-th start anew, s: ``RESTART_BACKOFF_S``, doubled for each restart before
    it, at most ``RESTART_BACKOFF_MAX_S`` (a group that keeps failing is retried every few seconds, as systemd's and
    Kubernetes' capped backoffs do, not after minutes, then hours)."""
    return min(RESTART_BACKOFF_S * 2 ** (restart - 1), RESTART_BACKOFF_MAX_S)


class SupervisorError(ValueError):
    """The pipeline cannot run under the supervisor as it is written."""


@dataclass
class Group:
    """One group's process, as the supervisor sees it."""

    name: str
    process: subprocess.Popen | None = None
    restarts: int = 0
    restart_at: float | None = None  # when it is to be started anew
    silent_since: float | None = None  # when its tokens went away before its end
    failures: list[str] = field(default_factory=list)
    summary: dict | None = None  # its last process's summary
    done: bool = False  # ended: finished, or failed and not to be restarted


class Supervisor:
    """Runs each group of ``pipeline`` as ``flow run FILE --group G`` in a process of its own (:meth:`run`)."""

    def __init__(
        self,
        pipeline: Pipeline,
        record_path: str | None = None,
        rerun: list[str] | None = None,
        connect: list[str] | None = None,
        summary: bool = True,
        log: Callable[[str], None] = lambda line: print(line, file=sys.stderr, flush=True),
        namespace: str | None = None,
    ):
        """``record_path``, ``rerun``: ``flow run``'s --record and --rerun, for the group that records;
        ``connect``: its --connect, for every group (the pipeline's zenoh: section has it already, for the
        supervisor's own session); ``summary``: print the pipeline's summary at the end; ``namespace``: its
        --namespace, for every group (``pipeline`` is in it already)."""
        self.pipeline, self.log, self.print_summary = pipeline, log, summary
        self.run_id = new_run_id()  # every group's, restarts included: they are one run (flowcore.runtime.runs)
        self.common = [
            *(word for endpoint in connect or [] for word in ("--connect", endpoint)),
            *(["--namespace", namespace] if namespace else []),
            "--run-id",
            self.run_id,
        ]
        recorder = recording_group_of(pipeline)
        # A record: or rerun: section with such a group is refused when the pipeline loads; these are the flags.
        if pipeline.group(recorder).on_failure == "restart" and (record_path or rerun):
            raise SupervisorError(
                f"group {recorder} records the run (and shows its views); started anew, its "
                f"recording would start anew: give it on_failure: stop or continue"
            )
        self.extra = {
            recorder: ([*(["--record", record_path] if record_path else []), *(["--rerun", *rerun] if rerun else [])])
        }
        self.groups = {name: Group(name) for name in pipeline.groups}
        self.operators = {node.name: node.spec.group for node in pipeline.nodes}
        self.folder = tempfile.TemporaryDirectory(prefix="flowcore-groups-")
        self.interrupted: int | None = None
        self.failed = False  # a group failed and was not brought back
        self.refused = False  # an earlier run of the pipeline, cut off from this one as it started, was met
        self.stopping = False  # every group was told to stop: a failure under stop, a refusal, a signal; not one
        # under continue, after which the others run on, and are started anew as their on_failure says
        self._lock = threading.Lock()
        self._ended: set[str] = set()  # operators that said they had ended (in their group's current process)

    def run(self) -> int:
        """Start every group, watch them until all have ended, print the pipeline's summary; the exit code: 0 every
        group finished, 1 a group failed (and was not brought back), 2 refused (as it ran: an earlier run it was
        cut off from was met), 128 + the signal's number of a Ctrl-C or SIGTERM."""
        session = bus.open_session(bus.merge(lease(self.pipeline, self.pipeline.groups), self.pipeline.spec.zenoh))
        try:  # before any group starts: a second run of the pipeline is refused here, once
            announcement = Announcement(
                session, self.pipeline, self.pipeline.groups, self.run_id, "supervisor", SPAWN_GROUPS
            )
            announcement.claim()
        except RunConflict:
            session.close()
            self.folder.cleanup()
            raise
        watchers = [
            session.liveliness().declare_subscriber(
                f"{presence_prefix(self.pipeline)}/{state}/*", self._token, history=True
            )
            for state in ("ready", "ended")
        ]
        try:
            with stopped_by_signals(self._interrupt):
                for group in self.groups.values():
                    self._start(group)
                while not all(group.done for group in self.groups.values()):
                    self._look()
                    if not self.refused and self.interrupted is None and (why := announcement.refusal(sent=True)):
                        self._refuse(why)
                    time.sleep(LOOK_S)
        finally:
            for watcher in watchers:
                watcher.undeclare()
            session.close()
        if self.print_summary:
            self.log(pipeline_summary(self.pipeline, list(self.groups.values())))
        self.folder.cleanup()
        if self.interrupted is not None:
            return SIGNALLED + self.interrupted
        if self.refused:
            return REFUSED
        return 1 if self.failed else 0

    def _refuse(self, why: str) -> None:
        """An earlier run of the pipeline (or of one of its keys) is seen as this one runs: the two were cut off
        from each other as they started, and Zenoh has linked them. Say ``why`` once and stop every group, as
        a refusal would have (none is started anew); the run exits :data:`~flowcore.runtime.process.REFUSED`."""
        self.log(f"{self.pipeline.path}: {why}")
        self._refuse_all()

    def _refuse_all(self) -> None:
        """Stop every group, none started anew; the run exits refused."""
        self.refused = True
        self._stop_all(signal.SIGTERM)

    def _refused_group(self, group: Group) -> None:
        """``group`` exited :data:`~flowcore.runtime.process.REFUSED` (it said why): it met another run of its keys
        before this supervisor did, or its pipeline file, read anew at a restart, is no longer valid. Started anew
        it would be refused again, so it is not, whatever its on_failure: the run stops, refused."""
        group.done = True
        group.failures.append(f"refused (exit {REFUSED}: why is said above)")
        self.log(
            f"group {group.name}: refused (exit {REFUSED}, why is said above); not started anew, the pipeline stops"
        )
        self._refuse_all()

    def _token(self, token: zenoh.Sample) -> None:
        """(Zenoh's thread) an operator's ready or ended token came or went. One whose ready token goes before it
        said it had ended went silent (its group died or hung). One that said so stays ended when its tokens go, as
        its process closes its session: they go in either order, and a process slow to exit after that is no hang."""
        _, state, name = str(token.key_expr).rsplit("/", 2)
        with self._lock:
            if state == "ended":
                if token.kind == zenoh.SampleKind.PUT:
                    self._ended.add(name)
            elif token.kind == zenoh.SampleKind.DELETE and name not in self._ended:
                group = self.groups.get(self.operators.get(name))
                if group is not None:
                    group.silent_since = group.silent_since or time.monotonic()

    def _start(self, group: Group) -> None:
        rejoin = ["--rejoin"] if group.restarts else []
        command = [
            sys.executable,
            "-m",
            "flowcore.cli",
            "run",
            self.pipeline.path,
            "--group",
            group.name,
            "--supervised",
            "--summary-to",
            self._summary_file(group),
            *rejoin,
            *self.common,
            *self.extra.get(group.name, []),
        ]
        with self._lock:
            group.silent_since, group.restart_at = None, None
            self._ended -= {name for name, of in self.operators.items() if of == group.name}
        group.process = subprocess.Popen(command)
        self.log(
            f"group {group.name}: started, pid {group.process.pid}"
            + (f" (restart {group.restarts} of {self.pipeline.group(group.name).max_restarts})" if rejoin else "")
        )

    def _summary_file(self, group: Group) -> str:
        return str(Path(self.folder.name) / f"{group.name}.json")

    def _look(self) -> None:
        now = time.monotonic()
        for group in self.groups.values():
            if group.done:
                continue
            if group.restart_at is not None:
                if now >= group.restart_at and not self.stopping:
                    self._start(group)
                continue
            code = group.process.poll()
            if code is None:
                silent = group.silent_since is not None and (
                    now - group.silent_since >= HUNG_GRACE_S or _stopped(group.process.pid)
                )
                # Told to stop, it closes its session first. A stopped group cannot close its session: when another
                # group's failure (often its own silence, seen there first) stops the run, it is still the hung one.
                if (silent and not self.stopping) or (
                    self.stopping and self.interrupted is None and _stopped(group.process.pid)
                ):
                    self._kill(group)
                    self._failed(
                        group,
                        f"hung: its operators went silent for its lease of "
                        f"{self.pipeline.group(group.name).lease_s} s; killed",
                    )
                continue
            self._read_summary(group)
            if code == SIGNALLED + signal.SIGPIPE and self.interrupted is None:  # its stdout's reader had enough
                self._interrupt(signal.SIGPIPE)
            if code == 0 or self.stopping:
                group.done = True  # finished, or stopped with the run
            elif code == REFUSED:
                self._refused_group(group)
            else:
                self._failed(group, f"killed by signal {-code}" if code < 0 else f"exited with code {code}")

    def _read_summary(self, group: Group) -> None:
        try:
            group.summary = json.loads(Path(self._summary_file(group)).read_text())
            os.unlink(self._summary_file(group))
        except (OSError, ValueError):  # a process that died keeps its summary: the last one that ended says it
            pass

    def _failed(self, group: Group, why: str) -> None:
        """Apply the group's on_failure to its failure ``why``."""
        group.failures.append(why)
        spec = self.pipeline.group(group.name)
        if spec.on_failure == "restart" and (finished := self._finished_producers(group)):
            why += (
                f"; the groups that feed it ({', '.join(finished)}) have finished, so started anew it would wait "
                f"for streams that have ended"
            )
        elif spec.on_failure == "restart" and group.restarts < spec.max_restarts:
            group.restarts += 1
            delay = restart_delay(group.restarts)
            group.restart_at = time.monotonic() + delay
            self.log(
                f"group {group.name}: {why}; started anew in {delay:.1f} s (restart {group.restarts} of "
                f"{spec.max_restarts}, on_failure: restart)"
            )
            return
        group.done, self.failed = True, True
        if spec.on_failure == "continue":
            self.log(f"group {group.name}: {why}; the others run on without it (on_failure: continue)")
            return
        spent = (
            f"; no restarts left (max_restarts: {spec.max_restarts})"
            if spec.on_failure == "restart" and group.restarts == spec.max_restarts
            else ""
        )
        self.log(
            f"group {group.name}: {why}{spent}; the pipeline stops"
            + (" (on_failure: stop)" if spec.on_failure == "stop" else "")
        )
        self._stop_all(signal.SIGTERM)

    def _finished_producers(self, group: Group) -> list[str]:
        """The groups that publish keys ``group`` takes and have run to their end."""
        taken = {
            key for node in self.pipeline.nodes if node.spec.group == group.name for key in node.input_keys.values()
        }
        return sorted(
            {
                node.spec.group
                for node in self.pipeline.nodes
                if node.spec.group != group.name
                and taken & set(node.output_keys.values())
                and self.groups[node.spec.group].done
                and not self.groups[node.spec.group].failures
            }
        )

    def _interrupt(self, signum: int) -> None:
        """Ctrl-C or SIGTERM: stop every group as it would have stopped it, running alone; SIGPIPE (a group's
        stdout was closed by its reader): stop them with SIGTERM, which they do not ignore."""
        self.interrupted = signum
        self._stop_all(signal.SIGTERM if signum == signal.SIGPIPE else signum)

    def _stop_all(self, signum: int) -> None:
        """Send ``signum`` to every group still running; kill those that have not exited after STOP_WAIT_S."""
        self.stopping = True
        running = [group for group in self.groups.values() if group.process and group.process.poll() is None]
        for group in running:
            group.process.send_signal(signum)
            group.process.send_signal(signal.SIGCONT)  # a stopped process takes its signal once it goes on
        for group in self.groups.values():
            group.restart_at = None
            if group.process is None:
                group.done = True
        threading.Thread(target=self._kill_late, args=(running,), daemon=True).start()

    def _kill_late(self, groups: list[Group]) -> None:
        deadline = time.monotonic() + STOP_WAIT_S
        for group in groups:
            try:
                group.process.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                self._kill(group)

    def _kill(self, group: Group) -> None:
        group.process.kill()
        group.process.wait()


def pipeline_summary(pipeline: Pipeline, groups: list[Group]) -> str:
    """One table for every operator of ``pipeline``, from its ``groups``' summaries, the lines below each group's,
    and a line per group that failed or was restarted."""
    rows, lines = [], []
    for group in groups:
        if group.summary:
            rows += [tuple(row) for row in group.summary["rows"]]
            lines += group.summary["lines"]
    for group in groups:
        if group.failures:
            restarted = (
                f", restarted {group.restarts} time{'s' * (group.restarts != 1)} (its operators' rows above count "
                f"its last process only)"
                if group.restarts
                else ""
            )
            lines.append(f"group {group.name}: {'; '.join(group.failures)}{restarted}")
    order = {node.name: index for index, node in enumerate(pipeline.nodes)}
    rows.sort(key=lambda row: order.get(row[0], len(order)))
    return "\n".join(([table([SUMMARY_HEADER] + rows)] if rows else []) + lines)


def _stopped(pid: int) -> bool:
    """Whether the process is stopped (SIGSTOP, Ctrl-Z): it will not exit by itself, so no grace is waited."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[0] in ("T", "t")
    except (OSError, IndexError):  # gone, or no /proc (not Linux): the grace decides
        return False
