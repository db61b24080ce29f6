"""``flow ps`` and ``flow info``: what runs on the Zenoh network this machine reaches, from the tokens every
``flow run`` process declares (:mod:`flowcore.runtime.runs`), as ``ros2 node list`` / ``ros2 topic info`` and
``dora list`` show a ROS 2 graph or a dora dataflow.

``flow ps`` lists each process of each running pipeline: its pipeline and namespace, its run, its groups, its
process id and host, and its operators (``ended`` once one has ended). ``flow info KEY`` says the key's message type
and which operators publish and take it, of which pipeline, group and process; the recorder of a pipeline that
records the key is one that takes it.
"""

from __future__ import annotations

import argparse
import sys
import time

import zenoh

from flowcore import bus
from flowcore.runtime.runs import RECORDER, Port, Process, look
from flowcore.runtime.stats import table

QUIET_S = 0.5  # a look gathers tokens until none has come for this long: a new session meets the others over links
MOST_S = 5.0  # it makes as it learns of them, within milliseconds on an idle machine, and at most this long
FIRST_S = 2.0  # until it has met a first peer or token it waits this long: on a loaded machine the first link is late
LOOK_EVERY_S = 0.05
EVERYTHING = "@flowcore/**"
NOTHING_FOUND = (
    "no flowcore pipeline runs on the Zenoh network this session reaches (tcp/127.0.0.1:7447 and the "
    "sessions it tells of; --connect ENDPOINT reaches a router's)"
)


def add_commands(sub) -> None:
    """Register ``flow ps`` and ``flow info`` with the ``flow`` command's subparsers."""
    ps = sub.add_parser("ps", help="list the pipelines, groups and operators running on the Zenoh network")
    info = sub.add_parser("info", help="a key's message type, the operators that publish it and those that take it")
    info.add_argument("key", help="a full key, e.g. hello/signal (a key expression lists every key it matches)")
    for command, func in ((ps, cmd_ps), (info, cmd_info)):
        command.add_argument(
            "--connect",
            action="append",
            metavar="ENDPOINT",
            help="look through this router (`flow router`), as its client, e.g. tcp/192.168.1.10:7447 (repeatable)",
        )
        command.set_defaults(func=func)


def gather(connect: list[str] | None = None) -> tuple[list[Process | Port], set[str]]:
    """Every process and port token on the network, looked at until no new one, nor a new Zenoh peer, has come for
    QUIET_S (FIRST_S while none has come yet; at most MOST_S in all); and the keys of the operators' ``ended`` tokens
    (``PREFIX/ended/OPERATOR``)."""
    overrides = {"mode": "client", "connect": {"endpoints": connect}} if connect else {}
    session = bus.open_session(overrides)
    try:
        found: dict[Process | Port, None] = {}
        start = last_new = time.monotonic()
        peers: set[str] = set()
        while (now := time.monotonic()) - last_new < (QUIET_S if found or peers else FIRST_S) and now - start < MOST_S:
            before = len(found), len(peers)
            found.update(dict.fromkeys(look(session, EVERYTHING)))
            peers.update(str(zid) for zid in [*session.info.peers_zid(), *session.info.routers_zid()])
            if (len(found), len(peers)) != before:
                last_new = time.monotonic()
            time.sleep(LOOK_EVERY_S)
        ended = {
            str(reply.ok.key_expr)
            for reply in session.liveliness().get("@flowcore/**/ended/*", timeout=1.0)
            if reply.ok is not None
        }
    finally:
        session.close()
    return list(found), ended


def pipeline_names(prefix: str) -> tuple[str, str]:
    """(name, namespace) of a pipeline's presence prefix ``@flowcore/NAMESPACE/NAME``; ``-`` for no namespace.

    >>> pipeline_names("@flowcore/lab/arm/swivel"), pipeline_names("@flowcore/_/hello")
    (('swivel', 'lab/arm'), ('hello', '-'))
    """
    chunks = prefix.split("/")
    namespace = "/".join(chunks[1:-1])
    return chunks[-1], "-" if namespace == "_" else namespace


def cmd_ps(args: argparse.Namespace) -> int:
    try:
        tokens, ended = gather(args.connect)
    except bus.BusError as error:
        print(error, file=sys.stderr)
        return 1
    processes = sorted(
        (token for token in tokens if isinstance(token, Process)),
        key=lambda p: (p.pipeline, p.run, p.role != "supervisor", p.groups),
    )
    operators: dict[str, dict[str, None]] = {}
    for token in tokens:
        if isinstance(token, Port) and token.operator != RECORDER:
            operators.setdefault(token.zid, {})[token.operator] = None
    if not processes:
        print(NOTHING_FOUND, file=sys.stderr)
        return 0
    rows = [("pipeline", "namespace", "run", "group", "pid", "host", "operators")]
    for process in processes:
        names = [
            name + (" (ended)" if f"{process.pipeline}/ended/{name}" in ended else "")
            for name in operators.get(process.zid, {})
        ]
        rows.append(
            (
                *pipeline_names(process.pipeline),
                process.run,
                "(supervisor)" if process.role == "supervisor" else ",".join(process.groups),
                str(process.pid),
                process.host,
                ", ".join(names) or "-",
            )
        )
    print(table(rows))
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    try:
        wanted = bus.key_expr(args.key)
    except ValueError as error:
        print(f"flow info: {error}", file=sys.stderr)
        return 2
    try:
        tokens, _ = gather(args.connect)
    except bus.BusError as error:
        print(error, file=sys.stderr)
        return 1
    processes = {token.zid: token for token in tokens if isinstance(token, Process)}
    ports = sorted(
        (token for token in tokens if isinstance(token, Port) and wanted.intersects(zenoh.KeyExpr(token.key))),
        key=lambda port: (
            port.key,
            port.direction != "out",
            port.pipeline,
            port.operator == RECORDER,  # after the operators that take the key
            port.operator,
            port.port,
        ),
    )
    if not ports:
        print(
            f"no operator of a running flowcore pipeline publishes or takes {args.key} on the Zenoh network this "
            f"session reaches (`flow ps` lists what runs)",
            file=sys.stderr,
        )
        return 1
    for key in dict.fromkeys(port.key for port in ports):
        of_key = [port for port in ports if port.key == key]
        types = sorted({port.type for port in of_key if port.direction == "out"} or {port.type for port in of_key})
        print(f"key: {key}\ntype: {', '.join(types)}")
        for direction, title in (("out", "producers"), ("in", "consumers")):
            these = [port for port in of_key if port.direction == direction]
            print(f"{title} ({len(these)}):")
            for port in these:
                print(f"  {_where(port, processes.get(port.zid))}")
    return 0


def _where(port: Port, process: Process | None) -> str:
    """An operator's port (or the recorder), its pipeline, group and process, in words."""
    name, namespace = pipeline_names(port.pipeline)
    place = (
        f"group {','.join(process.groups)}, process {process.pid} on {process.host}, run {process.run}"
        if process
        else f"Zenoh session {port.zid}"
    )
    typed = f" ({port.type})" if port.direction == "in" else ""
    what = "the recorder" if port.operator == RECORDER else f"operator '{port.operator}' port '{port.port}'"
    return f"{what}{typed}: pipeline {name} (namespace {namespace}), {place}"
