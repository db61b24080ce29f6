"""``flow echo``, ``flow hz`` and ``flow record``: the samples live on Zenoh keys, printed, counted or recorded."""

from __future__ import annotations

import sys
import threading
import time
from collections import defaultdict

import zenoh

from flowcore import bus, files, messages, recording
from flowcore.cli.common import CLOSED_OUTPUT, FAILED, INVALID, OK, count, seconds
from flowcore.recording import RecordingError
from flowcore.wire import DATA, END, received, type_of_encoding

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
            print(_nothing_on(args.command, args.keyexpr), file=sys.stderr, flush=True)
        done.wait(None if deadline is None else max(0.0, deadline - time.monotonic()))
    except KeyboardInterrupt:  # how a listener is meant to end
        pass
    subscriber.undeclare()
    session.close()
    return code[0]


def _nothing_on(command: str, keys: str) -> str:
    """What a listener says once when ``keys`` have brought nothing for :data:`SILENT_S`."""
    return (
        f"flow {command}: nothing on '{keys}' for {SILENT_S:g} s: nobody publishes it yet (a pipeline's keys begin "
        f"with its namespace; `flow echo '**'` shows every key); still listening, Ctrl-C stops"
    )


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
        recorder = Recorder(
            session,
            args.output,
            args.keyexpr,
            limit=args.count,
            metadata=metadata,
            log=lambda line: print(line, file=sys.stderr, flush=True),
        )
    except RecordingError as error:
        print(f"flow record: {error}", file=sys.stderr)
        session.close()
        return INVALID
    deadline = None if args.duration is None else time.monotonic() + args.duration
    replaced = files.replaced_note(args.output, files.MCAP)
    with stopped_by_signals(lambda signum: recorder.stop()):
        recorder.start()
        print(
            f"recording {' '.join(args.keyexpr)} to {args.output}{replaced}; Ctrl-C stops", file=sys.stderr, flush=True
        )
        silent_after = time.monotonic() + SILENT_S
        while not recorder.done.wait(0.1):
            if deadline is not None and time.monotonic() >= deadline:
                recorder.stop()
            if silent_after is not None and time.monotonic() >= silent_after:
                if not recorder.recorded:
                    print(_nothing_on(args.command, " ".join(args.keyexpr)), file=sys.stderr, flush=True)
                silent_after = None
    recorder.close()
    session.close()
    print(recorder.report(), file=sys.stderr)
    # a full disk, or another run's samples left out of a key: what was taken is kept, but the command failed
    return FAILED if recorder.failure or recorder.foreign else OK


def add_commands(sub) -> None:
    """Add ``echo``, ``hz`` and ``record`` to the ``flow`` command's subcommands."""
    for name, func, text in (("echo", cmd_echo, "print live samples, decoded"), ("hz", cmd_hz, "print sample rates")):
        listen = sub.add_parser(name, help=text + " (meets pipelines on tcp/127.0.0.1:7447)", epilog=LISTENING)
        listen.add_argument("keyexpr", help="Zenoh key expression, e.g. 'demo/**'")
        listen.add_argument("--count", type=count, help="stop after this many samples")
        listen.add_argument("--duration", type=seconds, help="stop after this many seconds")
        if name == "hz":
            listen.add_argument("--window", type=seconds, default=1.0, help="averaging window, s")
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
    record.add_argument("--count", type=count, help="stop after this many samples")
    record.add_argument("--duration", type=seconds, help="stop after this many seconds")
    record.set_defaults(func=cmd_record)
