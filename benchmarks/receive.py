"""The receiving loop's parts, one on top of the other, on a channel filled across two Zenoh sessions.

A publisher in one session puts ``--samples`` small samples (7 float64 as a JSON Vector, with flowcore's header)
over TCP loopback into a FifoChannel of a subscriber in another, large enough to hold them all; then one loop drains
it, and the thread's CPU time a sample is printed. Each loop adds one part to the one before:

- ``take``: ``try_recv`` and the payload's and the attachment's bytes (what raw zenoh-python's callback pays);
- ``unpack``: and the header's fields;
- ``validate``: and the message type's validation (pydantic-core, as the runtime calls it);
- ``stream``: the runtime's own loop, :meth:`flowcore.runtime.inputs.Inputs.stream` (the header, the fold into the
  input's state, the validation, the Sample), through :func:`flowcore.runtime.merge.samples` as an operator of one
  input gets it; the run context is a stand-in that knows one run.

The parts alternate over ``--rounds`` rounds, each on a channel filled anew; the best is shown. For instruction
counts, which the machine's load does not move, run it under ``valgrind --tool=callgrind --separate-threads=yes``
with ``--only PART`` at two sample counts: the main thread's difference over the difference in samples is the fill
and the part, and ``--only fill`` gives the fill alone. Run: ``python -m benchmarks.receive``.
"""

from __future__ import annotations

import argparse
import time
import types

import numpy as np
import zenoh

from benchmarks.runtime import free_loopback_endpoint
from flowcore import bus, messages
from flowcore.runtime import merge
from flowcore.runtime.inputs import Input, Inputs
from flowcore.runtime.stats import Stats
from flowcore.wire import DATA, END, HEADER

KEY = "bench/receive/x"
VECTOR = messages.get("Vector")


def fill(receiver: zenoh.Session, sender: zenoh.Session, publisher: zenoh.Publisher, count: int) -> zenoh.Subscriber:
    """A subscriber whose channel holds ``count`` data samples and an end, all arrived."""
    subscriber = receiver.declare_subscriber(KEY, zenoh.handlers.FifoChannel(count + 1))
    marker = receiver.declare_subscriber(KEY + "/done", zenoh.handlers.FifoChannel(1))
    done = sender.declare_publisher(KEY + "/done", congestion_control=zenoh.CongestionControl.BLOCK)
    while not (publisher.matching_status.matching and done.matching_status.matching):
        time.sleep(0.01)
    payload = VECTOR.encode({"values": np.random.default_rng(0).normal(size=7)})
    for seq in range(count):
        publisher.put(payload, attachment=HEADER.pack(DATA, time.monotonic_ns(), seq, 0))
    publisher.put(b"", attachment=HEADER.pack(END, time.monotonic_ns(), count, 0))
    done.put(b"")  # after the samples, on the same link: they are queued once it has come
    marker.recv()
    marker.undeclare()
    done.undeclare()
    return subscriber


def take(channel) -> int:
    receive, count = channel.try_recv, 0
    while (zsample := receive()) is not None:
        zsample.payload.to_bytes()
        zsample.attachment.to_bytes()
        count += 1
    return count


def unpack(channel) -> int:
    receive, fields, count = channel.try_recv, HEADER.unpack, 0
    while (zsample := receive()) is not None:
        zsample.payload.to_bytes()
        fields(zsample.attachment.to_bytes())
        count += 1
    return count


def validate(channel) -> int:
    receive, fields, read, count = channel.try_recv, HEADER.unpack, VECTOR.read, 0
    while (zsample := receive()) is not None:
        payload = zsample.payload.to_bytes()
        if fields(zsample.attachment.to_bytes())[0] == DATA:
            read(payload)
        count += 1
    return count


def stream(channel) -> int:
    context = types.SimpleNamespace(run_of=lambda zid: ("run", "this run"), senders={})
    node = types.SimpleNamespace(name="measure", spec=types.SimpleNamespace(order="event_time"))
    source = Input("in", KEY, "measure/in", "Vector", channel, False, False, None, 4096)
    inputs = Inputs(context, node, [source], None, Stats(), lambda kind, line: None)
    return sum(1 for _ in merge.samples(inputs))  # a Sample for each data sample, None for the end


PARTS = {"fill": lambda channel: None, "take": take, "unpack": unpack, "validate": validate, "stream": stream}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--samples", type=int, default=100_000)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--only", choices=list(PARTS), help="one part (fill: the channel filled, none taken)")
    args = parser.parse_args()
    endpoint = free_loopback_endpoint()
    receiver = bus.open_session({"listen": {"endpoints": [endpoint]}})
    sender = bus.open_session({"connect": {"endpoints": [endpoint]}, "listen": {"endpoints": []}})
    publisher = sender.declare_publisher(KEY, congestion_control=zenoh.CongestionControl.BLOCK)
    parts = [args.only] if args.only else [name for name in PARTS if name != "fill"]
    times: dict[str, list[float]] = {name: [] for name in parts}
    for _ in range(args.rounds):
        for name in parts:
            subscriber = fill(receiver, sender, publisher, args.samples)
            started = time.thread_time_ns()
            taken = PARTS[name](subscriber)
            times[name].append((time.thread_time_ns() - started) / args.samples)
            assert taken is None or taken == args.samples + 1, f"{name} took {taken} of {args.samples + 1}"
            subscriber.undeclare()
    for name, values in times.items():
        print(f"{name:9} {min(values):7.0f} ns a sample (thread CPU, best of {args.rounds})")
    sender.close()
    receiver.close()


if __name__ == "__main__":
    main()
