"""Whose samples of a key a reader takes when two producers publish it (:class:`Stream`): an input's, and a
recorder's for the keys it subscribes to (:class:`Streams`: a run's recorder, :mod:`flowcore.tap`, and ``flow
record``'s). Two runs that share a key would otherwise mix their streams in what the operator is handed, or in the
recording, with nothing said."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import zenoh

NOBODY = "no run of this pipeline"  # what a Zenoh session that announces no run of the pipeline is


@dataclass(slots=True, eq=False)
class Stream:
    """Whose samples of one key are taken (an input's, a run's recorder's): those of the run that sent the first,
    from any of its processes; another run's, or another program's that numbers its samples as flowcore does, are
    left out and counted (:attr:`foreign`). A producer is known by its Zenoh session, which stamps its samples; a
    group started anew is a new session of the same run, or of a run of its own once the first producer's process
    has gone. A plain client's sample (no header) makes no claim to the stream and is taken."""

    checking: bool = field(default=True, init=False)
    """Whether the next sample's producer is looked at (the first's, and all once two speak)."""
    producer: tuple[str, str] | None = field(default=None, init=False)
    """The run whose samples it takes (run id, in words)."""
    producer_zid: str = field(default="", init=False)
    """And the Zenoh session of its process that sent them last."""
    producer_id: zenoh.ZenohId | None = field(default=None, init=False)
    """The same session's id as Zenoh gives it: what every sample's stamp is compared with (:meth:`theirs`)."""
    producers: dict[str, tuple[str, str]] = field(default_factory=dict, init=False)
    """Zenoh session id -> the run of the process it is."""
    foreign: dict[tuple[str, str], int] = field(default_factory=dict, init=False)
    """Another run that publishes its key -> its samples left out."""
    replaced: set[tuple[str, str]] = field(default_factory=set, init=False)
    """The producers whose stream gave way to another's, taken for gone: one that sends again had not gone."""
    next_seq: int = field(default=0, init=False)
    """The sequence number its next sample should have, where :class:`Streams` reads it (an input keeps its own)."""

    def other_run(
        self, zsample: zenoh.Sample, run_of: Callable[[str], tuple[str, str] | None], nobody: str = NOBODY
    ) -> tuple[str, str] | None:
        """None when ``zsample`` is of the run whose stream is taken (or the first, or a plain client's); else the
        other run it is of (id, in words), its sample counted in :attr:`foreign`. ``run_of``: the run of a Zenoh
        session's process (:func:`flowcore.runtime.runs.run_of`), None if there is none now; ``nobody``: what a
        session of no run is, in words. Looked at for the first sample, for one out of sequence (:attr:`checking`
        says whether every one must be) and for one that another session stamped (:meth:`theirs`): a second producer
        whose numbers follow on from the first's is not taken for it. A sample that no look can place, its session
        closed (the run is stopping), is taken as it would have been without the check, not lost."""
        stamp = zsample.timestamp
        if stamp is None or zsample.attachment is None:
            return None
        zid = str(stamp.get_id())
        try:
            run = self.producers.get(zid) or run_of(zid) or (zid, f"Zenoh session {zid} ({nobody})")
            self.producers[zid] = run
            if (
                self.producer is not None
                and run[0] != self.producer[0]
                and run not in self.foreign
                and run not in self.replaced
            ):
                self._look_again(run_of)  # a second producer: is the first still there, and whose is it?
        except zenoh.ZError:
            return None
        if self.producer is None or run[0] == self.producer[0]:
            # its producer's process, or one of its run; or a new run's, the first having gone (a group started anew)
            self.producer, self.producer_zid, self.producer_id, self.checking = run, zid, stamp.get_id(), False
            return None
        self.checking = True
        self.foreign[run] = self.foreign.get(run, 0) + 1
        return run

    def theirs(self, zsample: zenoh.Sample) -> bool:
        """Whether ``zsample`` was stamped by another Zenoh session than the one whose samples were taken last (a
        plain client's, unstamped, is not): the look on every sample that is in sequence, one comparison of ids."""
        stamp = zsample.timestamp
        return stamp is not None and stamp.get_id() != self.producer_id

    def _look_again(self, run_of: Callable[[str], tuple[str, str] | None]) -> None:
        """Look at the producer whose stream is taken once more: one whose run an earlier look missed (its token
        was not there yet) is its run's from now on; one of no run now (a run's process that has gone, a group
        started anew by hand, or a program, which no token tells gone) gives way (None: the next producer's stream
        is taken), and if it sends again it is a second producer."""
        current = run_of(self.producer_zid)
        if current is not None:
            self.producer = self.producers[self.producer_zid] = current
        else:
            self.replaced.add(self.producer)
            self.producer = None


class Streams:
    """The keys a recorder subscribes to, each kept to one run's samples (a :class:`Stream` each): another run's are
    left out, the first of them said to ``log`` and all counted for the report.

    ``what`` names the recorder in its lines ("the recorder's process"); ``run_of`` and ``nobody`` as for
    :meth:`Stream.other_run`."""

    def __init__(
        self,
        what: str,
        run_of: Callable[[str], tuple[str, str] | None],
        log: Callable[[str], None] | None,
        nobody: str = NOBODY,
    ):
        self.what, self.run_of, self.log, self.nobody = what, run_of, log, nobody
        self.streams: dict[str, Stream] = {}

    def left_out(self, key: str, zsample: zenoh.Sample, seq: int) -> bool:
        """Whether the sample of ``key`` numbered ``seq`` is another run's than the one whose stream is taken
        (looked at for the first, for one out of sequence and for one another session stamped, as an input does)."""
        stream = self.streams.get(key) or self.streams.setdefault(key, Stream())
        expected, stream.next_seq = stream.next_seq, seq + 1
        if not (stream.checking or seq != expected or stream.theirs(zsample)):
            return False
        if (run := stream.other_run(zsample, self.run_of, self.nobody)) is None:
            return False
        if stream.foreign[run] == 1 and self.log is not None:
            self.log(
                f"{self.what}: key '{key}' has samples from two producers: {stream.producer[1]}, whose stream it "
                f"takes, and {run[1]}; the second's are left out and counted. Two runs share the key: give one "
                f"another namespace (flow run --namespace NAME)"
            )
        return True

    @property
    def count(self) -> int:
        """The samples left out as another run's."""
        return sum(sum(stream.foreign.values()) for stream in self.streams.values())

    def lines(self) -> list[str]:
        """A line for the report per key and other run whose samples were left out."""
        return [
            f"{self.what}: left out {count} sample{'s' * (count != 1)} on '{key}' of {run[1]}, which publishes the key "
            f"too (it took "
            f"{stream.producer[1]}'s)"
            for key, stream in self.streams.items()
            for run, count in stream.foreign.items()
        ]
