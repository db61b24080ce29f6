"""What the ``flow`` commands share: their exit codes and the types of their arguments."""

from __future__ import annotations

import argparse
import math
import signal

from flowcore.runtime.process import SIGNALLED

OK, FAILED, INVALID = 0, 1, 2
CLOSED_OUTPUT = 128 + signal.SIGPIPE  # a command whose reader closed its output, as a shell reports SIGPIPE
INTERRUPTED = SIGNALLED + signal.SIGINT  # a command Ctrl-C cut short, as a shell reports it
STOP_LOOK_S = 0.2  # how often a command that runs until Ctrl-C looks whether it was stopped


def seconds(text: str) -> float:
    """A positive, finite number (of seconds, or a factor)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"'{text}' is not a positive number")
    return value


def count(text: str) -> int:
    """A whole number of at least 1."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"'{text}' is not a whole number of at least 1")
    return value


def endpoint(text: str) -> str:
    """A Zenoh endpoint, ``PROTOCOL/HOST:PORT`` (tcp/192.168.1.10:7447, tls/host:7448)."""
    address = text.partition("#")[0].partition("?")[0]
    protocol, _, place = address.partition("/")
    if not (protocol.isalnum() and place.rpartition(":")[0] and place.rpartition(":")[2].isdigit()):
        raise argparse.ArgumentTypeError(
            f"'{text}' is no Zenoh endpoint: write PROTOCOL/HOST:PORT, e.g. tcp/192.168.1.10:7447"
        )
    return text
