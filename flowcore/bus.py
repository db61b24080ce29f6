"""The Zenoh session a flowcore process shares among its operators.

Safe by default: a peer that listens on loopback only, with multicast scouting
off and timestamping on. Gossip scouting stays on: without it, two processes that
both met the rendezvous below cannot reach each other (Zenoh peers do not route
for peers), and it only passes on the loopback locators of peers that already
connected. Anything wider (other machines, TLS, access
control) is the pipeline's ``zenoh:`` section, merged over these defaults and
handed to Zenoh's own configuration unchanged.

Local discovery without multicast: the first flowcore process on a machine
listens on Zenoh's standard port, ``tcp/127.0.0.1:7447``; later ones find that
port taken, listen on a free loopback port instead and connect to 7447 (tried again every RECONNECT_MS at most
while no one holds it, so when its holder ends, the next process to take it is met within that time). So
``flow echo``, a second group or a plain zenoh-python client configured with
``connect/endpoints: ["tcp/127.0.0.1:7447"]`` meets a running pipeline.

Between machines: :func:`open_router` is a Zenoh router (``flow router``) at a fixed address that the groups on
every machine connect to as its clients (``flow run x.yaml --group G --connect tcp/HOST:PORT``, short for
``zenoh: {mode: client, connect: {endpoints: [tcp/HOST:PORT]}}``); it routes their samples and liveliness tokens,
so no group needs to know where the others run, nor reach them. (A peer would not do: a router passes samples
between two peers only when it knows they are not connected, which a peer tells it by gossip, and gossip would tell
it loopback addresses that mean another machine's.)

Encrypted links: the router listens on ``tls/HOST:PORT`` with ``transport: {link: {tls: {listen_private_key: KEY,
listen_certificate: CERT}}}`` (``flow router --config``), and each group's ``zenoh:`` section names the CA that
signed it, ``transport: {link: {tls: {root_ca_certificate: CA}}}``; a group without it cannot connect. Keys not
everyone may write: an ``access_control:`` section (``enabled: true``, ``default_permission: allow``, a rule that
denies ``messages: [put]`` on ``flows: [ingress]`` for some ``key_exprs``, a subject by ``interfaces``, a policy
joining them) refuses those puts as they arrive and lets the rest flow. tests/test_secure.py runs both.
"""

from __future__ import annotations

import copy
import socket
from typing import Any

import orjson
import zenoh

from flowcore import messages

RENDEZVOUS = "tcp/127.0.0.1:7447"
LOOPBACK = "tcp/127.0.0.1:0"  # a free loopback port
RECONNECT_MS = 250  # at most this long between a session's tries to reach the rendezvous once its holder is gone
DEFAULTS: dict[str, Any] = {
    "mode": "peer",
    "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": True}},
    "timestamping": {"enabled": {"router": True, "peer": True, "client": True}},
}


class BusError(RuntimeError):
    """The Zenoh session could not be opened with this configuration."""


def merge(base: dict, override: dict) -> dict:
    """Deep-merge ``override`` into a copy of ``base`` (override wins, dicts merge)."""
    merged = copy.deepcopy(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = merge(merged[key], value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def open_session(overrides: dict | None = None) -> zenoh.Session:
    """Open a Zenoh session: the safe defaults, the rendezvous, then ``overrides``.

    When ``overrides`` sets its own ``listen`` or ``connect`` endpoints, the rendezvous is left out: the pipeline
    has said where to meet. It still listens on a loopback port only, unless it names its ``listen`` endpoints too
    (Zenoh's own default would listen on every interface, and gossip would tell those addresses around). A
    ``mode: client`` session (``flow run --connect``) listens nowhere.
    """
    overrides = overrides or {}
    if overrides.get("mode") == "client":  # a client listens nowhere: it meets everyone through what it connects to
        return _open(merge(DEFAULTS, overrides))
    if any(isinstance(overrides.get(part), dict) and "endpoints" in overrides[part] for part in ("listen", "connect")):
        return _open(merge(merge(DEFAULTS, {"listen": {"endpoints": [LOOPBACK]}}), overrides))
    try:
        session = _open(merge(merge(DEFAULTS, {"listen": {"endpoints": [RENDEZVOUS]}}), overrides))
    except BusError:  # another process holds the rendezvous: meet it there
        retry = {"period_init_ms": 50, "period_max_ms": RECONNECT_MS, "period_increase_factor": 2}
        fallback = {"listen": {"endpoints": [LOOPBACK]}, "connect": {"endpoints": [RENDEZVOUS], "retry": retry}}
        session = _open(merge(merge(DEFAULTS, fallback), overrides))
    else:
        _holders.add(str(session.zid()))
        return session
    if not list(session.info.peers_zid()) and (holder := stopped_holder()):
        _abandoned.append(session)  # its close would wait about 10 s on the link nothing answers: left open
        raise BusError(
            f"cannot meet the other flowcore processes of this machine: {holder}, which holds {RENDEZVOUS} where "
            f"they meet, is stopped (Ctrl-Z, or a debugger), and nothing answers there; resume it (`fg`, `bg`, or "
            f"`kill -CONT {holder.split()[1]}`) or end it. Unmet, this command could not see whether another run "
            f"of its pipeline is going on"
        )
    return session


_abandoned: list[zenoh.Session] = []  # sessions that met a stopped rendezvous, left open (never closed)
_holders: set[str] = set()  # the ids of this process's sessions that took the rendezvous


def holds_rendezvous(session: zenoh.Session) -> bool:
    """Whether ``session`` took the rendezvous itself, meeting no one there: where the process that held it before
    has just ended, the machine's other sessions come back to it only at their next try, within
    :data:`RECONNECT_MS`, so it must look that long for whom it would otherwise miss."""
    return str(session.zid()) in _holders


def stopped_holder() -> str | None:
    """The process that listens on the rendezvous port, as "process PID (its command line)", where it is stopped
    (a shell's Ctrl-Z, SIGSTOP, a debugger): it holds the port, so no later session takes it, and it answers
    nothing there, so a later session meets no one, not even another run of its own pipeline, until it is resumed
    and meets it then. None where no such process is found (it runs, or it is another user's)."""
    import psutil  # only once a session found no one at the rendezvous

    port = int(RENDEZVOUS.rsplit(":", 1)[1])
    try:
        for connection in psutil.net_connections(kind="tcp"):
            if connection.status == psutil.CONN_LISTEN and connection.laddr.port == port and connection.pid:
                process = psutil.Process(connection.pid)
                if process.status() in (psutil.STATUS_STOPPED, psutil.STATUS_TRACING_STOP):
                    return f"process {connection.pid} ({' '.join(process.cmdline())[:100]})"
    except (psutil.Error, OSError):
        return None
    return None


def open_router(listen: list[str] | None = None, overrides: dict | None = None) -> tuple[zenoh.Session, list[str]]:
    """A Zenoh router session, and the endpoints it listens on.

    ``overrides`` is Zenoh configuration in the form of a pipeline's ``zenoh:`` section (TLS, access control, other
    listen endpoints), merged over the safe defaults (multicast scouting off; loopback ``tcp/127.0.0.1:7447``
    unless it names its ``listen`` endpoints); ``listen`` replaces its listen endpoints. A tcp or tls endpoint on
    port 0 is given a free port first, so the endpoints returned are the ones to connect to."""
    config = merge(merge(DEFAULTS, {"mode": "router", "listen": {"endpoints": [RENDEZVOUS]}}), overrides or {})
    if listen:
        config["listen"]["endpoints"] = list(listen)
    config["listen"]["endpoints"] = endpoints = [
        _with_free_port(endpoint) for endpoint in config["listen"]["endpoints"]
    ]
    return _open(config), endpoints


def _with_free_port(endpoint: str) -> str:
    """``endpoint`` with a free port in place of port 0 (tcp and tls only; others as they are)."""
    address, _, options = endpoint.partition("#")
    protocol, _, place = address.partition("/")
    host, _, port = place.rpartition(":")
    if protocol not in ("tcp", "tls") or port != "0":
        return endpoint
    with socket.socket(socket.AF_INET6 if host.startswith("[") else socket.AF_INET) as probe:
        probe.bind((host.strip("[]"), 0))
        chosen = probe.getsockname()[1]
    return f"{protocol}/{host}:{chosen}" + (f"#{options}" if options else "")


def _open(config: dict) -> zenoh.Session:
    try:
        return zenoh.open(zenoh.Config.from_json5(orjson.dumps(config).decode()))
    except zenoh.ZError as error:
        raise BusError(
            f"cannot open the Zenoh session ({reason(error)}); configuration: {orjson.dumps(config).decode()}"
        ) from None


def key_expr(expression: str) -> zenoh.KeyExpr:
    """``expression`` as a Zenoh key expression; ValueError says why not (without Zenoh's Rust source location)
    and what to write instead."""
    try:
        return zenoh.KeyExpr(expression)
    except zenoh.ZError as error:
        raise ValueError(
            f"'{expression}' is not a valid Zenoh key expression ({reason(error)}); write a/b, a/* or a/**"
        ) from None


def reason(error: zenoh.ZError) -> str:
    """Zenoh's error message without the Rust source location it ends with."""
    return str(error).split(" at ")[0]


def encoding(type_name: str) -> zenoh.Encoding:
    """The Zenoh encoding that names a flowcore message type."""
    return zenoh.Encoding(f"{messages.get(type_name).media_type};{type_name}")
