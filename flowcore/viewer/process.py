"""The live Rerun views of a run, in a process of their own: the pipeline's GIL never maps a sample.

The parent (:class:`ViewerProcess`) feeds the child (:func:`main`) the samples of the keys shown, as every tap is
fed (:mod:`flowcore.tap`); the child gives them to a :class:`~flowcore.viewer.sink.RerunSink`, which decodes, maps
and sends them, and shows the data samples. At end of file it shows what it has and finishes the views, so the
.rrd is complete. A problem the sink finds at start (no display to spawn on, no viewer at a URL, a blueprint
naming unknown keys) comes back as the same exception, raised by the constructor, before any operator exists.
"""

from __future__ import annotations

import json
import os
import sys
import threading

import zenoh

from flowcore.tap import TapProcess, frames, leave, say
from flowcore.wire import DATA

NICENESS = 10
"""The views run below the pipeline's priority: where both want a core, the pipeline's operators get it and the
views catch up after (a full pipe makes the parent wait, so nothing is lost)."""


class ViewerProcess(TapProcess):
    """The parent's handle on the child that shows ``shown`` (key -> message type) in Rerun; a tap of the run.

    Parameters: ``session`` the pipeline's session; ``config`` the :class:`~flowcore.viewer.config.RerunConfig`
    (keys in full); ``local`` the keys this process's operators publish; ``until_ended`` the keys after whose end
    of stream the views are finished; ``name`` the recording's name. ``url`` is where a viewer opens the views in
    mode serve. ``inputs``: the files the run reads, described; the .rrd saved is never one of them.
    """

    def __init__(
        self,
        session: zenoh.Session,
        config,
        shown: dict[str, str],
        *,
        local: set[str] = frozenset(),
        until_ended: list[str],
        name: str,
        inputs: dict[str, str] | None = None,
    ):
        spec = {"config": config.model_dump(mode="json"), "shown": shown, "name": name, "inputs": inputs or {}}
        super().__init__(
            session,
            "flowcore.viewer.process",
            spec,
            list(shown),
            local=local,
            until_ended=until_ended,
            what="the views' process",
            errors=_error_class,
            report=f"rerun: views of {len(shown)} key{'s' * (len(shown) != 1)} "
            f"({config.mode} {config.path or config.url or ''})",
        )
        self.url = self.ready.get("url")


def _error_class(name: str) -> type[Exception]:
    from flowcore import viewer

    return getattr(viewer, name, None) or viewer.RerunError


# --- the child -------------------------------------------------------------------------------------------


def main() -> None:
    """The child: show the frames on standard input, as its first line (a JSON spec) says, until end of file."""
    stdin = sys.stdin.buffer
    spec = json.loads(stdin.readline())
    os.nice(NICENESS)
    from flowcore.viewer import BlueprintError, RerunConfig, RerunError, RobotError
    from flowcore.viewer.sink import RerunSink

    config = RerunConfig.model_validate(spec["config"])
    keys = list(spec["shown"].items())
    try:
        sink = RerunSink(config, spec["shown"], name=spec["name"], inputs=spec["inputs"])
    except (BlueprintError, RerunError, RobotError) as error:
        say({"error": str(error), "kind": type(error).__name__})
        return
    say({"url": sink.url})
    failure, went = None, threading.Event()
    try:
        for index, headers, payloads in frames(stdin, went.set):
            data = [(payload, time_ns) for (kind, time_ns, _, _), payload in zip(headers, payloads) if kind == DATA]
            if data:  # not watermarks, ends
                shown_payloads, times = zip(*data)
                sink.feed_many(*keys[index], list(shown_payloads), list(times))
    except Exception as error:  # the viewer went away, or a fault: the parent finds the pipe closed and lets go
        failure = str(error) if isinstance(error, RerunError) else f"{type(error).__name__}: {error}"
    if not went.is_set():  # the run never started: no .rrd, an earlier one stays
        sink.close(kept=False)
        say({"report": "rerun: nothing shown, the run did not start", "failure": None})
        leave()
    try:
        sink.close()  # what came is shown, and the .rrd is complete
    except RerunError as error:
        failure = failure or str(error)
    where = config.path or sink.url or config.url or config.mode
    taken = f"{sink.fed} sample{'s' * (sink.fed != 1)} on {len(keys)} key{'s' * (len(keys) != 1)}"
    lines = [
        f"rerun: {taken} fed to the views; {failure}" if failure else f"rerun: {taken} shown ({config.mode} {where})"
    ]
    lines += [f"rerun: {problem}" for problem in sink.problems.values()] + [f"rerun: {note}" for note in sink.notes]
    say({"report": "\n".join(lines), "failure": failure})
    leave()  # the views are complete


if __name__ == "__main__":
    main()
