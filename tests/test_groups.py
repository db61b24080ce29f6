"""Groups on their own processes, as on machines of their own: met through `flow router`, run by one supervisor."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
from pathlib import Path

from flowcore import recording

ROOT = Path(__file__).resolve().parent.parent
FLOW = [sys.executable, "-m", "flowcore.cli"]


def three_groups(tmp_path: Path, namespace: str, recorded: str, count: int = 300, extra: str = "") -> Path:
    """A source, a learner-like map and a recorded sink, each in a group of its own (the sink's records y)."""
    path = tmp_path / f"{namespace}.yaml"
    path.write_text(textwrap.dedent(f"""\
        name: three
        namespace: {namespace}
        record: {{path: {recorded}, keys: [y]}}
        {extra}
        operators:
          - {{name: gen, type: generator, group: sensors, params: {{message: Scalar, count: {count}, waveform: ramp}}, outputs: {{out: x}}}}
          - {{name: learner, type: map, group: learner, params: {{message: Scalar, gain: 3}}, inputs: {{in: x}}, outputs: {{out: y}}}}
          - {{name: sink, type: print, group: main, params: {{every: 100000}}, inputs: {{in: y}}}}
        """))
    return path


def recorded(path: Path) -> list[tuple[str, int, bytes]]:
    return [(message.key, message.time_ns, message.payload) for message in recording.read(path)]


def start_router() -> tuple[subprocess.Popen, str]:
    """`flow router` on a free loopback port, and the endpoint it says it listens on."""
    router = subprocess.Popen([*FLOW, "router", "--listen", "tcp/127.0.0.1:0"], cwd=ROOT, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True)
    line = router.stdout.readline()
    assert line.startswith("flow router: listening on tcp/127.0.0.1:"), (line, router.stderr.read())
    return router, line.split()[4].rstrip(";")


def test_three_groups_through_the_router_record_what_one_process_records(tmp_path, namespace):
    alone = tmp_path / "alone.mcap"
    one = subprocess.run([*FLOW, "run", str(three_groups(tmp_path, namespace, alone))], cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    assert one.returncode == 0, one.stderr
    split = tmp_path / "split.mcap"
    # gossip off: each group meets only the router, as on machines whose loopback the others cannot reach
    path = three_groups(tmp_path, namespace + "s", split, extra="zenoh: {scouting: {gossip: {enabled: false}}}")
    router, endpoint = start_router()
    try:
        groups = {group: subprocess.Popen([*FLOW, "run", str(path), "--group", group, "--connect", endpoint],
                                          cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
                  for group in ("main", "learner", "sensors")}
        errors = {group: process.communicate(timeout=60)[1] for group, process in groups.items()}
        assert all(process.returncode == 0 for process in groups.values()), errors
    finally:
        for process in groups.values():
            process.kill()
        router.send_signal(signal.SIGINT)
        router_err = router.communicate(timeout=10)[1]
    assert router.returncode == 128 + signal.SIGINT and "Traceback" not in router_err, router_err
    expected = recorded(alone)
    assert len(expected) == 300
    assert recorded(split) == [(key.replace(namespace, namespace + "s"), time_ns, payload)
                               for key, time_ns, payload in expected]


def test_router_refuses_what_is_no_endpoint():
    result = subprocess.run([*FLOW, "router", "--listen", "localhost"], cwd=ROOT, capture_output=True, text=True,
                            timeout=30)
    assert result.returncode == 2 and "'localhost' is no Zenoh endpoint: write PROTOCOL/HOST:PORT" in result.stderr
