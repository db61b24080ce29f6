"""``flow replay``, ``flow inspect``, ``flow view`` and ``flow recover``: a recording played onto Zenoh, described,
shown as Rerun views, and made whole after a cut."""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import yaml

from flowcore import bus, files, pipeline, recording, registry
from flowcore.cli.common import FAILED, INVALID, OK, seconds
from flowcore.errors import view_errors
from flowcore.progress import ProgressBar
from flowcore.recording import RecordingError

REPLAY_FLAGS = {"rate": "--rate", "start_s": "--start", "end_s": "--end"}  # replay parameter -> the flag setting it
INSPECT_CODES = (
    "exit status: 0 the file is complete, 1 it is cut short or damaged (what is whole is listed), 2 unreadable"
)


def cmd_replay(args) -> int:
    from flowcore.runtime import run_pipeline
    from flowcore.runtime.runs import RunConflict

    params = {"path": args.file, "rate": args.rate, "loop": args.loop, "start_s": args.start}
    if args.keys:
        params["keys"] = args.keys
    if args.end is not None:
        params["end_s"] = args.end
    if refused := _flag_refused(params):
        print(f"flow replay: {refused}; `flow replay --help` lists the flags", file=sys.stderr)
        return INVALID
    spec = {"name": "replay", "operators": [{"name": "replay", "type": "replay", "params": params}]}
    if args.namespace:
        spec["namespace"] = args.namespace
    text = yaml.safe_dump(spec)
    try:
        loaded = pipeline.loads(
            text, "flow replay"
        )  # YAML's own writer: a float as JSON writes it (1e+20) reads as text
    except pipeline.PipelineError as error:
        for problem in error.problems:  # told as the flags set it, not as the replay operator's parameters
            message = problem.message.removeprefix("operator 'replay' (replay): ")
            print(f"flow replay: {message.replace('a start ', '--start ', 1)}", file=sys.stderr)
        return INVALID
    try:
        return run_pipeline(loaded, summary=not args.quiet)
    except RunConflict as error:  # another run publishes one of its keys
        apart = f"`flow replay {args.file} --namespace {args.namespace or 'replay'}2`"
        print(f"flow replay: {error}, or play this one apart under another namespace: {apart}", file=sys.stderr)
        return INVALID
    except bus.BusError as error:
        print(error, file=sys.stderr)
        return FAILED


def _flag_refused(params: dict) -> str | None:
    """What the replay operator's parameters refuse of the values ``flow replay``'s flags gave them (``params``),
    named by the flag, or None. Its one rule across parameters is that the end comes after the start; ``--keys``
    are Zenoh key expressions."""
    from pydantic import ValidationError

    for key in params.get("keys", []):
        try:
            bus.key_expr(key)
        except ValueError as error:
            return f"--keys: {error}"
    try:
        registry.resolve("replay").Params.model_validate(params)
    except ValidationError as error:
        first = error.errors()[0]
        if not first["loc"]:
            return (
                f"--end {params['end_s']} must come after --start {params['start_s']}: give a later --end, or "
                f"leave it out"
            )
        return f"{REPLAY_FLAGS[first['loc'][0]]} {first['input']}: {first['msg'].removeprefix('Value error, ')}"
    return None


def _rate(text: str) -> float | str:
    if text == "max":
        return text
    try:
        return seconds(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"'{text}' is no rate: give a factor of real time (1.0) or max") from None


def cmd_inspect(args) -> int:
    try:
        info = recording.inspect(args.file)
    except RecordingError as error:
        print(f"flow inspect: {error}", file=sys.stderr)
        return INVALID
    print(info)
    return OK if info.complete else FAILED


def cmd_view(args) -> int:
    source = Path(args.file)
    inputs = {args.file: "the file it views"}
    if source.suffix == ".rrd":
        return _picture(args, source, inputs)
    return _convert(args, source, inputs)


def _picture(args, rrd: Path, inputs: dict[str, str]) -> int:
    """``flow view FILE.rrd --screenshot PNG``: an .rrd is Rerun's own file, which views already; pictured only."""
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
    return _screenshot(rrd, args.screenshot, inputs)


def _convert(args, source: Path, inputs: dict[str, str]) -> int:
    """``flow view FILE.mcap``: the recording's views (:func:`~flowcore.viewer.destination.recording_views`) saved
    to an .rrd or sent to a viewer, with a progress bar; then pictured, with ``--screenshot``."""
    from flowcore.viewer.convert import view
    from flowcore.viewer.destination import DestinationError, recording_views

    if refused := _sent_and_saved(args):
        print(refused, file=sys.stderr)
        return INVALID
    try:
        config = recording_views(source, spawn=args.spawn, connect=args.connect, output=args.output, inputs=inputs)
    except DestinationError as error:
        print(error, file=sys.stderr)
        return INVALID
    if config.mode == "save":
        inputs[config.path] = "the .rrd it writes"
    if args.screenshot and _screenshot_refused(args.screenshot, inputs):  # before anything is converted
        return INVALID
    try:
        with _Progress(source.name) as progress:
            report = view(source, config, progress=progress)
    except (RecordingError, *view_errors()) as error:
        print(error, file=sys.stderr)
        return INVALID
    print(report)
    if not args.screenshot:
        return OK
    return _screenshot(report.rrd, args.screenshot, inputs)


def _sent_and_saved(args) -> str | None:
    """Why ``flow view``'s flags cannot go together, with the fix, before anything is read: ``--spawn`` and
    ``--connect`` send the views to a viewer and save no .rrd, which ``-o`` names and ``--screenshot`` pictures."""
    sent = "--spawn" if args.spawn else "--connect" if args.connect else None
    saved = " and ".join(flag for flag, value in (("-o", args.output), ("--screenshot", args.screenshot)) if value)
    if sent is None or not saved:
        return None
    return (
        f"flow view: {sent} sends the views to a viewer and saves no .rrd, which {saved} "
        f"{'need' if ' and ' in saved else 'needs'}: leave out {sent} (the views are saved to an .rrd"
        f"{', then pictured' if args.screenshot else ''}), or leave out {saved}"
    )


class _Progress:
    """A conversion's progress bar on stderr, started once the conversion says how many samples it has, where
    stderr is a terminal (:meth:`~flowcore.progress.ProgressBar.wanted`)."""

    def __init__(self, name: str):
        self.name = name
        self.bar = None

    def __call__(self, done: int, total: int) -> None:
        if self.bar is None and ProgressBar.wanted(sys.stderr):
            self.bar = ProgressBar(sys.stderr, self.name, 0, total, scale=1, unit="samples")
        if self.bar is not None:
            self.bar.update(done, done, time.monotonic())

    def __enter__(self) -> _Progress:
        return self

    def __exit__(self, *exc) -> None:  # the bar's line ended before anything else is said: an error's, a Ctrl-C's
        if self.bar is not None:
            self.bar.close()


def _screenshot(rrd: Path, png: str, inputs: dict[str, str]) -> int:
    """``rrd`` rendered to ``png`` (headless), and said; 1 where it could not be."""
    from flowcore.viewer.screenshot import ScreenshotError, screenshot

    try:
        print(f"screenshot: {screenshot(rrd, png, inputs=inputs)}")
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
    partial = files.partial_of(args.output)
    if partial.exists() and os.path.samefile(args.input, partial):
        print(
            f"{args.input} is kept as it was: remove it once you have looked at {args.output} (a recording to "
            f"{args.output} is refused while it is there)"
        )
    return OK


def add_commands(sub) -> None:
    """Add ``replay``, ``inspect``, ``view`` and ``recover`` to the ``flow`` command's subcommands."""
    replay = sub.add_parser("replay", help="publish a recording onto Zenoh, on its recorded keys")
    replay.add_argument("file", help="MCAP recording (flowcore's or a ROS 2 bag)")
    replay.add_argument("--rate", type=_rate, default=1.0, help="1.0 real time (default), any factor, or max")
    replay.add_argument("--keys", nargs="+", metavar="KEYEXPR", help="play only these recorded keys")
    replay.add_argument("--loop", action="store_true", help="play again and again until Ctrl-C")
    replay.add_argument("--start", type=float, default=0.0, help="skip this many seconds of the recording")
    replay.add_argument("--end", type=float, help="stop this many seconds after its start")
    replay.add_argument("--quiet", action="store_true", help="no summary table at the end")
    replay.add_argument(
        "--namespace",
        help="publish every key under this namespace (NAME/KEY), as flow run --namespace moves a pipeline's",
    )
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
