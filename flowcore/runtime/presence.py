"""Presence: which operators of the pipeline, in every group (process), are up or have ended, announced with Zenoh
liveliness tokens, so that sources start only once everyone is subscribed, a group closes only once the groups that
take its keys have ended, and a group whose producer went away does not wait for ever."""

from __future__ import annotations

import threading
import time
from typing import TYPE_CHECKING

import zenoh

from flowcore.pipeline import Node, Pipeline
from flowcore.runtime.runner import Runner
from flowcore.runtime.stats import Fault

if TYPE_CHECKING:
    from flowcore.runtime.context import RunContext
from flowcore.wire import END, HEADER, NEVER

NOTICE_EVERY_S = 5.0  # how often a group that waits for others says what it waits for
GONE_GRACE_S = 1.0  # how long an operator of another group may be gone before its missing end of stream fails the run


class Presence:
    """The operators of this process as the other groups see them, and the other groups' as this one does."""

    def __init__(self, context: RunContext, runners: list[Runner], supervised: bool = False):
        """``runners``: the operators of this process; ``supervised``: the groups run under ``flow run
        --spawn-groups``, which starts anew a group whose ``on_failure`` is restart."""
        self.pipeline, self.session, self.runners = context.pipeline, context.session, runners
        self.stop, self.log, self.supervised = context.stop, context.log, supervised
        self.local_keys = context.local_keys  # the keys this group's operators publish
        self._awaiting_restart: set[str] = set()  # operators of other groups gone, which the supervisor restarts
        self._ended_for_them: set[str] = set()  # keys whose producer went away, ended here (on_failure: continue)
        self.presence_prefix = context.presence_prefix
        self.here = {runner.name for runner in runners}
        self.producers = {
            key: node for node in self.pipeline.nodes if node.name not in self.here for key in node.output_keys.values()
        }  # key -> the other group's operator publishing it
        self.tokens: list = []
        self._up: set[str] = set()  # the tokens up now, as "state/name"
        self._up_lock = threading.Lock()
        self._said_ended: set[str] = set()  # the operators whose "ended" token has been up, even if gone since
        self._ready_at: dict[str, float] = {}  # when (time.monotonic()) each operator's "ready" token last came up
        self._subscriber = None  # told of the tokens' puts and deletes, where other groups run some operators
        if self.here != {node.name for node in self.pipeline.nodes}:
            self._subscriber = self.session.liveliness().declare_subscriber(
                f"{self.presence_prefix}/*/*", self._on_token, history=True
            )
        self._gone_since: dict[str, float] = {}
        self._ended: set[str] = set()

    @property
    def split(self) -> bool:
        """Whether other groups run some of the pipeline's operators, and this process has announced that it is here."""
        return bool(self.tokens)

    def wait_ready(self) -> bool:
        """Wait until every operator, in this process and in the other groups, can take samples; False if the run
        was stopped first, or this group's operators all ended before they could start."""
        while pending := [runner for runner in self.runners if not runner.ready.wait(0.05)]:
            if self.stop.is_set() or not any(runner.thread.is_alive() for runner in pending):
                return False
        everyone = {node.name for node in self.pipeline.nodes}
        if self.here == everyone:
            return True
        try:
            return self._wait_others(everyone)
        except zenoh.ZError:
            if self.stop.is_set():  # stopped meanwhile (Ctrl-C), which closed the session under the wait
                return False
            raise

    def _wait_others(self, everyone: set[str]) -> bool:
        """:meth:`wait_ready` once the operators here can take samples: say so, and wait for the other groups'."""
        liveliness = self.session.liveliness()
        self.tokens = [liveliness.declare_token(f"{self.presence_prefix}/ready/{name}") for name in self.here]
        last_notice = time.monotonic()
        while not self.stop.is_set():
            missing = everyone - self.present("ready") - self.here - self._sent_samples_here()
            if not missing or not any(runner.thread.is_alive() for runner in self.runners):
                return True  # all here; or the others came and went, and this group has already run to its end
            if time.monotonic() - last_notice > NOTICE_EVERY_S:
                groups = sorted({n.spec.group for n in self.pipeline.nodes if n.name in missing})
                self.log(
                    f"waiting for operators {', '.join(sorted(missing))}: start them with "
                    + " and ".join(f"`flow run {self.pipeline.path} --group {g}`" for g in groups)
                )
                last_notice = time.monotonic()
            time.sleep(0.1)
        return False

    def wait_consumers(self) -> None:
        """Once this group's operators have ended, say so (an "ended" token each) and wait until the operators of
        other groups that take this group's keys have ended too (or their process has gone). Closing the session
        sooner could drop samples, and the end of stream, still on their way.

        Under ``flow run --spawn-groups`` a consumer gone whose group has ``on_failure: restart`` is waited for: the
        supervisor starts it anew (or, its restarts spent, stops the run). One whose "ready" token comes up after
        this group's ends of stream went subscribed after them: they are sent again for it
        (:meth:`~flowcore.runtime.outputs.Outputs.end_again`). Without both, the group started anew waited for ever
        for the end of a stream that had ended while it was away."""
        if not self.tokens or self.stop.is_set():
            return  # the whole pipeline runs in this process, or the run is stopping (its session is closed)
        liveliness = self.session.liveliness()
        self.tokens += [
            liveliness.declare_token(f"{self.presence_prefix}/ended/{runner.name}") for runner in self.runners
        ]
        nodes = {node.name: node for node in self.pipeline.nodes}
        consumers = {
            name
            for name, node in nodes.items()
            if name not in self.here and self.local_keys & set(node.input_keys.values())
        }
        ends_again: dict[tuple[str, str], float] = {}  # (consumer, operator here) -> the ready token sent for
        last_notice = time.monotonic()
        while consumers and not self.stop.is_set():
            ready = self.present("ready")
            consumers = {
                name
                for name in consumers - self._said_ended
                if name in ready
                or (self.supervised and self.pipeline.group(nodes[name].spec.group).on_failure == "restart")
            }
            for name in consumers & ready:
                came = self._ready_at.get(name, 0.0)
                for runner in self.runners:
                    sent = runner.outputs.ended_at
                    if sent is not None and came > sent and ends_again.get((name, runner.name)) != came:
                        ends_again[name, runner.name] = came
                        runner.outputs.end_again(set(nodes[name].input_keys.values()))
            if not consumers:
                return
            if time.monotonic() - last_notice > NOTICE_EVERY_S:
                self.log(
                    f"waiting for operators {', '.join(sorted(consumers))} of other groups to take the end "
                    "of stream of this group's keys (Ctrl-C stops)"
                )
                last_notice = time.monotonic()
            time.sleep(0.1)

    def gone(self, awaited: set[str]) -> Fault | None:
        """An operator of another group that publishes one of the ``awaited`` keys and went away (its process died
        or was stopped) before it ended, for GONE_GRACE_S: that key's end of stream would never come."""
        awaiting = {self.producers[key].name: self.producers[key] for key in awaited if key in self.producers}
        self._ended |= self.present("ended") & awaiting.keys()
        now = time.monotonic()
        here = self.present("ready")
        self._awaiting_restart &= awaiting.keys() - here  # those back: what they missed, their producers count
        for name in sorted(awaiting.keys() - self._ended - here):
            if now - self._gone_since.setdefault(name, now) >= GONE_GRACE_S:
                node = awaiting[name]
                keys = sorted(key for key in awaited if self.producers.get(key) is node)
                if fault := self._after_gone(node, keys):
                    return fault
        return None

    def _after_gone(self, node: Node, keys: list[str]) -> Fault | None:
        """Apply the ``on_failure`` of the group of ``node``, an operator gone before the end of ``keys``: the fault
        that stops this group's run, or None: the supervisor starts its group anew (restart) or its streams end here
        (continue)."""
        del self._gone_since[node.name]
        group, policy = node.spec.group, self.pipeline.group(node.spec.group).on_failure
        if policy == "restart" and self.supervised:
            if node.name not in self._awaiting_restart:
                self._awaiting_restart.add(node.name)
                self.log(
                    f"operator '{node.name}': went away before the end of stream of {', '.join(keys)}; group "
                    f"{group} is started anew (on_failure: restart), and this group waits for it"
                )
            return None
        if policy == "continue":
            self.log(
                f"operator '{node.name}': went away before the end of stream of {', '.join(keys)}; group {group} "
                f"has on_failure: continue, so {'they end' if len(keys) > 1 else 'it ends'} here, and this "
                f"group runs on without it"
            )
            for key in keys:
                self._end_here(key)
            return None
        restart = " (on_failure: restart needs `flow run --spawn-groups`)" if policy == "restart" else ""
        return Fault(
            node.name,
            f"went away before the end of stream of {', '.join(keys)} (its process died or was "
            f"stopped); this group's run stops{restart}: start group {group} and this one again "
            f"(`flow run {self.pipeline.path} --group {group}`)",
        )

    def _end_here(self, key: str) -> None:
        """End ``key``'s stream for everyone that takes it, as its gone producer would have: an end of stream
        numbered after the last sample seen here, at the latest event time seen."""
        if key in self._ended_for_them:
            return
        self._ended_for_them.add(key)
        inputs = [source for runner in self.runners for source in runner.inputs.inputs if source.key == key]
        seq = max((source.last_seq for source in inputs), default=-1) + 1
        watermark = max((source.watermark for source in inputs), default=NEVER)
        self.session.put(key, b"", attachment=HEADER.pack(END, watermark, seq, watermark))

    def _sent_samples_here(self) -> set[str]:
        """The operators of other groups whose samples have reached an operator here: they were up, even if their
        token has not been seen (or has gone since; then :meth:`gone` finds them gone)."""
        return {
            self.producers[source.key].name
            for runner in self.runners
            for source in runner.inputs.inputs
            if source.last_seq >= 0 and source.key in self.producers
        }

    def _on_token(self, sample: zenoh.Sample) -> None:
        """A presence token put (declared) or deleted (undeclared, or its process gone: killed, or cut off)."""
        token = str(sample.key_expr).removeprefix(f"{self.presence_prefix}/")
        with self._up_lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._up.add(token)
                state, _, name = token.partition("/")
                if state == "ready":
                    self._ready_at[name] = time.monotonic()
                elif state == "ended":
                    self._said_ended.add(name)
            else:
                self._up.discard(token)

    def present(self, state: str) -> set[str]:
        """The operators (of any group) whose ``state`` token (ready, ended) is up now; none once the run has
        stopped (its session is closed).

        A liveliness subscriber with history keeps the tokens up: it is told of each one up when it is declared and
        of each put and delete since, so a token stays up here until its delete comes. A liveliness get, asked
        anew at each look, is not: through a router it can come back without a token that is up."""
        if self.stop.is_set():
            return set()
        with self._up_lock:
            return {token.split("/", 1)[1] for token in self._up if token.split("/", 1)[0] == state}


def producers_elsewhere(pipeline: Pipeline, groups: list[str]) -> dict[str, Node]:
    """Key -> the operator of another group than ``groups`` that publishes it."""
    return {key: node for node in pipeline.nodes if node.spec.group not in groups for key in node.output_keys.values()}
