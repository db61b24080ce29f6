"""The ``flow`` command line: run, validate, operators, echo, hz, record, replay, inspect, view, recover, router,
import, sweep.

Exit codes: 0 success, 1 runtime failure, 2 invalid pipeline or usage; 128 + the signal's number for a run a
signal cut short, as a shell reports it: 130 Ctrl-C, 143 SIGTERM (``flow run``, ``flow replay``, which end by
themselves); and 141 (SIGPIPE) for any command whose reader closed its output (``flow inspect FILE | head -1``),
which ends it quietly, as it ends a Unix tool. Any other command cut short by Ctrl-C (``flow view``'s conversion,
``flow recover``) says so in one line and exits 130, what it was writing given up and the file there as it was;
``view``, ``recover`` and ``import`` are stopped so by SIGTERM (143) and SIGHUP (129) too. The commands that run
until Ctrl-C (echo, hz, record, router) end with 0 on it or on SIGTERM, as tcpdump does: that is how they are meant
to end.

Each group of commands is a module that adds its own subcommands to the parser: :mod:`~flowcore.cli.running`
(run, validate, operators), :mod:`~flowcore.cli.live` (echo, hz, record), :mod:`~flowcore.cli.recordings`
(replay, inspect, view, recover), :mod:`~flowcore.cli.network` (router, ps, info); ``import`` and ``sweep`` come
from :mod:`flowcore.importing` and :mod:`flowcore.sweeps`.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading

from flowcore import __version__, importing, sweeps
from flowcore.cli import live, network, recordings, running
from flowcore.cli.common import CLOSED_OUTPUT, INTERRUPTED, SIGNALLED


def parser() -> argparse.ArgumentParser:
    top = argparse.ArgumentParser(prog="flow", description="flowcore: run, inspect and record streaming pipelines")
    top.add_argument("--version", action="version", version=f"flow (flowcore) {__version__}")
    sub = top.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for group in (running, live, recordings, network):
        group.add_commands(sub)
    importing.add_command(sub)
    sweeps.add_command(sub)
    return top


WRITERS = {"view", "recover", "import"}  # the commands that write a file and have no stop of their own
STOPS = {signal.SIGINT: "Ctrl-C", signal.SIGTERM: "SIGTERM", signal.SIGHUP: "SIGHUP (its terminal closed)"}


class Stopped(KeyboardInterrupt):
    """A SIGTERM or SIGHUP, raised where Ctrl-C raises KeyboardInterrupt: what the command was writing is given up
    as on Ctrl-C (its temporary file removed, a viewer it started stopped), not left behind by a process killed."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _stop(signum, frame) -> None:
    raise Stopped(signum)


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    held = {}  # the handlers put back at the end: main() may run inside another program (a test, a notebook)
    if args.command in WRITERS and threading.current_thread() is threading.main_thread():
        for signum in (signal.SIGTERM, signal.SIGHUP):
            if signal.getsignal(signum) == signal.SIG_DFL:  # one ignored (nohup) stays ignored
                held[signum] = signal.signal(signum, _stop)
    try:
        code = args.func(args)
        sys.stdout.flush()
    except BrokenPipeError:
        code = CLOSED_OUTPUT
    except KeyboardInterrupt as stop:  # a command that does not end on Ctrl-C by itself: what it wrote is given up
        signum = stop.signum if isinstance(stop, Stopped) else signal.SIGINT
        print(f"flow {args.command}: stopped by {STOPS[signum]}", file=sys.stderr)
        code = INTERRUPTED if signum == signal.SIGINT else SIGNALLED + signum
    finally:
        for signum, handler in held.items():
            signal.signal(signum, handler)
    if code == CLOSED_OUTPUT:  # what is still buffered for the closed pipe goes nowhere, not into a traceback at exit
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return code
