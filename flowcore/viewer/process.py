"""The live Rerun views of a run, in a process of their own: the pipeline's GIL never maps a sample.

Decoding, mapping and batching every sample in the pipeline's process took its Python threads' time (the
pipeline kept 0.42-0.49x its throughput with the views attached). Here a child process subscribes to the keys
shown, over Zenoh on loopback, feeds them through the same lossless tap as a recording
(:class:`~flowcore.recorder.Recorder`) into a :class:`~flowcore.viewer.sink.RerunSink`, and writes or sends the
views; the pipeline's process only publishes to one more subscriber, which Zenoh serves from its own threads.
Measured with ``python -m benchmarks.rerun``: a replay at rate max now keeps 0.55-0.70x with the views attached.

The parent (:class:`ViewerProcess`) starts the child with a JSON line on its standard input and waits until the
child's subscriptions have reached its own session. Its standard input is the child's lifeline: closing it (a
finished or stopped run, or a parent that died) makes the child write what is queued, finish the views and
exit, so nothing hangs and the .rrd is complete. The child runs in a session of its own, so a Ctrl-C at the
terminal reaches only the parent, which then closes that lifeline. A problem the sink finds at start (no display to spawn on, no
viewer at a URL, a blueprint naming unknown keys) comes back as the same exception, raised by the constructor.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time

import zenoh

READY_TIMEOUT_S = 60.0  # importing rerun and opening a session take about 1-2 s; a loaded machine more
NICENESS = 10
"""The views run below the pipeline's priority: where both want a core, the pipeline's operators get it and the
views catch up after (a full queue still blocks the publisher, so nothing is lost). Measured: the replay at max
kept 0.64-0.77x with the views at this niceness, 0.62-0.71x at the pipeline's own."""


class ViewerProcess:
    """The parent's handle on the child that shows ``keys`` in Rerun; it behaves like a recorder tap.

    Parameters: ``session`` the pipeline's session (it listens on ``endpoint``, where the child connects);
    ``config`` the :class:`~flowcore.viewer.config.RerunConfig` (keys in full); ``shown`` key -> message type
    of the keys shown; ``types`` key -> type for keys whose samples carry no flowcore encoding; ``until_ended``
    the keys after whose end of stream the views are finished; ``name`` the recording's name. ``url`` is where
    a viewer opens the views in mode serve.
    """

    def __init__(self, session: zenoh.Session, endpoint: str, config, shown: dict[str, str], *,
                 types: dict[str, str], until_ended: list[str], name: str):
        self.failure: str | None = None  # why the views stopped early (a viewer that went away), if they did
        self._report = f"rerun: views of {len(shown)} keys ({config.mode} {config.path or config.url or ''})"
        self.done = threading.Event()
        self._child = subprocess.Popen([sys.executable, "-m", "flowcore.viewer.process"], stdin=subprocess.PIPE,
                                       stdout=subprocess.PIPE, text=True, start_new_session=True)
        spec = {"endpoint": endpoint, "config": config.model_dump(mode="json"), "shown": shown, "types": types,
                "until_ended": until_ended, "name": name}
        self._child.stdin.write(json.dumps(spec) + "\n")
        self._child.stdin.flush()
        reply = self._reply()
        if "error" in reply:
            self._child.wait()
            raise _error_class(reply["kind"])(reply["error"])
        self.url = reply.get("url")
        self._watcher = threading.Thread(target=self._watch, name="flowcore:viewer", daemon=True)
        self._await_subscriptions(session, reply["token"])

    def _reply(self) -> dict:
        line = self._child.stdout.readline()
        if not line:
            code = self._child.wait()
            raise _error_class("RerunError")(f"the Rerun views' process exited with code {code} before it was ready "
                                             "(its error is above)")
        return json.loads(line)

    def _await_subscriptions(self, session: zenoh.Session, token: str) -> None:
        """Wait until the child's liveliness token, declared after its subscribers, is seen here."""
        deadline = time.monotonic() + READY_TIMEOUT_S
        while not any(reply.ok is not None for reply in session.liveliness().get(token, timeout=0.5)):
            if time.monotonic() > deadline or self._child.poll() is not None:
                self._child.kill()
                self._child.wait()
                raise _error_class("RerunError")(
                    f"the Rerun views' process did not reach the pipeline's session within {READY_TIMEOUT_S:.0f} s; "
                    "check that loopback TCP is allowed and that the pipeline's zenoh: section does not forbid it, "
                    "or run without views and convert the recording later with `flow view FILE.mcap`")
            time.sleep(0.01)

    def start(self) -> None:
        self._watcher.start()

    def _watch(self) -> None:
        """Collect the child's report and note its end (it ends by itself once every shown key has ended)."""
        last = self._child.stdout.read().strip().splitlines()
        code = self._child.wait()
        if last:
            reply = json.loads(last[-1])
            self._report, self.failure = reply["report"], reply["failure"]
        elif code:
            self.failure = f"the views' process exited with code {code} (its error is above)"
        self.done.set()

    @property
    def awaiting_ends(self) -> bool:
        return not self.done.is_set()

    def close(self, timeout: float | None = 30.0) -> None:
        """Tell the child to finish (what is queued is still shown) and wait until the views are complete."""
        try:
            self._child.stdin.close()
        except BrokenPipeError:  # the child has gone already
            pass
        if self._watcher.is_alive():
            self._watcher.join(timeout)
        try:
            self._child.wait(timeout)
        except subprocess.TimeoutExpired:
            self._child.kill()
            self._child.wait()

    def report(self) -> str:
        return self._report


def _error_class(name: str) -> type[Exception]:
    from flowcore import viewer

    return getattr(viewer, name, None) or viewer.RerunError


# --- the child -------------------------------------------------------------------------------------------


def main() -> None:
    """The child: show the keys of the JSON spec on standard input until they end or standard input closes."""
    spec = json.loads(sys.stdin.readline())
    os.nice(NICENESS)
    from flowcore import bus, recorder
    from flowcore.viewer import BlueprintError, RerunConfig, RerunError, RobotError
    from flowcore.viewer.sink import RerunSink

    session = bus.open_session({"connect": {"endpoints": [spec["endpoint"]]}, "listen": {"endpoints": []}})
    config = RerunConfig.model_validate(spec["config"])
    try:
        sink = RerunSink(config, spec["shown"], name=spec["name"])
    except (BlueprintError, RerunError, RobotError) as error:
        _say({"error": str(error), "kind": type(error).__name__})
        session.close()
        return
    tap = recorder.Recorder(session, config.path or ".", sorted(spec["shown"]), types=spec["types"],
                            until_ended=spec["until_ended"], writer=sink)
    key = f"@flowcore/viewer/{session.zid()}"
    token = session.liveliness().declare_token(key)
    _say({"token": key, "url": sink.url})
    tap.start()
    threading.Thread(target=lambda: (sys.stdin.read(), tap.stop()), daemon=True).start()
    tap.done.wait()
    tap.close()
    token.undeclare()
    _say({"report": tap.report(), "failure": tap.failure})
    session.close()


def _say(message: dict) -> None:
    sys.stdout.write(json.dumps(message) + "\n")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
