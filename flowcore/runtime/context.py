"""The run context: what the operators of one process's run share, built once by the runtime of the process
(:class:`~flowcore.runtime.process.Runtime`) and handed to each part that needs it (the runners, their inputs and
outputs, credit, the shared threads) in place of a list of positional parameters."""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Callable

import zenoh

from flowcore.pipeline import Pipeline, QueueSpec
from flowcore.runtime.runs import run_of
from flowcore.runtime.stats import Fault


@dataclass(frozen=True, eq=False)
class RunContext:
    """One process's run, as its operators see it.

    ``pipeline``: what runs; ``session``: the process's Zenoh session; ``stop``: set once the run stops (a fault,
    Ctrl-C, the end); ``go``: set once every operator of the pipeline is subscribed, when sources may start;
    ``fail``: fail the run for a :class:`~flowcore.runtime.stats.Fault` (said, counted, and the run stopped);
    ``log``: where the run's lines go; ``credit``: full key -> {``operator/port``: queue} of the block inputs
    that acknowledge that key's stream (:func:`~flowcore.runtime.credit.credit_of`); ``presence_prefix``: the
    pipeline's liveliness key prefix (:func:`~flowcore.runtime.runs.presence_prefix`), under which block inputs
    acknowledge (``taken/operator/port``) and operators announce themselves (``ready/operator``); ``local_keys``:
    the keys operators of this process publish, which its inputs take from them directly
    (:mod:`~flowcore.runtime.handoff`) rather than from a Zenoh subscriber; ``here``: the names of the operators
    of this process; ``senders``: key -> the operator of the pipeline that publishes it, in words, and that
    operator's ``on_error`` (an invalid sample it sent is its fault, said and counted); ``rejoin``: these groups
    were started anew and join running streams, so each input from Zenoh subscribes only once its operator is set
    up (:meth:`~flowcore.runtime.inputs.Inputs.subscribe`)."""

    pipeline: Pipeline
    session: zenoh.Session
    stop: threading.Event
    go: threading.Event
    fail: Callable[[Fault], None]
    log: Callable[[str], None]
    credit: dict[str, dict[str, QueueSpec]]
    presence_prefix: str
    local_keys: frozenset[str]
    here: frozenset[str]
    senders: dict[str, tuple[str, str]]
    rejoin: bool = False

    def run_of(self, zid: str) -> tuple[str, str] | None:
        """The run (id, in words) of the pipeline's process whose Zenoh session is ``zid``, None if there is none
        now (:func:`flowcore.runtime.runs.run_of`)."""
        return run_of(self.session, self.presence_prefix, zid)


def senders_of(pipeline: Pipeline) -> dict[str, tuple[str, str]]:
    """Key -> the operator of ``pipeline`` that publishes it, in words, and its ``on_error``."""
    return {
        key: (f"operator '{node.name}' (output '{port}')", node.spec.on_error)
        for node in pipeline.nodes
        for port, key in node.output_keys.items()
    }
