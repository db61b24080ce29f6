"""``flow router``, ``flow ps`` and ``flow info``: the Zenoh network that groups on several machines meet through,
and what runs on it (:mod:`flowcore.discover`)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import yaml

from flowcore import bus, discover
from flowcore.cli.common import FAILED, INVALID, OK, STOP_LOOK_S, endpoint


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


def add_commands(sub) -> None:
    """Add ``router``, ``ps`` and ``info`` to the ``flow`` command's subcommands."""
    router = sub.add_parser("router", help="a Zenoh router that groups on other machines meet through, until Ctrl-C")
    router.add_argument(
        "--listen",
        action="append",
        type=endpoint,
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

    discover.add_commands(sub)
