"""The documented secure configurations, through the zenoh: section: TLS between groups, and access control."""

from __future__ import annotations

import signal
import socket
import subprocess
import textwrap

import trustme
from test_cli import flow
from test_groups import FLOW, ROOT, start_router

from conftest import wait_for
from flowcore import bus, recording


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def test_groups_meet_over_tls_and_a_group_without_the_ca_cannot_join(tmp_path, namespace):
    ca, folder = trustme.CA(), tmp_path / "tls"
    folder.mkdir()
    server = ca.issue_cert("127.0.0.1", "localhost")
    ca.cert_pem.write_to_path(folder / "ca.pem")
    server.private_key_pem.write_to_path(folder / "router-key.pem")
    server.cert_chain_pems[0].write_to_path(folder / "router-cert.pem")
    (folder / "router.yaml").write_text(
        textwrap.dedent(f"""\
        transport: {{link: {{tls: {{listen_private_key: {folder / "router-key.pem"},
                                  listen_certificate: {folder / "router-cert.pem"}}}}}}}
        """)
    )
    secure = tmp_path / "secure.yaml"
    body = textwrap.dedent(f"""\
        name: secure
        namespace: {namespace}
        record: {{path: {tmp_path / "secure.mcap"}, keys: [x]}}
        operators:
          - {{name: gen, type: generator, group: sensors, params: {{message: Scalar, count: 50}}, outputs: {{out: x}}}}
          - {{name: sink, type: print, group: main, params: {{every: 1000}}, inputs: {{in: x}}}}
        """)
    secure.write_text(body + f"zenoh: {{transport: {{link: {{tls: {{root_ca_certificate: {folder / 'ca.pem'}}}}}}}}}\n")
    router, endpoint, _ = start_router("tls/127.0.0.1:0", "--config", str(folder / "router.yaml"))
    try:
        groups = [
            subprocess.Popen(
                [*FLOW, "run", str(secure), "--group", group, "--connect", endpoint],
                cwd=ROOT,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.PIPE,
                text=True,
            )
            for group in ("main", "sensors")
        ]
        errors = [group.communicate(timeout=60)[1] for group in groups]
        assert [group.returncode for group in groups] == [0, 0], errors
        assert len(list(recording.read(tmp_path / "secure.mcap"))) == 50
        outsider = tmp_path / "outsider.yaml"  # the same pipeline, without the CA's certificate
        outsider.write_text(body.replace(str(tmp_path / "secure.mcap"), str(tmp_path / "outsider.mcap")))
        refused = flow("run", str(outsider), "--group", "main", "--connect", endpoint, timeout=60)
    finally:
        router.send_signal(signal.SIGINT)
        router.communicate(timeout=10)
    assert refused.returncode == 1
    assert f"cannot open the Zenoh session (Unable to connect to any of [Single({endpoint})]" in refused.stderr


def test_access_control_refuses_puts_on_a_command_key_and_lets_the_rest_flow(tmp_path, namespace):
    port = free_port()
    path = tmp_path / "guarded.yaml"
    path.write_text(
        textwrap.dedent(f"""\
        name: guarded
        namespace: {namespace}
        external: {{cmd: Scalar, other: Scalar}}
        zenoh:
          listen: {{endpoints: [tcp/127.0.0.1:{port}]}}
          access_control:
            enabled: true
            default_permission: allow
            rules: [{{id: no-commands, messages: [put], flows: [ingress], permission: deny, key_exprs: [{namespace}/cmd]}}]
            subjects: [{{id: loopback, interfaces: [lo]}}]
            policies: [{{rules: [no-commands], subjects: [loopback]}}]
        operators:
          - {{name: commands, type: print, inputs: {{in: cmd}}}}
          - {{name: others, type: print, inputs: {{in: other}}}}
        """)
    )
    run = subprocess.Popen(
        [*FLOW, "run", str(path)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    session = bus.open_session({"connect": {"endpoints": [f"tcp/127.0.0.1:{port}"]}})
    try:
        command, other = (session.declare_publisher(f"{namespace}/{key}") for key in ("cmd", "other"))
        assert wait_for(lambda: command.matching_status.matching and other.matching_status.matching, 30), (
            "the pipeline never subscribed"
        )
        for value in range(3):
            command.put(f'{{"value": {value}}}')  # first: had it passed, it would come before the others
            other.put(f'{{"value": {value}}}')
        lines = [run.stdout.readline() for _ in range(3)]
    finally:
        session.close()
        run.send_signal(signal.SIGINT)
        out, err = run.communicate(timeout=20)
    assert [line.split(" @ ")[0] for line in lines] == [f"{namespace}/other"] * 3, err
    assert f"{namespace}/cmd" not in out and run.returncode == 128 + signal.SIGINT
    assert [row.split()[2] for row in err.splitlines() if row.startswith(("commands", "others"))] == ["0", "3"]
