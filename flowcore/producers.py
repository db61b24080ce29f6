"""Whose samples of a key a reader takes when two producers publish it (:class:`Stream`): an input's, and a run's
recorder's for the keys it subscribes to (:mod:`flowcore.tap`). Two runs that share a key would otherwise mix their
streams in what the operator is handed, or in the recording, with nothing said."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import zenoh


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
    producers: dict[str, tuple[str, str]] = field(default_factory=dict, init=False)
    """Zenoh session id -> the run of the process it is."""
    foreign: dict[tuple[str, str], int] = field(default_factory=dict, init=False)
    """Another run that publishes its key -> its samples left out."""

    def other_run(
        self, zsample: zenoh.Sample, run_of: Callable[[str], tuple[str, str] | None]
    ) -> tuple[str, str] | None:
        """None when ``zsample`` is of the run whose stream is taken (or the first, or a plain client's); else the
        other run it is of (id, in words), its sample counted in :attr:`foreign`. ``run_of``: the run of a Zenoh
        session's process (:func:`flowcore.runtime.runs.run_of`), None if there is none now. Looked at for the first sample and for one
        out of sequence (:attr:`checking` says whether every one must be)."""
        stamp = zsample.timestamp
        if stamp is None or zsample.attachment is None:
            return None
        zid = str(stamp.get_id())
        run = self.producers.get(zid)
        if run is None:
            run = self.producers[zid] = run_of(zid) or (zid, f"Zenoh session {zid} (no run of this pipeline)")
        if (
            self.producer is None
            or run[0] == self.producer[0]
            or (run not in self.foreign and run_of(self.producer_zid) is None)
        ):
            # its producer's process, or one of its run; or a new run's, the first having gone (a group started anew)
            self.producer, self.producer_zid, self.checking = run, zid, False
            return None
        self.checking = True
        self.foreign[run] = self.foreign.get(run, 0) + 1
        return run
