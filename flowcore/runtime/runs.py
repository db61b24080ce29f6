"""Runs: which run of a pipeline each process belongs to, announced with Zenoh liveliness tokens, so that a second
run of a pipeline on the same keys is refused before it starts, and ``flow ps`` and ``flow info`` can tell what
runs where.

A run is the processes of one ``flow run``: the supervisor of ``--spawn-groups`` makes its run id and hands it to
the groups it starts (and starts anew); a group started alone (``flow run P --group G``, here or on another machine
with ``--connect``) makes its own. Groups of one pipeline meet on the pipeline's keys whatever their run ids; what a
run may not meet is another run of one of its own groups: two producers on one key, whose streams would mix. So each
process, before it opens a recording or starts an operator, says which groups it runs (a ``process`` token) and
looks for another run's process that runs one of them (unless they run replays only: see below); if one started earlier, this run is refused (and stopped
if that run is seen only as it runs: the two were cut off from each other until Zenoh linked them), saying what
runs and how to run both (``flow run P --namespace NAME``, :func:`in_namespace`: every key under another
namespace). Each operator's ports are announced too (``io`` tokens: port, message type, key), for
:mod:`flowcore.discover`, and for the same look across pipelines: a run that would publish a key an earlier run of
any pipeline publishes (a copy of the pipeline under another name, a ``flow replay`` of its recording) is refused
too. That look is all that keeps a run of replays only (every ``flow replay`` is pipeline ``replay``) to itself:
two replays of disjoint keys both go.

The tokens, under the pipeline's presence prefix ``@flowcore/NAMESPACE/NAME`` (:func:`presence_prefix`), which
wildcard subscribers of the pipeline's keys do not see:

- ``process/RUN/ROLE/ZID/PID/HOST/GROUPS``: a process of run RUN (ROLE ``supervisor`` or ``group``), its Zenoh
  session id, process id, host and the groups it runs (comma-separated);
- ``io/ZID/OPERATOR/DIRECTION/PORT/TYPE/KEY``: an operator's port (DIRECTION ``in`` or ``out``) of that session, its
  message type (``any`` for ``*``) and its full key, each ``/`` of the port and the key written ``%2F``
  (:func:`key_chunk`: a replay's ports are named after the keys it plays); a run's recorder's inputs too, as operator :data:`RECORDER`'s (:func:`announce_recorder`).
"""

from __future__ import annotations

import dataclasses
import os
import re
import socket
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import zenoh

from flowcore import bus
from flowcore.pipeline import Pipeline, full_key

PROCESS, IO = "process", "io"
PROCESS_ARITY, IO_ARITY = 6, 6  # the chunks of each kind of token after the pipeline's prefix
LOOK_TIMEOUT_S = 1.0  # how long a look at the tokens may wait for replies
SETTLE_S = 0.1  # how long a process that claims its groups looks for an earlier run before it goes on
# as long, where its session took the rendezvous: the others' next try reaches it (bus.holds_rendezvous)
HOLDER_SETTLE_S = bus.RECONNECT_MS / 1000 + 0.15
RECORDER = "(recorder)"  # the operator of the recorder's io tokens: a name no operator can have (NAME_PATTERN)
FLOW_RUN, SPAWN_GROUPS, PYTHON = "flow run", "flow run --spawn-groups", "flowcore.run"  # how a run was started


class RunConflict(RuntimeError):
    """Another run of the pipeline runs one of this run's groups on the same keys."""


def presence_prefix(pipeline: Pipeline) -> str:
    """The liveliness key prefix of the pipeline's tokens: ``ready/NAME`` from when the operator can take samples
    until its process closes its session, ``ended/NAME`` once it has ended; the inputs' acknowledgements,
    ``taken/NAME/PORT``; and this module's ``process`` and ``io`` tokens."""
    return f"@flowcore/{pipeline.spec.namespace or '_'}/{pipeline.spec.name}"


def new_run_id() -> str:
    """A run id: the start time (ns, 16 hex digits, so that ids sort by start) and the process id."""
    return f"{time.time_ns():016x}-{os.getpid()}"


def key_chunk(key: str) -> str:
    """``key`` as one chunk of a token's key expression: ``%`` written ``%25``, ``/`` written ``%2F``.

    >>> key_chunk("lab/arm/state"), chunk_key(key_chunk("a%b/c"))
    ('lab%2Farm%2Fstate', 'a%b/c')
    """
    return key.replace("%", "%25").replace("/", "%2F")


def chunk_key(chunk: str) -> str:
    """The key a :func:`key_chunk` wrote."""
    return chunk.replace("%2F", "/").replace("%25", "%")


def io_token(presence_prefix: str, zid: str, operator: str, direction: str, port: str, type_name: str, key: str) -> str:
    """The key of the ``io`` token of ``operator``'s ``port`` (``direction`` in or out) in the Zenoh session
    ``zid``: its message type (``*``, any) and its full key, under the pipeline's ``presence_prefix``."""
    type_chunk = "any" if type_name == "*" else type_name
    return f"{presence_prefix}/{IO}/{zid}/{operator}/{direction}/{key_chunk(port)}/{type_chunk}/{key_chunk(key)}"


def announce_recorder(session: zenoh.Session, pipeline: Pipeline, types: dict[str, str]) -> list:
    """The ``io`` tokens of a run's recorder in ``session``: each key it records (-> its message type) an input of
    operator :data:`RECORDER`, so ``flow info KEY`` lists the recorder among the key's consumers. They live as long
    as the list (or the session)."""
    liveliness, prefix, zid = session.liveliness(), presence_prefix(pipeline), str(session.zid())
    return [
        liveliness.declare_token(io_token(prefix, zid, RECORDER, "in", "record", type_name, key))
        for key, type_name in types.items()
    ]


def _host() -> str:
    return re.sub(r"[^A-Za-z0-9._-]", "_", socket.gethostname()) or "_"


@dataclass(frozen=True)
class Process:
    """A process of a run, as its ``process`` token says."""

    pipeline: str  # the pipeline's presence prefix
    run: str
    role: str
    zid: str
    pid: int
    host: str
    groups: tuple[str, ...]

    @property
    def started(self) -> float:
        """When its run started, s since the epoch (from the run id)."""
        return int(self.run.partition("-")[0], 16) / 1e9

    def describe(self) -> str:
        """What the process is, in words: ``group learner (process 4711 on lab1)``."""
        what = "its supervisor" if self.role == "supervisor" else f"group {','.join(self.groups)}"
        return f"{what} (process {self.pid} on {self.host})"


@dataclass(frozen=True)
class Port:
    """An operator's port, as its ``io`` token says."""

    pipeline: str
    zid: str
    operator: str
    direction: str
    port: str
    type: str
    key: str


def parse(key_expr: str) -> Process | Port | None:
    """The process or port a token's key expression announces; None for any other token."""
    chunks = key_expr.split("/")
    for kind, arity in ((PROCESS, PROCESS_ARITY), (IO, IO_ARITY)):
        if len(chunks) >= arity + 4 and chunks[-arity - 1] == kind:  # @flowcore/NAMESPACE/NAME before
            prefix, fields = "/".join(chunks[: -arity - 1]), chunks[-arity:]
            if kind == PROCESS and fields[3].isdigit():
                run, role, zid, pid, host, groups = (
                    fields[0],
                    fields[1],
                    fields[2],
                    int(fields[3]),
                    fields[4],
                    fields[5],
                )
                return Process(prefix, run, role, zid, pid, host, tuple(groups.split(",")))
            if kind == IO:
                zid, operator, direction, port, type_name, key = fields
                type_name = "*" if type_name == "any" else type_name
                return Port(prefix, zid, operator, direction, chunk_key(port), type_name, chunk_key(key))
    return None


def look(session: zenoh.Session, expression: str) -> list[Process | Port]:
    """The processes and ports whose tokens match ``expression`` now."""
    replies = session.liveliness().get(expression, timeout=LOOK_TIMEOUT_S)
    found = [parse(str(reply.ok.key_expr)) for reply in replies if reply.ok is not None]
    return [token for token in found if token is not None]


def run_of(session: zenoh.Session, presence_prefix: str, zid: str) -> tuple[str, str] | None:
    """The run (its id, and the process in words) of the pipeline's process that has the Zenoh session ``zid``;
    None if no such process is there now (it has gone, or the session is another pipeline's or a program's)."""
    for process in look(session, f"{presence_prefix}/{PROCESS}/*/*/{zid}/*/*/*"):
        if isinstance(process, Process):
            return process.run, f"run {process.run} ({process.describe()})"
    return None


class Announcement:
    """This process's tokens: which run and groups it is, and its operators' ports (:meth:`claim` declares them)."""

    def __init__(
        self,
        session: zenoh.Session,
        pipeline: Pipeline,
        groups: list[str],
        run: str,
        role: str = "group",
        started_by: str = FLOW_RUN,
    ):
        """``started_by``: how the run was started (:data:`FLOW_RUN`, :data:`SPAWN_GROUPS`, :data:`PYTHON`), which
        its refusal's advice, how to run it apart, is written for."""
        self.session, self.pipeline, self.groups, self.run, self.role = session, pipeline, list(groups), run, role
        self.started_by = started_by
        self.presence_prefix = presence_prefix(pipeline)
        self.tokens: list = []
        self.earlier: dict[str, Process] = {}  # token key -> a process of an earlier run that runs one of the groups
        nodes = [node for node in pipeline.nodes if node.spec.group in self.groups]
        self.published = {key for node in nodes for key in node.output_keys.values()}
        # Groups of replays only claim no group: all that another run of them could mix is the recording's keys
        # they publish, which the keys' claim keeps to one run (two `flow replay`s of disjoint keys both go).
        self.claims_groups = any(node.spec.type != "replay" for node in nodes)
        self.processes: dict[str, Process] = {}  # token key -> a process of any pipeline, for the ports' runs
        self.producers: dict[str, Port] = {}  # token key -> an output port on a key published here (ours too)
        self._conflicted: Callable[[], None] | None = None  # what :meth:`watch` was given

    def claim(self) -> None:
        """Declare the tokens, then refuse (:class:`RunConflict`) if an earlier run of the pipeline runs one of
        these groups, or an earlier run of any pipeline publishes one of the keys they publish (a copy of the
        pipeline under another name, a ``flow replay`` of its recording). A new session meets the others' tokens
        over links it makes as it learns of them, within milliseconds: it looks for SETTLE_S (HOLDER_SETTLE_S where
        it took the rendezvous: the others reach it only at their next try, :func:`flowcore.bus.holds_rendezvous`),
        and goes on watching (:attr:`conflict`). Declared first and looked after, two runs started at once cannot
        both miss each other: each one's look reaches the other after its token."""
        liveliness, zid = self.session.liveliness(), str(self.session.zid())
        process = f"{self.run}/{self.role}/{zid}/{os.getpid()}/{_host()}/{','.join(self.groups)}"
        self.tokens.append(liveliness.declare_token(f"{self.presence_prefix}/{PROCESS}/{process}"))
        if self.role == "group":
            for node in self.pipeline.nodes:
                if node.spec.group not in self.groups:
                    continue
                for direction, keys, types in (
                    ("in", node.input_keys, node.input_types),
                    ("out", node.output_keys, node.output_types),
                ):
                    for port, key in keys.items():
                        token = io_token(self.presence_prefix, zid, node.name, direction, port, types[port], key)
                        self.tokens.append(liveliness.declare_token(token))
        everything = "@flowcore/**"  # every pipeline's processes and ports
        self.tokens.append(liveliness.declare_subscriber(everything, self._token, history=True))
        deadline = time.monotonic() + (HOLDER_SETTLE_S if bus.holds_rendezvous(self.session) else SETTLE_S)
        while self.conflict is None and time.monotonic() < deadline:
            for reply in self.session.liveliness().get(everything, timeout=LOOK_TIMEOUT_S):
                if reply.ok is not None:
                    self._token(reply.ok)
            time.sleep(0.01)
        if conflict := self.conflict:
            self.close()
            raise RunConflict(conflict)

    def _token(self, token: zenoh.Sample) -> None:
        """(Zenoh's thread, or the claim's) a token came or went: note, while it is there, a process of an earlier
        run of the pipeline that runs one of these groups; every process; and each port that publishes one of
        these groups' keys (:attr:`conflict` leaves out those of this run); then, watched, what :meth:`watch` says."""
        key = str(token.key_expr)
        found = parse(key)
        if token.kind == zenoh.SampleKind.DELETE:
            for noted in (self.earlier, self.processes, self.producers):
                noted.pop(key, None)
            return
        if isinstance(found, Process):
            self.processes[key] = found
            same = found.pipeline == self.presence_prefix and set(found.groups) & set(self.groups)
            if same and found.run < self.run and self.claims_groups:
                self.earlier[key] = found
        elif isinstance(found, Port) and found.direction == "out" and found.key in self.published:
            self.producers[key] = found
        else:
            return
        if (conflicted := self._conflicted) is not None and self.conflict is not None:
            conflicted()

    def watch(self, conflicted: Callable[[], None]) -> None:
        """From now on, call ``conflicted()`` (on Zenoh's thread, or this one if it is so already) when an earlier
        run that :attr:`conflict` refuses this one for is seen after the claim: one the two sessions did not meet
        in time for, or that they could not reach then (cut off from each other, they meet once Zenoh links them
        again). It may be called more than once, and must not block."""
        self._conflicted = conflicted
        if self.conflict is not None:
            conflicted()

    @property
    def conflict(self) -> str | None:
        """Why this run may not go on (an earlier run of one of its groups is there, or one that publishes one of
        its keys), or None: the refusal of a run that has sent nothing yet."""
        return self.refusal(sent=False)

    def refusal(self, sent: bool) -> str | None:
        """:attr:`conflict`, said of a run that has (``sent``) or has not yet begun to send."""
        earlier = sorted(dict(self.earlier).values(), key=lambda process: (process.run, process.role != "supervisor"))
        if earlier:
            return self._refusal(self._running(earlier), sent)
        processes = {(process.pipeline, process.zid): process for process in dict(self.processes).values()}
        clashes = sorted(
            (
                (port.key, port, process)
                for port in dict(self.producers).values()
                if (process := processes.get((port.pipeline, port.zid))) is not None and process.run < self.run
            ),
            key=lambda clash: clash[0],
        )
        return self._refusal(self._publishing(clashes), sent) if clashes else None

    def _running(self, earlier: list[Process]) -> str:
        spec = self.pipeline.spec
        where = f"namespace '{spec.namespace}'" if spec.namespace else "no namespace"
        runs: dict[str, list[Process]] = {}
        for process in earlier:
            runs.setdefault(process.run, []).append(process)
        return f"pipeline '{spec.name}' ({where}) is running already: " + "; ".join(
            f"run {run}, started {max(0.0, time.time() - processes[0].started):.0f} s ago, "
            + ", ".join(process.describe() for process in processes)
            for run, processes in runs.items()
        )

    @staticmethod
    def _publishing(clashes: list[tuple[str, Port, Process]]) -> str:
        return "; ".join(
            f"key {key} is published already by operator '{port.operator}' of pipeline "
            f"'{port.pipeline.rsplit('/', 1)[1]}' (run {process.run}, {process.describe()})"
            for key, port, process in clashes
        )

    def _refusal(self, what: str, sent: bool) -> str:
        spec = self.pipeline.spec
        other = f"{spec.namespace or spec.name}2"
        stopped = "this run, started later, stopped" if sent else "nothing was started"
        return (
            what + f". A second run on the same keys would mix its streams with that run's; {stopped}. "
            "Wait for it to end (`flow ps` shows what runs)"
            + (
                f", or run this one apart under another namespace: {self._apart(other)}"
                if Path(self.pipeline.path).is_file()
                else ""  # a command's own pipeline (`flow replay`'s), whose command gives its own advice
            )
        )

    def _apart(self, other: str) -> str:
        """How to run the pipeline again under namespace ``other`` (and another recording file, if it records), as
        it was started."""
        path, records = self.pipeline.path, self.pipeline.spec.record is not None
        also = ", its recording another file than the first's" if records else ""
        if self.started_by == PYTHON:
            record = f", record={f'{other}.mcap'!r}" if records else ""
            return (
                f"`flowcore.run({str(path)!r}, namespace={other!r}{record})`{also} (or `isolated=True`, a Zenoh "
                "session that meets no other process, in place of namespace=)"
            )
        spawn = " --spawn-groups" if self.started_by == SPAWN_GROUPS else ""
        return f"`flow run {path}{spawn} --namespace {other}{f' --record {other}.mcap' if records else ''}`{also}"

    def close(self) -> None:
        """Undeclare the tokens and the watch (closing the session does too)."""
        for token in self.tokens:
            try:
                token.undeclare()
            except zenoh.ZError:  # the session closed first: the token went with it
                pass
        self.tokens = []


def namespace_problem(namespace: str) -> str | None:
    """Why ``namespace`` cannot be a pipeline's namespace (the first part of every key), or None."""
    try:
        expression = str(bus.key_expr(namespace))
    except ValueError as error:
        return str(error)
    if "*" in expression or "$" in expression or expression.startswith("@"):
        return f"'{namespace}' has a wildcard or starts with '@'; a namespace is the exact first part of every key"
    return None


def in_namespace(pipeline: Pipeline, namespace: str) -> Pipeline:
    """``pipeline`` with every key under ``namespace`` in place of its own namespace (``flow run --namespace``), as
    ROS 2's ``__ns`` remaps a node's names: ``hello/signal`` of a pipeline in namespace ``hello`` becomes
    ``lab2/signal``. The source kept with its recording says the new namespace too."""
    old = pipeline.spec.namespace

    def moved(keys: dict[str, str]) -> dict[str, str]:
        return {port: full_key(namespace, key.removeprefix(f"{old}/") if old else key) for port, key in keys.items()}

    nodes = [
        dataclasses.replace(node, input_keys=moved(node.input_keys), output_keys=moved(node.output_keys))
        for node in pipeline.nodes
    ]
    line = f"namespace: {namespace}"
    source, replaced = re.subn(r"(?m)^namespace:[^\n]*$", line, pipeline.source, count=1)
    return dataclasses.replace(
        pipeline,
        spec=pipeline.spec.model_copy(update={"namespace": namespace}),
        nodes=nodes,
        source=source if replaced else f"{line}\n{source}",
    )
