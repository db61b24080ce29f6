"""The ``flow`` command line: run, validate, operators, echo, hz, record, replay, inspect, view, recover, router,
import, sweep.

Exit codes: 0 success, 1 runtime failure, 2 invalid pipeline or usage; 128 + the signal's number for a run a
signal cut short, as a shell reports it: 130 Ctrl-C, 143 SIGTERM (``flow run``, ``flow replay``, which end by
themselves); and 141 (SIGPIPE) for any command whose reader closed its output (``flow inspect FILE | head -1``),
which ends it quietly, as it ends a Unix tool. The commands that run until Ctrl-C (echo, hz, record, router) end
with 0 on it or on SIGTERM, as tcpdump does: that is how they are meant to end.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import threading
import time
from collections import defaultdict
from pathlib import Path

import yaml
import zenoh

from flowcore import __version__, bus, files, importing, messages, pipeline, recording, registry
from flowcore.recording import RecordingError
from flowcore.wire import DATA, END, received, type_of_encoding

OK, FAILED, INVALID = 0, 1, 2
CLOSED_OUTPUT = 128 + signal.SIGPIPE  # a command whose reader closed its output, as a shell reports SIGPIPE
STOP_LOOK_S = 0.2  # how often a command that runs until Ctrl-C looks whether it was stopped


def _load(path: str) -> pipeline.Pipeline | None:
    try:
        return pipeline.load(path)
    except pipeline.PipelineError as error:
        _told(error, path)
        return None


def _told(error: pipeline.PipelineError, path: str) -> int:
    """Print every problem of the pipeline at ``path``, and that nothing was started; the exit code."""
    print(error, file=sys.stderr)
    count = len(error.problems)
    print(f"{path}: {count} problem{'s' * (count != 1)}; nothing was started", file=sys.stderr)
    return INVALID


def cmd_run(args) -> int:
    from flowcore.api import RunRefused, assignment, cli_words, prepare
    from flowcore.runtime import run_pipeline

    try:
        overrides = dict(assignment(text) for text in args.set or [])
    except ValueError as error:
        print(f"flow run --set: {error}", file=sys.stderr)
        return INVALID
    try:  # what flowcore.run checks too (flowcore.api)
        loaded = prepare(
            args.pipeline,
            overrides,
            groups=args.group,
            namespace=args.namespace,
            connect=args.connect,
            record=args.record,
            said=cli_words,
        )
    except pipeline.PipelineError as error:
        return _told(error, args.pipeline)
    except RunRefused as error:
        print(error, file=sys.stderr)
        return INVALID
    destination = _rerun_destination(args.rerun)
    if isinstance(destination, str):
        print(f"flow run --rerun: {destination}", file=sys.stderr)
        return INVALID
    if args.spawn_groups:
        return _spawn_groups(loaded, args)
    try:
        return run_pipeline(
            loaded,
            args.group,
            summary=not args.quiet,
            record_path=args.record,
            rerun=destination,
            supervised=args.supervised,
            rejoin=args.rejoin,
            summary_to=args.summary_to,
            run_id=args.run_id,
        )
    except _run_conflict() as error:
        print(f"{args.pipeline}: {error}", file=sys.stderr)
        return INVALID
    except _view_errors() as error:
        print(f"{args.pipeline}: rerun: {error}", file=sys.stderr)
        return INVALID
    except bus.BusError as error:
        print(f"{args.pipeline}: {error}", file=sys.stderr)
        return FAILED
    except RecordingError as error:
        print(f"{args.pipeline}: {error}", file=sys.stderr)
        return INVALID


def _spawn_groups(loaded: pipeline.Pipeline, args) -> int:
    """``flow run --spawn-groups``: every group in a process of its own, under one supervisor."""
    from flowcore.runtime.supervisor import Supervisor, SupervisorError

    if args.group:
        print("flow run --spawn-groups runs every group; leave --group out", file=sys.stderr)
        return INVALID
    try:
        supervisor = Supervisor(
            loaded, args.record, args.rerun, args.connect, summary=not args.quiet, namespace=args.namespace
        )
    except SupervisorError as error:
        print(f"{args.pipeline}: {error}", file=sys.stderr)
        return INVALID
    supervisor.common += [word for text in args.set or [] for word in ("--set", text)]  # every group's parameters
    try:
        return supervisor.run()
    except _run_conflict() as error:
        print(f"{args.pipeline}: {error}", file=sys.stderr)
        return INVALID
    except bus.BusError as error:
        print(f"{args.pipeline}: {error}", file=sys.stderr)
        return FAILED


def _run_conflict() -> type[Exception]:
    from flowcore.runtime.runs import RunConflict

    return RunConflict


def _view_errors() -> tuple[type[Exception], ...]:
    from flowcore.viewer import BlueprintError, RerunError, RobotError

    return BlueprintError, RerunError, RobotError


def _rerun_destination(words: list[str] | None) -> tuple[str, str | None] | str | None:
    """``--rerun save PATH | spawn | serve | connect URL`` as (mode, target), or what is wrong with it."""
    if not words:
        return None
    mode, target = words[0], (words[1] if len(words) > 1 else None)
    if mode not in ("save", "spawn", "serve", "connect") or len(words) > 2:
        return f"expected save [PATH] | spawn | serve | connect [URL], got {' '.join(words)}"
    if target is not None and mode in ("spawn", "serve"):
        return f"{mode} takes no path or URL (got {target})"
    return mode, target


def cmd_view(args) -> int:
    from flowcore.progress import ProgressBar
    from flowcore.viewer.config import RerunConfig
    from flowcore.viewer.convert import view
    from flowcore.viewer.recorded import recorded_config
    from flowcore.viewer.screenshot import ScreenshotError, screenshot
    from flowcore.viewer.sink import has_display

    source = Path(args.file)
    inputs = {args.file: "the file it views"}
    if source.suffix == ".rrd":
        rrd = source
        if given := [
            flag for flag, value in (("--spawn", args.spawn), ("--connect", args.connect), ("-o", args.output)) if value
        ]:
            print(
                f"flow view {rrd}: {' and '.join(given)} convert{'s' * (len(given) == 1)} a .mcap recording; an "
                f".rrd is Rerun's own file: open it with `rerun {rrd}` (or `flow view {rrd} --screenshot PNG`)",
                file=sys.stderr,
            )
            return INVALID
        if not rrd.exists():
            print(f"{rrd}: no such file; give an existing .rrd, or the .mcap recording to convert", file=sys.stderr)
            return INVALID
        if not args.screenshot:
            print(
                f"flow view {rrd}: an .rrd is Rerun's own file, already views; open it with `rerun {rrd}`, or "
                f"picture it with `flow view {rrd} --screenshot {rrd.with_suffix('.png')}`",
                file=sys.stderr,
            )
            return INVALID
        if _screenshot_refused(args.screenshot, inputs):
            return INVALID
    else:
        if args.spawn and not has_display():  # the sink's own refusal names flow run's modes
            print(
                f"flow view --spawn needs a display and neither DISPLAY nor WAYLAND_DISPLAY is set; leave --spawn "
                f"out to write {args.output or source.with_suffix('.rrd')} (open it later with `rerun FILE.rrd`), "
                f"or give --connect URL (a viewer running elsewhere) or --screenshot PNG",
                file=sys.stderr,
            )
            return INVALID
        config = recorded_config(source) or RerunConfig()
        if args.spawn:
            config = config.with_destination("spawn")
        elif args.connect:
            config = config.with_destination("connect", args.connect)
        else:
            output = args.output or str(source.with_suffix(".rrd"))
            try:
                files.check(output, files.RRD, inputs, what="flow view -o" if args.output else "flow view")
            except files.WriteRefused as error:
                print(error, file=sys.stderr)
                return INVALID
            if files.replaces(output):
                print(
                    f"flow view: {output} (an earlier .rrd) is replaced once the new one is complete", file=sys.stderr
                )
            config = config.with_destination("save", output)
            inputs[output] = "the .rrd it writes"
        if args.screenshot and _screenshot_refused(args.screenshot, inputs):  # before anything is converted
            return INVALID
        bar = [None]

        def progress(done: int, total: int) -> None:
            if bar[0] is None and ProgressBar.wanted(sys.stderr):
                bar[0] = ProgressBar(sys.stderr, source.name, 0, total, scale=1, unit="samples")
            if bar[0] is not None:
                bar[0].update(done, done, time.monotonic())

        try:
            report = view(source, config, progress=progress)
        except (RecordingError, *_view_errors()) as error:
            print(error, file=sys.stderr)
            return INVALID
        if bar[0] is not None:
            bar[0].close()
        print(report)
        rrd = report.rrd
    if args.screenshot:
        if rrd is None:
            print("flow view --screenshot needs an .rrd: leave out --spawn/--connect", file=sys.stderr)
            return INVALID
        try:
            print(f"screenshot: {screenshot(rrd, args.screenshot, inputs=inputs)}")
        except ScreenshotError as error:
            print(error, file=sys.stderr)
            return FAILED
    return OK


def _screenshot_refused(png: str, inputs: dict[str, str]) -> bool:
    """Whether ``flow view --screenshot PNG`` must not write ``png`` (one of ``inputs``, a folder, a file other than
    a PNG: :mod:`flowcore.files`); said in one line."""
    from flowcore.viewer.screenshot import ScreenshotError, check_target

    try:
        check_target(png, inputs)
    except ScreenshotError as error:
        print(f"flow view {error}", file=sys.stderr)
        return True
    return False


def cmd_validate(args) -> int:
    bad = 0
    for path in args.pipelines:
        loaded = _load(path)
        if loaded is None:
            bad += 1
        else:
            print(f"{path}: ok ({len(loaded.nodes)} operators, groups {', '.join(loaded.groups)})")
    return INVALID if bad else OK


def cmd_operators(args) -> int:
    if not args.name:
        for name in registry.names():
            try:
                doc = _summary(name)
            except registry.UnknownOperator as error:
                doc = f"(fails to load: {error})"
            print(f"{name:16} {doc}")
        return OK
    try:
        cls = registry.resolve(args.name)
    except registry.UnknownOperator as error:
        print(error, file=sys.stderr)
        return INVALID
    print(f"{args.name}: {cls.__module__}.{cls.__qualname__}\n")
    print((cls.__doc__ or "").strip().split("\n\n")[0] + "\n")
    try:
        inputs, outputs = cls.ports(cls.Params())
    except Exception:  # required parameters (a replay's path): its ports depend on them
        print("inputs, outputs: set by its parameters\n")
    else:
        print("inputs:  " + (", ".join(f"{p} ({t})" for p, t in inputs.items()) or "none"))
        print("outputs: " + (", ".join(f"{p} ({t})" for p, t in outputs.items()) or "none") + "\n")
    print("parameters:")
    for name, info in cls.Params.model_fields.items():
        default = "required" if info.is_required() else f"default {info.default!r}"
        print(f"  {name}: {_type_name(info.annotation)}, {default}\n      {info.description or ''}")
    return OK


def _summary(name: str) -> str:
    """The first line of operator ``name``'s docstring, read from its module's source where one entry point names
    it, without importing the module (so the listing imports no operator, nor what they need: torch, MuJoCo);
    from the class itself otherwise (one registered in this process, a class its module imports from elsewhere)."""
    import ast
    import importlib.util
    from importlib.metadata import entry_points

    entries = [entry for entry in entry_points(group=registry.GROUP) if entry.name == name]
    module, _, qualname = entries[0].value.partition(":") if len(entries) == 1 else ("", "", "")
    try:
        spec = importlib.util.find_spec(module) if module and "." not in qualname else None
        tree = ast.parse(Path(spec.origin).read_text(encoding="utf-8")) if spec and spec.origin else None
    except (ImportError, OSError, SyntaxError, UnicodeDecodeError, ValueError):
        tree = None
    found = [node for node in (tree.body if tree else []) if isinstance(node, ast.ClassDef) and node.name == qualname]
    doc = (ast.get_docstring(found[0]) if found else None) or registry.resolve(name).__doc__
    return (doc or "").strip().partition("\n")[0]


def _type_name(annotation) -> str:
    return annotation.__name__ if isinstance(annotation, type) else str(annotation).replace("typing.", "")


SILENT_S = 1.0  # how long a listener hears nothing before it says so
LISTENING = (
    "a key expression that brings nothing for a second is said once on stderr, and it listens on; hz prints a "
    "key's rate once it was heard for a whole window"
)


def _listen(args, on_sample) -> int:
    """Subscribe to ``args.keyexpr`` until Ctrl-C, ``--count`` samples or ``--duration``. ``on_sample`` is called
    for one sample at a time (Zenoh calls back on several threads), never after the count is reached, and says
    whether it counted; a key expression that brings nothing for :data:`SILENT_S` is said once on stderr, and the
    listener goes on listening (a pipeline may start later)."""
    try:
        session = bus.open_session()
    except bus.BusError as error:
        print(error, file=sys.stderr)
        return FAILED
    try:
        key = bus.key_expr(args.keyexpr)
    except ValueError as error:
        print(f"flow {args.command}: {error}", file=sys.stderr)
        session.close()
        return INVALID
    done, heard = threading.Event(), threading.Event()
    seen, code = [0], [OK]
    one_at_a_time = threading.Lock()

    def callback(zsample: zenoh.Sample) -> None:
        heard.set()
        with one_at_a_time:
            if done.is_set():  # the count is reached: what is still on its way is not shown
                return
            try:
                if on_sample(zsample):
                    seen[0] += 1
                    if args.count and seen[0] >= args.count:
                        done.set()
            except BrokenPipeError:  # its reader (head) has had enough
                code[0] = CLOSED_OUTPUT
                done.set()
            except Exception as error:  # Zenoh would print and swallow it
                print(f"flow: {error!r}", file=sys.stderr)
                done.set()

    subscriber = session.declare_subscriber(key, callback)
    deadline = None if args.duration is None else time.monotonic() + args.duration
    try:
        if not heard.wait(SILENT_S if deadline is None else min(SILENT_S, args.duration)) and (
            deadline is None or time.monotonic() < deadline
        ):
            print(
                f"flow {args.command}: nothing on '{args.keyexpr}' for {SILENT_S:g} s: nobody publishes it yet (a "
                f"pipeline's keys begin with its namespace; `flow echo '**'` shows every key); still listening, "
                f"Ctrl-C stops",
                file=sys.stderr,
                flush=True,
            )
        done.wait(None if deadline is None else max(0.0, deadline - time.monotonic()))
    except KeyboardInterrupt:  # how a listener is meant to end
        pass
    subscriber.undeclare()
    session.close()
    return code[0]


def cmd_echo(args) -> int:
    def show(zsample: zenoh.Sample) -> bool:
        kind, time_ns, _, _ = received(zsample, 0)
        key = str(zsample.key_expr)
        if kind == END:
            print(f"{key}: end of stream", flush=True)
            return False
        if kind != DATA:
            return False
        type_name = type_of_encoding(str(zsample.encoding))
        payload = zsample.payload.to_bytes()
        try:
            text = messages.text(messages.get(type_name).decode(payload)) if type_name else payload.decode()
        except (messages.InvalidPayload, KeyError, UnicodeDecodeError) as error:
            text = f"<{error}> {payload[:80]!r}"
        print(f"{key} @ {time_ns / 1e9:.6f} [{type_name or zsample.encoding}]: {text}", flush=True)
        return True

    return _listen(args, show)


def cmd_hz(args) -> int:
    """Each key's rate over the last window, every window; a key's first rate once it has been heard for a whole
    window (a window it was heard for only in part would read low)."""
    arrivals: dict[str, list[float]] = defaultdict(list)
    first: dict[str, float] = {}
    lock = threading.Lock()

    def note(zsample: zenoh.Sample) -> bool:
        if received(zsample, 0)[0] != DATA:
            return False
        now, key = time.monotonic(), str(zsample.key_expr)
        with lock:
            arrivals[key].append(now)
            first.setdefault(key, now)
        return True

    stop = threading.Event()

    def report() -> None:
        while not stop.wait(args.window):
            now = time.monotonic()
            with lock:
                for key in sorted(arrivals):
                    recent = [t for t in arrivals[key] if t > now - args.window]
                    arrivals[key] = recent
                    if now - first[key] >= args.window:
                        print(f"{key}: {len(recent) / args.window:.1f} Hz", flush=True)

    threading.Thread(target=report, daemon=True).start()
    code = _listen(args, note)
    stop.set()
    return code


def cmd_record(args) -> int:
    from flowcore.recorder import Recorder
    from flowcore.runtime import stopped_by_signals

    try:
        session = bus.open_session()
    except bus.BusError as error:
        print(error, file=sys.stderr)
        return FAILED
    metadata = {
        "versions": recording.versions_metadata(),
        "recorder": {"command": "flow record", "keys": " ".join(args.keyexpr)},
    }
    try:
        recorder = Recorder(session, args.output, args.keyexpr, limit=args.count, metadata=metadata)
    except RecordingError as error:
        print(f"flow record: {error}", file=sys.stderr)
        session.close()
        return INVALID
    deadline = None if args.duration is None else time.monotonic() + args.duration
    replacing = "; it replaces the earlier recording there once complete" if files.replaces(args.output) else ""
    with stopped_by_signals(lambda signum: recorder.stop()):
        recorder.start()
        print(
            f"recording {' '.join(args.keyexpr)} to {args.output}{replacing}; Ctrl-C stops", file=sys.stderr, flush=True
        )
        while not recorder.done.wait(0.1):
            if deadline is not None and time.monotonic() >= deadline:
                recorder.stop()
    recorder.close()
    session.close()
    print(recorder.report(), file=sys.stderr)
    return OK


def cmd_replay(args) -> int:
    from flowcore.runtime import run_pipeline

    params = {"path": args.file, "rate": args.rate, "loop": args.loop, "start_s": args.start}
    if args.keys:
        params["keys"] = args.keys
    if args.end is not None:
        params["end_s"] = args.end
    text = yaml.safe_dump({"name": "replay", "operators": [{"name": "replay", "type": "replay", "params": params}]})
    try:
        loaded = pipeline.loads(
            text, "flow replay"
        )  # YAML's own writer: a float as JSON writes it (1e+20) reads as text
    except pipeline.PipelineError as error:
        for problem in error.problems:
            print(f"flow replay: {_in_flags(problem.message)}", file=sys.stderr)
        return INVALID
    try:
        return run_pipeline(loaded, summary=not args.quiet)
    except bus.BusError as error:
        print(error, file=sys.stderr)
        return FAILED


REPLAY_FLAGS = {
    "start_s": "--start",
    "end_s": "--end",
    "parameter 'rate'": "--rate",
    "parameter 'keys'": "--keys",
    "; `flow operators replay` lists its parameters": "; `flow replay --help` lists them",
}


def _in_flags(message: str) -> str:
    """A problem of the replay operator's parameters in the words of `flow replay`'s flags, which set them."""
    for parameter, flag in REPLAY_FLAGS.items():
        message = message.replace(parameter, flag)
    return message


def _rate(text: str) -> float | str:
    if text == "max":
        return text
    try:
        return _seconds(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"'{text}' is no rate: give a factor of real time (1.0) or max") from None


def _seconds(text: str) -> float:
    """A positive, finite number (of seconds, or a factor)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"'{text}' is not a positive number")
    return value


def _count(text: str) -> int:
    """A whole number of at least 1."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"'{text}' is not a whole number of at least 1")
    return value


def _endpoint(text: str) -> str:
    """A Zenoh endpoint, ``PROTOCOL/HOST:PORT`` (tcp/192.168.1.10:7447, tls/host:7448)."""
    address = text.partition("#")[0].partition("?")[0]
    protocol, _, place = address.partition("/")
    if not (protocol.isalnum() and place.rpartition(":")[0] and place.rpartition(":")[2].isdigit()):
        raise argparse.ArgumentTypeError(
            f"'{text}' is no Zenoh endpoint: write PROTOCOL/HOST:PORT, e.g. tcp/192.168.1.10:7447"
        )
    return text


def cmd_router(args) -> int:
    from flowcore.runtime import stopped_by_signals

    overrides = {}
    if args.config:
        try:
            overrides = yaml.safe_load(Path(args.config).read_text()) or {}
        except (OSError, yaml.YAMLError) as error:
            print(f"flow router --config: {args.config}: {error}", file=sys.stderr)
            return INVALID
        if not isinstance(overrides, dict):
            print(
                f"flow router --config: {args.config}: expected Zenoh configuration as a mapping (the form of a "
                f"pipeline's zenoh: section), got {type(overrides).__name__}",
                file=sys.stderr,
            )
            return INVALID
    try:
        session, endpoints = bus.open_router(args.listen, overrides)
    except bus.BusError as error:
        print(f"flow router: {error}", file=sys.stderr)
        return FAILED
    stopped_by = []
    with stopped_by_signals(stopped_by.append):
        print(
            f"flow router: listening on {' '.join(endpoints)}; groups join with `flow run PIPELINE --group G "
            f"--connect {_reachable(endpoints[0])}`; Ctrl-C stops",
            flush=True,
        )
        while not stopped_by:
            time.sleep(STOP_LOOK_S)
    session.close()
    return OK


def _reachable(endpoint: str) -> str:
    """``endpoint`` as another machine connects to it: a wildcard address (every interface) names none."""
    protocol, _, place = endpoint.partition("#")[0].partition("/")
    host, _, port = place.rpartition(":")
    return f"{protocol}/<this machine's address>:{port}" if host in ("0.0.0.0", "[::]") else endpoint


INSPECT_CODES = (
    "exit status: 0 the file is complete, 1 it is cut short or damaged (what is whole is listed), 2 unreadable"
)


def cmd_inspect(args) -> int:
    try:
        info = recording.inspect(args.file)
    except RecordingError as error:
        print(f"flow inspect: {error}", file=sys.stderr)
        return INVALID
    print(info)
    return OK if info.complete else FAILED


def cmd_recover(args) -> int:
    replacing = files.replaces(args.output)
    try:
        report = recording.recover(args.input, args.output)
    except RecordingError as error:
        print(f"flow recover: {error}", file=sys.stderr)
        return INVALID
    except OSError as error:
        print(f"flow recover: {args.output}: cannot write: {error.strerror}", file=sys.stderr)
        return INVALID
    state = "it was complete" if report.complete else f"it was cut at byte {report.stopped_at}: {report.reason}"
    replaced = " (the earlier recording there replaced)" if replacing else ""
    print(f"{args.output}{replaced}: {report.recovered} messages recovered from {args.input}; {state}")
    return OK


def parser() -> argparse.ArgumentParser:
    top = argparse.ArgumentParser(prog="flow", description="flowcore: run, inspect and record streaming pipelines")
    top.add_argument("--version", action="version", version=f"flow (flowcore) {__version__}")
    sub = top.add_subparsers(dest="command", required=True, metavar="COMMAND")

    run = sub.add_parser("run", help="run a pipeline until its sources end (Ctrl-C stops it cleanly)")
    run.add_argument("pipeline", help="pipeline YAML file")
    run.add_argument("--group", action="append", help="run only this group's operators (repeatable)")
    run.add_argument("--quiet", action="store_true", help="no summary table at the end")
    run.add_argument(
        "--record",
        metavar="PATH",
        help="record every key of the pipeline to this MCAP file "
        "(in place of its record: section); written to PATH.partial and renamed once complete; an "
        "earlier recording there is replaced (said at the start), any other file refused",
    )
    run.add_argument(
        "--rerun",
        nargs="+",
        metavar="MODE",
        help="Rerun views: save [PATH] (default beside the "
        "recording) | spawn | serve | connect [URL] (in place of its rerun: destination)",
    )
    run.add_argument(
        "--connect",
        action="append",
        type=_endpoint,
        metavar="ENDPOINT",
        help="meet the other groups "
        "through this router (`flow router`), as its client, e.g. tcp/192.168.1.10:7447 (repeatable; "
        "in place of its zenoh: section's mode and connect endpoints)",
    )
    run.add_argument(
        "--spawn-groups",
        action="store_true",
        help="run every group in a process of its own under one "
        "supervisor, which applies each group's on_failure (groups: section); one summary, one exit code",
    )
    run.add_argument(
        "--namespace",
        metavar="NAME",
        help="put every key under this namespace in place of the "
        "pipeline's namespace: a second run of a pipeline beside one already running",
    )
    run.add_argument(
        "--set",
        action="append",
        metavar="OPERATOR.PARAMETER=VALUE",
        help="set an operator's "
        "parameter in place of the pipeline's (the value read as YAML: 3, 2.5, adwin, [1, 2]), checked "
        "as the YAML is (repeatable)",
    )
    run.add_argument("--run-id", help=argparse.SUPPRESS)  # the run a group --spawn-groups started belongs to
    run.add_argument("--supervised", action="store_true", help=argparse.SUPPRESS)  # a group --spawn-groups started
    run.add_argument("--rejoin", action="store_true", help=argparse.SUPPRESS)  # ... started anew
    run.add_argument("--summary-to", metavar="FILE.json", help=argparse.SUPPRESS)  # ... whose summary it prints
    run.set_defaults(func=cmd_run)

    validate = sub.add_parser("validate", help="check pipelines without running them; lists every problem")
    validate.add_argument("pipelines", nargs="+", metavar="pipeline")
    validate.set_defaults(func=cmd_validate)

    ops = sub.add_parser("operators", help="list operator types, or show one's ports and parameters")
    ops.add_argument("name", nargs="?")
    ops.set_defaults(func=cmd_operators)

    for name, func, text in (("echo", cmd_echo, "print live samples, decoded"), ("hz", cmd_hz, "print sample rates")):
        listen = sub.add_parser(name, help=text + " (meets pipelines on tcp/127.0.0.1:7447)", epilog=LISTENING)
        listen.add_argument("keyexpr", help="Zenoh key expression, e.g. 'demo/**'")
        listen.add_argument("--count", type=_count, help="stop after this many samples")
        listen.add_argument("--duration", type=_seconds, help="stop after this many seconds")
        if name == "hz":
            listen.add_argument("--window", type=_seconds, default=1.0, help="averaging window, s")
        listen.set_defaults(func=func)

    record = sub.add_parser("record", help="record live samples to MCAP until Ctrl-C, --count or --duration")
    record.add_argument("keyexpr", nargs="+", help="Zenoh key expressions, e.g. 'demo/**'")
    record.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="FILE.mcap",
        help="the recording to write (to "
        "FILE.mcap.partial until it ends: a kill -9 leaves it there for `flow recover`); an earlier "
        "recording there is replaced (said at the start), any other file refused",
    )
    record.add_argument("--count", type=_count, help="stop after this many samples")
    record.add_argument("--duration", type=_seconds, help="stop after this many seconds")
    record.set_defaults(func=cmd_record)

    replay = sub.add_parser("replay", help="publish a recording onto Zenoh, on its recorded keys")
    replay.add_argument("file", help="MCAP recording (flowcore's or a ROS 2 bag)")
    replay.add_argument("--rate", type=_rate, default=1.0, help="1.0 real time (default), any factor, or max")
    replay.add_argument("--keys", nargs="+", metavar="KEYEXPR", help="play only these recorded keys")
    replay.add_argument("--loop", action="store_true", help="play again and again until Ctrl-C")
    replay.add_argument("--start", type=float, default=0.0, help="skip this many seconds of the recording")
    replay.add_argument("--end", type=float, help="stop this many seconds after its start")
    replay.add_argument("--quiet", action="store_true", help="no summary table at the end")
    replay.set_defaults(func=cmd_replay)

    inspect = sub.add_parser(
        "inspect", help="channels, types, counts, rates, time range; complete or cut", epilog=INSPECT_CODES
    )
    inspect.add_argument("file")
    inspect.set_defaults(func=cmd_inspect)

    show = sub.add_parser("view", help="a recording (.mcap) as Rerun views: an .rrd, a viewer, a screenshot")
    show.add_argument("file", help="MCAP recording, or an .rrd to screenshot")
    show.add_argument(
        "-o",
        "--output",
        metavar="FILE.rrd",
        help="the .rrd to write (default: beside the recording); "
        "an earlier .rrd there is replaced once the new one is complete, any other file refused",
    )
    where = show.add_mutually_exclusive_group()
    where.add_argument("--spawn", action="store_true", help="open a viewer (needs a display)")
    where.add_argument("--connect", metavar="URL", help="send to a running viewer")
    show.add_argument(
        "--screenshot",
        metavar="PNG",
        help="render the views to an image, headless (needs Vulkan); "
        "never over the recording, the .rrd or a file other than a PNG",
    )
    show.set_defaults(func=cmd_view)

    recover = sub.add_parser("recover", help="rewrite a cut recording (kill -9, partial copy) as a complete file")
    recover.add_argument("input")
    recover.add_argument(
        "output",
        help="the complete file to write: never the input; an earlier recording there is "
        "replaced once the new one is whole, any other file refused",
    )
    recover.set_defaults(func=cmd_recover)

    router = sub.add_parser("router", help="a Zenoh router that groups on other machines meet through, until Ctrl-C")
    router.add_argument(
        "--listen",
        action="append",
        type=_endpoint,
        metavar="ENDPOINT",
        help="listen here, e.g. tcp/0.0.0.0:7447 for other machines (repeatable; default "
        "tcp/127.0.0.1:7447, this machine only; port 0 takes a free port)",
    )
    router.add_argument(
        "--config",
        metavar="FILE",
        help="Zenoh configuration, YAML or JSON in the form of a "
        "pipeline's zenoh: section (TLS, access control), over the safe defaults",
    )
    router.set_defaults(func=cmd_router)

    from flowcore import discover  # flow ps, flow info

    discover.add_commands(sub)

    importing.add_command(sub)
    from flowcore import sweeps  # flow sweep

    sweeps.add_command(sub)
    return top


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        code = args.func(args)
        sys.stdout.flush()
    except BrokenPipeError:
        code = CLOSED_OUTPUT
    if code == CLOSED_OUTPUT:  # what is still buffered for the closed pipe goes nowhere, not into a traceback at exit
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return code
