"""The recorder of a ``flow run`` (:func:`for_run`): a :class:`RecorderProcess`, a tap in a process of its own, whose
child (:func:`main`) writes the frames it is fed (see :mod:`flowcore.recorder`)."""

from __future__ import annotations

import base64
import json
import sys
import threading
from pathlib import Path
from typing import Callable

import zenoh

from flowcore.files import MCAP, replaced_note
from flowcore.pipeline import Pipeline, recording_group_among, run_inputs
from flowcore.recorder.tracks import Track, close_writer, open_writer, report_of
from flowcore.recording import RecordingError, RecordingWriter, versions_metadata
from flowcore.tap import TapProcess, frames, leave, say
from flowcore.wire import DATA, END

PIPELINE_ATTACHMENT = "pipeline.yaml"


class RecorderProcess(TapProcess):
    """The recorder of a run, in a process of its own fed like every tap (:mod:`flowcore.tap`): the MCAP writer,
    Python, no longer shares the pipeline's GIL (what sharing it cost: docs/performance.md, "Recording and
    replay"), and a pipeline killed, even by kill -9, leaves a complete file (the child finishes it at end of file).

    Parameters: ``session`` the pipeline's session; ``path`` the MCAP file; ``types`` the keys recorded ->
    their message types; ``local`` the keys this process's operators publish; ``until_ended`` the keys after
    whose end of stream the recording is finished; ``attachments``, ``metadata``, ``flush_interval_s`` and
    ``inputs`` as for :class:`~flowcore.recording.RecordingWriter`; ``run_of`` and ``log`` as for
    :class:`~flowcore.tap.TapProcess`: a key published elsewhere is recorded from one run only. A file that cannot be written (or must not be:
    :mod:`flowcore.files`) raises RecordingError here.
    """

    def __init__(
        self,
        session: zenoh.Session,
        path,
        types: dict[str, str],
        *,
        local: set[str],
        until_ended: list[str],
        attachments: dict[str, bytes],
        metadata: dict[str, dict[str, str]],
        flush_interval_s: float = 1.0,
        inputs: dict[str, str] | None = None,
        run_of: Callable[[str], tuple[str, str] | None] | None = None,
        log: Callable[[str], None] | None = None,
    ):
        self.path = Path(path)
        spec = {
            "path": str(path),
            "inputs": inputs or {},
            "types": types,
            "until_ended": until_ended,
            "metadata": metadata,
            "flush_interval_s": flush_interval_s,
            "attachments": {name: base64.b64encode(data).decode() for name, data in attachments.items()},
        }
        super().__init__(
            session,
            "flowcore.recorder",
            spec,
            list(types),
            local=local,
            until_ended=until_ended,
            what="the recorder's process",
            errors=lambda kind: RecordingError,
            report=f"recorder: {self.path}",
            run_of=run_of,
            log=log,
        )
        self.tokens: list[zenoh.LivelinessToken] = []  # its inputs, for flow info (for_run declares them)

    @property
    def lost(self) -> int:
        """Samples that never reached the recorder (sequence gaps), once it has finished."""
        return self.final.get("lost", 0)


def main() -> None:
    """The child of a :class:`RecorderProcess`: write the frames on standard input to the MCAP file its first
    line (a JSON spec) names, until end of file; flush at least every ``flush_interval_s`` even when idle. At end
    of file with no frame read, not even :data:`~flowcore.tap.GO`'s (the run never started), it removes its file:
    the one at the path stays."""
    stdin = sys.stdin.buffer
    spec = json.loads(stdin.readline())
    path = Path(spec["path"])
    try:
        writer = open_writer(
            spec["path"],
            metadata=spec["metadata"],
            flush_interval_s=spec["flush_interval_s"],
            inputs=spec["inputs"],
            attachments={name: base64.b64decode(data) for name, data in spec["attachments"].items()},
        )
    except RecordingError as error:
        say({"error": str(error), "kind": "RecordingError"})
        return
    say({})
    tracks = [Track(key, index, type_name) for index, (key, type_name) in enumerate(spec["types"].items())]
    unended = set(spec["until_ended"])
    writing = threading.Lock()  # one frame at a time; the flusher waits in between
    finished = threading.Event()

    def flush_when_idle() -> None:
        while not finished.wait(spec["flush_interval_s"]):
            with writing:
                writer.flush()

    threading.Thread(target=flush_when_idle, daemon=True).start()
    went = threading.Event()
    failure = _write_frames(stdin, writer, tracks, unended, writing, went.set)
    finished.set()
    if not went.is_set():
        with writing:
            writer.discard()
        say({"report": f"recorder: nothing recorded, the run did not start; {path} is as it was", "failure": None})
        leave()
    with writing:
        closing, kept = close_writer(writer, complete=failure is None)
        failure = failure or closing
    say(
        {
            "report": report_of(path, tracks, failure, unended, writer.rescued, kept),
            "failure": failure,
            "lost": sum(track.lost for track in tracks),
        }
    )
    leave()


def _write_frames(
    stdin,
    writer: RecordingWriter,
    tracks: list[Track],
    unended: set[str],
    writing: threading.Lock,
    went: Callable[[], None],
) -> str | None:
    """Write the frames on ``stdin`` until end of file, each sample to the key of its subscription's track, one
    frame at a time under ``writing`` (the idle flusher's lock); ``unended`` loses each key that ends; ``went`` as
    for :func:`~flowcore.tap.frames`. None, or why it stopped early: a full disk, or a fault (the parent then lets
    go of the keys, and the file is closed)."""
    try:
        for index, headers, payloads in frames(stdin, went):
            track = tracks[index]
            with writing:
                for (kind, time_ns, seq, _), payload in zip(headers, payloads):
                    track.follow(seq)
                    if kind == DATA:
                        try:
                            writer.write(track.key, track.type_name, payload, time_ns)
                        except RecordingError as error:
                            track.skip(str(error))
                            continue
                        track.recorded += 1
                    elif kind == END:
                        unended.discard(track.key)
    except Exception as error:
        return f"{type(error).__name__}: {error}"
    return None


def recording_group_of(pipeline: Pipeline) -> str:
    """The group whose process records the pipeline's ``record:`` section and shows its views
    (:func:`~flowcore.pipeline.model.recording_group_among` its groups)."""
    return recording_group_among(pipeline.groups)


def pipeline_keys(pipeline: Pipeline, expressions: list[str]) -> list[str]:
    """The pipeline's own keys (published or external) that ``expressions`` match: a run records its own
    streams, never another pipeline's that happens to share the network (``**`` with no namespace)."""
    matches = [zenoh.KeyExpr(expression) for expression in expressions]
    known = pipeline.all_key_types().keys()
    return sorted(key for key in known if any(m.intersects(zenoh.KeyExpr(key)) for m in matches))


def for_run(
    pipeline: Pipeline,
    session: zenoh.Session,
    groups: list[str],
    record_path: str | None,
    local: set[str],
    log: Callable[[str], None],
) -> RecorderProcess | None:
    """The recorder of one ``flow run`` process, in a process of its own (:class:`RecorderProcess`), or None.

    ``record_path`` (``flow run --record PATH``) records every key of the pipeline there; otherwise the
    pipeline's ``record:`` section is recorded by the process of :func:`recording_group_of` (its keys relative
    to the namespace). The ``local`` keys, published by this process's operators, are handed over by them; the
    others come from ``session``, each from one run only: another run's samples of the key (or another program's
    that numbers them as flowcore does) are left out, said and counted in its report. It finishes once every pipeline key it records has ended. Its keys are announced
    as its inputs, for ``flow info`` (:func:`~flowcore.runtime.runs.announce_recorder`).
    """
    from flowcore.runtime.runs import announce_recorder, presence_prefix, run_of  # the runtime imports this module

    spec = pipeline.spec
    types, published = pipeline.all_key_types(), pipeline.key_types()
    if record_path is not None:
        path, expressions = record_path, sorted(types)
    elif spec.record is not None and recording_group_of(pipeline) in groups:
        path, expressions = spec.record.path, [pipeline.key(key) for key in spec.record.keys]
    else:
        return None
    keys = pipeline_keys(pipeline, expressions)
    metadata = {
        "versions": versions_metadata(),
        "recorder": {"pipeline": spec.name, "file": pipeline.path, "keys": " ".join(expressions)},
    }
    replaced = replaced_note(path, MCAP)  # said before the recorder starts writing
    recorded = {key: types[key] for key in keys}
    recorder = RecorderProcess(
        session,
        path,
        recorded,
        local=local,
        until_ended=[key for key in keys if key in published],
        attachments={PIPELINE_ATTACHMENT: pipeline.source.encode()},
        metadata=metadata,
        inputs=run_inputs(pipeline.spec, pipeline.path),
        run_of=lambda zid: run_of(session, presence_prefix(pipeline), zid),
        log=log,
    )
    recorder.tokens = announce_recorder(session, pipeline, recorded)
    log(f"recording {', '.join(expressions)} to {path}{replaced}")
    return recorder
