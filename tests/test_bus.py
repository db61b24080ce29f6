"""The bus's safe defaults, seen from the sockets a session opens (Linux /proc), not from its configuration."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import unavailable
from flowcore import bus

pytestmark = pytest.mark.skipif(not os.path.exists("/proc/net/tcp"), reason="reads Linux's socket tables")


def _address(hexed: str) -> str:
    raw = bytes.fromhex(hexed)
    if len(raw) == 4:
        return socket.inet_ntop(socket.AF_INET, raw[::-1])
    return socket.inet_ntop(socket.AF_INET6, b"".join(raw[i : i + 4][::-1] for i in range(0, 16, 4)))


def sockets() -> set[tuple[str, str, int]]:
    """(protocol, address, port) of this process's listening TCP and bound UDP sockets."""
    inodes = set()
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    found = set()
    for table in ("tcp", "tcp6", "udp", "udp6"):
        with open(f"/proc/net/{table}") as lines:
            for line in list(lines)[1:]:
                fields = line.split()
                local, state, inode = fields[1], fields[3], fields[9]
                if inode in inodes and (table.startswith("udp") or state == "0A"):  # 0A: LISTEN
                    host, port = local.split(":")
                    found.add((table.rstrip("6"), _address(host), int(port, 16)))
    return found


def opened_by(overrides: dict | None) -> set[tuple[str, str, int]]:
    before = sockets()
    session = bus.open_session(overrides)
    try:
        return sockets() - before
    finally:
        session.close()


@pytest.mark.parametrize(
    "overrides", [None, {"connect": {"endpoints": ["tcp/127.0.0.1:7447"]}}, {"listen": {"timeout_ms": 1000}}]
)
def test_a_session_listens_on_loopback_only_and_scouts_no_multicast(overrides):
    """The default, one that only says where to connect (Zenoh would listen on every interface), one that tunes."""
    opened = opened_by(overrides)
    assert opened and all(protocol == "tcp" and address == "127.0.0.1" for protocol, address, _ in opened), opened


def test_a_pipeline_that_names_where_to_listen_is_heard_there():
    opened = opened_by({"listen": {"endpoints": ["tcp/0.0.0.0:0"]}})
    assert {address for _, address, _ in opened} == {"0.0.0.0"}


def in_a_network_of_its_own(script: str, folder: Path, made: str) -> None:
    """Run the shell ``script`` in ``folder`` in a network namespace of its own (no other test's session holds 7447
    there), flowcore importable; skipped (failed under CI) where the machine allows none: ``made`` not written."""
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    done = subprocess.run(["unshare", "--net", "sh", "-c", script], cwd=folder, env=env, timeout=120)
    if done.returncode and not (folder / made).exists():
        unavailable(f"this machine does not allow network namespaces (unshare --net exited {done.returncode})")


def test_a_command_that_finds_the_rendezvous_held_by_a_stopped_process_says_which_and_how_to_resume_it(tmp_path):
    """A process holding 7447, where the machine's flowcore processes meet, was stopped (Ctrl-Z): a later run took
    the port as held, met no one there, and ran as if no run of its pipeline were going on; resumed, the stopped one
    met it and stopped it, or mixed with it. The later command is refused, naming the stopped process and how to
    resume it (in a network namespace of its own: no other test's session holds 7447 there)."""
    repo = Path(__file__).resolve().parents[1]
    flow = f"{sys.executable} -m flowcore.cli"
    script = f"""
        ip link set lo up
        {flow} echo 'nobody/**' > echo.out 2>&1 &
        holder=$!
        echo $holder > holder.pid
        tries=0
        until ss -ltn | grep -q '127.0.0.1:7447 ' || [ $tries -ge 3000 ]; do tries=$((tries + 1)); done
        kill -STOP $holder
        {flow} run {repo / "pipelines" / "hello.yaml"} --set source.count=5 --set source.realtime=false 2> run.err
        echo $? > run.code
        kill -CONT $holder
        kill -TERM $holder
        wait $holder
    """
    in_a_network_of_its_own(script, tmp_path, made="run.code")
    holder, err = (tmp_path / "holder.pid").read_text().strip(), (tmp_path / "run.err").read_text()
    assert (tmp_path / "run.code").read_text().strip() == "1", err
    assert f"cannot meet the other flowcore processes of this machine: process {holder} (" in err, err
    assert "is stopped (Ctrl-Z, or a debugger), and nothing answers there; resume it (`fg`, `bg`, or `kill -CONT "
    f"{holder}`) or end it" in err, err
    assert len(err.splitlines()) == 1, err


def test_a_run_started_as_the_rendezvous_holder_ends_is_refused_beside_a_run_of_its_pipeline(tmp_path):
    """The process holding 7447 ends while a run goes on; a second run of the same pipeline takes 7447 and met no
    one: the first tried 7447 again only after a second (then 2 s, 4 s), so the second went on beside it, exit 0 in
    2 of 10 tries, or was stopped mid-run once they met (review). Now the first is back within 250 ms and a run that
    took the rendezvous looks that long: each of three runs, one after another as the last ends, is refused before
    it starts (in a network namespace of its own: no other test's session holds 7447 there)."""
    repo = Path(__file__).resolve().parents[1]
    flow, hello = f"{sys.executable} -m flowcore.cli", repo / "pipelines" / "hello.yaml"
    script = f"""
        ip link set lo up
        {flow} echo 'nobody/**' > echo.out 2>&1 &
        holder=$!
        tries=0
        until ss -ltn | grep -q '127.0.0.1:7447 ' || [ $tries -ge 3000 ]; do tries=$((tries + 1)); done
        {flow} run {hello} --set source.count=1000000 --set sink.every=1000000 > first.out 2>&1 &
        first=$!
        tries=0
        until ss -tnH state established '( dport = :7447 )' | grep -q . || [ $tries -ge 3000 ]; do
            tries=$((tries + 1))
        done
        kill -TERM $holder
        wait $holder
        for attempt in 1 2 3; do
            {flow} run {hello} --set source.count=5 2> $attempt.err
            echo $? > $attempt.code
        done
        kill -TERM $first
        wait $first
    """
    in_a_network_of_its_own(script, tmp_path, made="3.code")
    for attempt in (1, 2, 3):
        err = (tmp_path / f"{attempt}.err").read_text()
        assert (tmp_path / f"{attempt}.code").read_text().strip() == "2", err
        assert "is running already" in err and "nothing was started" in err, err
