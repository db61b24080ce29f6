"""Plain zenoh-python clients, with no flowcore API, meet a running pipeline."""

from __future__ import annotations

import socket
import threading
from contextlib import contextmanager

import jsonschema
import orjson
import zenoh

from conftest import load_text, subscribed_outside, wait_for
from flowcore import bus, messages
from flowcore.runtime import Runtime
from flowcore.wire import DATA, HEADER


def plain_session(endpoint: str = bus.RENDEZVOUS) -> zenoh.Session:
    """A plain zenoh-python session, connected to ``endpoint``: the port where the first flowcore process listens,
    or a pipeline's own listener (:func:`free_endpoint`)."""
    config = zenoh.Config()
    config.insert_json5("connect/endpoints", orjson.dumps([endpoint]).decode())
    config.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(config)


def free_endpoint() -> str:
    """A loopback endpoint on a port free now: a pipeline whose zenoh: section listens there meets only the
    sessions that connect to it, and no other run on the machine (as 7447 would)."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{probe.getsockname()[1]}"


def test_plain_subscriber_receives_schema_valid_samples(tmp_path, namespace):
    endpoint = free_endpoint()
    pipe = load_text(
        tmp_path,
        f"""
name: interop
namespace: {namespace}
zenoh: {{listen: {{endpoints: ['{endpoint}']}}}}
operators:
  - {{name: joints, type: generator, params: {{message: JointState, channels: 7, count: 200, rate_hz: 200, realtime: true}}, outputs: {{out: arm/joints}}}}
  - {{name: scalar, type: generator, params: {{message: Scalar, count: 200, rate_hz: 200, realtime: true}}, outputs: {{out: arm/scalar}}}}
""",
    )
    runtime = Runtime(pipe, log=lambda line: None)
    outside = plain_session(endpoint)
    received: list[tuple[str, str, bytes, bytes]] = []
    lock = threading.Lock()

    def keep(sample: zenoh.Sample) -> None:
        with lock:
            received.append(
                (
                    str(sample.key_expr),
                    str(sample.encoding),
                    sample.payload.to_bytes(),
                    sample.attachment.to_bytes() if sample.attachment else b"",
                )
            )

    subscriber = outside.declare_subscriber(f"{namespace}/**", keep)
    assert wait_for(lambda: all(subscribed_outside(runtime, name, "out") for name in ("joints", "scalar")))
    assert runtime.run() == 0
    assert wait_for(lambda: len([r for r in received if r[2]]) >= 300)
    subscriber.undeclare()
    outside.close()
    data = [r for r in received if r[2]]
    assert {key for key, *_ in data} == {f"{namespace}/arm/joints", f"{namespace}/arm/scalar"}
    for key, encoding, payload, attachment in data:
        type_name = encoding.split(";", 1)[1]
        assert type_name == ("JointState" if key.endswith("joints") else "Scalar")
        jsonschema.validate(orjson.loads(payload), messages.get(type_name).schema)
        assert len(attachment) == 25


@contextmanager
def fed_by_a_plain_publisher(tmp_path, namespace, **publisher_options):
    """A running pipeline whose collecting operator takes the external key ``cmd``, and a plain zenoh-python
    publisher on that key (with ``publisher_options``), connected to the pipeline's own listener, that it has
    matched: yields (publisher, runtime, the operator's runner, log lines)."""
    endpoint = free_endpoint()
    pipe = load_text(
        tmp_path,
        f"""
name: fed
namespace: {namespace}
zenoh: {{listen: {{endpoints: ['{endpoint}']}}}}
external: {{cmd: Scalar}}
operators:
  - {{name: sink, type: test_collect, inputs: {{a: cmd}}}}
""",
    )
    lines: list[str] = []
    runtime = Runtime(pipe, log=lines.append)
    thread = threading.Thread(target=runtime.run)
    thread.start()
    outside = plain_session(endpoint)
    publisher = outside.declare_publisher(f"{namespace}/cmd", **publisher_options)
    try:
        assert wait_for(lambda: publisher.matching_status.matching, 30)
        yield publisher, runtime, runtime.runners[0], lines
    finally:
        runtime.stop()
        thread.join(3)
        outside.close()


def test_plain_publisher_feeds_an_external_input_and_bad_payloads_are_counted(tmp_path, namespace):
    with fed_by_a_plain_publisher(tmp_path, namespace) as (publisher, runtime, sink, lines):
        for value in range(5):
            publisher.put(orjson.dumps({"value": value}))
        publisher.put(b'{"value": "not a number"}')
        publisher.put(b"not json at all")
        assert wait_for(lambda: sink.stats.invalid == 2)
    assert [data["value"] for _, _, data in sink.operator.seen] == [0, 1, 2, 3, 4]
    assert all(t > 1_600_000_000 * 10**9 for _, t, _ in sink.operator.seen), "no event time from the Zenoh timestamp"
    assert any(
        f"key '{namespace}/cmd'" in line
        and "not a valid Scalar: value: Input should be a valid number (got 'not a number')" in line
        for line in lines
    ), lines


def test_a_plain_publishers_own_attachment_is_no_header(tmp_path, namespace):
    with fed_by_a_plain_publisher(tmp_path, namespace) as (publisher, runtime, sink, lines):
        for value in range(3):  # a client's attachment of its own, one byte or many, is not our 25-byte header
            publisher.put(orjson.dumps({"value": value}), attachment=b"\x02" if value == 1 else b"their metadata")
        assert wait_for(lambda: len(sink.operator.seen) == 3)
    assert [data["value"] for _, _, data in sink.operator.seen] == [0, 1, 2]
    assert not runtime.faults, lines


def test_an_external_publisher_that_starts_anew_goes_on_feeding(tmp_path, namespace):
    """Its sequence numbers go back to 0; an input that tells no producer how far it has taken (its key is
    published outside the pipeline) has nothing to say about that."""
    with fed_by_a_plain_publisher(tmp_path, namespace) as (publisher, runtime, sink, lines):
        for seq in [*range(5), *range(5)]:
            publisher.put(orjson.dumps({"value": seq}), attachment=HEADER.pack(DATA, seq, seq, seq))
        assert wait_for(lambda: len(sink.operator.seen) == 10)
    assert [data["value"] for _, _, data in sink.operator.seen] == [*range(5), *range(5)]
    assert not runtime.faults, lines


def test_a_header_of_a_kind_flowcore_does_not_know_is_counted_not_lost(tmp_path, namespace):
    with fed_by_a_plain_publisher(tmp_path, namespace) as (publisher, runtime, sink, lines):
        publisher.put(orjson.dumps({"value": 1}), attachment=HEADER.pack(7, 5, 0, 5))
        publisher.put(orjson.dumps({"value": 2}), attachment=HEADER.pack(DATA, 6, 1, 6))
        assert wait_for(lambda: len(sink.operator.seen) == 1)
    assert sink.stats.invalid == 1 and [data["value"] for _, _, data in sink.operator.seen] == [2]
    assert sink.stats.handled == 1, "the mean handler time is over the one call, not over what was received"
    assert any("a header of kind 7, which is none of data, watermark, end" in line for line in lines)


def test_a_plain_sample_after_a_header_of_the_last_sequence_number_is_taken(tmp_path, namespace):
    """Found by tests/test_fuzz.py: a header whose sequence number no producer reaches (2**63 and beyond, past what
    an acknowledgement can hold) is counted invalid, and the plain client's sample after it is taken (before, the
    sink raised on a header it could not pack and the run failed)."""
    with fed_by_a_plain_publisher(tmp_path, namespace) as (publisher, runtime, sink, lines):
        publisher.put(orjson.dumps({"value": 1}), attachment=HEADER.pack(DATA, 5, (1 << 64) - 1, 5))
        publisher.put(orjson.dumps({"value": 2}))
        assert wait_for(lambda: len(sink.operator.seen) == 1 and sink.stats.invalid == 1)
    assert [data["value"] for _, _, data in sink.operator.seen] == [2]
    assert not runtime.faults, lines
