"""The runtime against real Zenoh sessions: end of stream, order, loss, faults, concurrency."""

from __future__ import annotations

import os
import sys
import threading
import time
from contextlib import contextmanager

import numpy as np
import pytest
import zenoh

from conftest import (
    Lingering,
    Ticker,
    client_of,
    load_text,
    meeting_at,
    run,
    run_groups,
    run_within,
    subscribed_outside,
    wait_for,
)
from flowcore import Operator, Params, bus, messages, registry
from flowcore.recording import inspect, read
from flowcore.runtime import Runtime, watchdog
from flowcore.runtime.handoff import Handoff
from flowcore.runtime.outputs import Outputs
from flowcore.runtime.runs import presence_prefix
from flowcore.wire import DATA, END, HEADER, WATERMARK


def two_sources(namespace: str, rate_a: float, rate_b: float, count: int, queue: str = "") -> str:
    return f"""
name: merge
namespace: {namespace}
operators:
  - {{name: a, type: generator, params: {{message: Scalar, rate_hz: {rate_a}, count: {count}, waveform: ramp}}, outputs: {{out: a}}}}
  - {{name: b, type: generator, params: {{message: Scalar, rate_hz: {rate_b}, count: {count}, waveform: ramp}}, outputs: {{out: b}}}}
  - {{name: sink, type: test_collect, params: {{ports: 2}}, inputs: {{a: a, b: b}} {queue}}}
"""


def test_hello_pipeline_runs_to_end_of_stream(tmp_path, namespace):
    pipe = load_text(
        tmp_path,
        f"""
name: hello
namespace: {namespace}
operators:
  - {{name: gen, type: generator, params: {{count: 50, channels: 3}}, outputs: {{out: x}}}}
  - {{name: double, type: map, params: {{gain: 2.0}}, inputs: {{in: x}}, outputs: {{out: y}}}}
  - {{name: sink, type: test_collect, inputs: {{a: y}}}}
""",
    )
    code, ops, runtime = run(pipe)
    assert code == 0
    assert ops["sink"].ended
    times = [t for _, t, _ in ops["sink"].seen]
    assert times == [round(i * 1e7) for i in range(50)]
    first = ops["sink"].seen[1][2]["values"]
    assert first == pytest.approx([2 * v for v in ops["gen"].values(1, 50, None)])
    table = runtime.summary()
    assert "double" in table and "50" in table


def test_two_inputs_arrive_in_event_time_order_with_ties_by_port(tmp_path, namespace):
    # a at 100 Hz and b at 40 Hz share every 5th/2nd timestamp: 0, 50 ms, 100 ms ...
    code, ops, _ = run(load_text(tmp_path, two_sources(namespace, 100, 40, 400)))
    assert code == 0
    seen = ops["sink"].seen
    assert len(seen) == 800
    order = [(t, port) for port, t, _ in seen]
    assert order == sorted(order), "merged stream is not in (event time, port) order"
    assert order[:3] == [(0, "a"), (0, "b"), (10_000_000, "a")]


def test_merge_does_not_deadlock_when_one_input_runs_far_ahead(tmp_path, namespace):
    # b's samples all come after a's last: the merge must hold b back with small queues and still finish.
    pipe = load_text(tmp_path, two_sources(namespace, 1000, 1, 200, ", queue: {size: 32}"))
    code, ops, _ = run(pipe)
    assert code == 0 and len(ops["sink"].seen) == 400
    order = [(t, port) for port, t, _ in ops["sink"].seen]
    assert order == sorted(order)


def test_block_policy_loses_nothing_at_full_speed(tmp_path, namespace):
    pipe = load_text(
        tmp_path,
        f"""
name: lossless
namespace: {namespace}
operators:
  - {{name: gen, type: generator, params: {{message: Scalar, count: 20000, rate_hz: 1000}}, outputs: {{out: x}}}}
  - {{name: slow, type: map, inputs: {{in: x}}, outputs: {{out: y}}, params: {{message: Scalar, gain: 3}}, queue: {{size: 64}}}}
  - {{name: sink, type: test_collect, inputs: {{a: y}}}}
""",
    )
    code, ops, runtime = run(pipe)
    assert code == 0
    assert len(ops["sink"].seen) == 20000
    assert all(r.stats.dropped == 0 for r in runtime.runners)


def test_drop_oldest_counts_what_it_drops(tmp_path, namespace):
    pipe = load_text(
        tmp_path,
        f"""
name: lossy
namespace: {namespace}
operators:
  - {{name: gen, type: generator, params: {{message: Scalar, count: 400}}, outputs: {{out: x}}}}
  - {{name: sink, type: test_sleepy, params: {{seconds: 0.002}}, inputs: {{in: x}}, queue: {{size: 32, policy: drop_oldest}}}}
""",
    )
    code, ops, runtime = run(pipe)
    sink = next(r for r in runtime.runners if r.name == "sink")
    assert code == 0
    assert sink.stats.dropped > 0
    assert sink.stats.received + sink.stats.dropped == 400
    assert ops["sink"].handled == sink.stats.received


@pytest.fixture
def switching_often():
    """The interpreter switches threads every microsecond, so two threads interleave at nearly every step."""
    previous = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)
    yield
    sys.setswitchinterval(previous)


def test_a_handoff_wakes_its_taker_for_every_sample_however_the_two_threads_interleave(switching_often):
    """An input fed by an operator of its own process: a producer that hands over while the taker waits, or is on
    its way to wait, must wake it. Each sample is the last for a moment (the producer waits until it is taken), as
    a sensor's sample before a pause, or an end of stream, is; the taker must not sleep on it."""
    handoff, taken, count = Handoff(), [], 20_000

    def take() -> None:
        while len(taken) < count:
            taken.append(handoff.recv()[0])

    threading.Thread(target=take, daemon=True).start()
    for index in range(count):
        handoff.put(index.to_bytes(4, "little"), b"")
        deadline = time.monotonic() + 2
        while len(taken) <= index:
            assert time.monotonic() < deadline, f"the taker sleeps on sample {index}"
    assert [int.from_bytes(header, "little") for header in taken] == list(range(count))


def test_a_drop_oldest_handoff_keeps_the_newest_and_closing_it_stops_a_waiting_taker():
    handoff = Handoff(3)
    for index in range(10):
        handoff.put(bytes([index]), b"")
    assert [handoff.recv()[0][0] for _ in range(3)] == [7, 8, 9] and handoff.try_recv() is None
    stopped = threading.Event()

    def take() -> None:
        with pytest.raises(zenoh.ZError, match="the run stopped"):  # as a closed Zenoh subscriber's recv
            handoff.recv()
        stopped.set()

    threading.Thread(target=take, daemon=True).start()
    assert wait_for(lambda: handoff._waiting)  # the taker waits on the empty handoff
    handoff.close()
    assert stopped.wait(2)


@pytest.mark.parametrize(
    "sink",
    [
        "{name: sink, type: test_collect, inputs: {a: x}}",
        "{name: sink, type: test_collect, params: {ports: 2}, inputs: {a: x, b: x}}",
        "{name: sink, type: test_collect, params: {ports: 2}, inputs: {a: x, b: x}, order: arrival}",
    ],
    ids=["one input", "a merge", "arrival order"],
)
def test_a_stopped_run_ends_an_operator_that_waits_on_an_operator_of_its_process_with_its_on_end(
    tmp_path, namespace, sink
):
    runtime = Runtime(
        load_text(
            tmp_path,
            f"""
name: onend
namespace: {namespace}
operators:
  - {{name: gen, type: generator, params: {{message: Scalar, count: 100, rate_hz: 1, realtime: true}}, outputs: {{out: x}}}}
  - {sink}
""",
        ),
        log=lambda line: None,
    )
    with running(runtime):
        sink = runtime.runners[1]  # its first sample handled, it waits for the next, a second later
        assert wait_for(
            lambda: sink.stats.handled >= 1 and (sink.inputs.awaiting or sink.inputs.order == "arrival"), 10
        )
    assert runtime.runners[1].operator.ended, "on_end was not called when the run stopped"


class SameBytes(Operator):
    """Emits one Tensor payload, the same bytes object, three times."""

    outputs = {"out": "Tensor"}

    def setup(self) -> None:
        self.payload = messages.get("Tensor").encode(np.arange(4.0))

    def run(self) -> None:
        for index in range(3):
            self.emit("out", self.payload, index)


registry.register("test_same_bytes", SameBytes)


class PayloadBytes(bytes):
    """What an operator may emit as a ready payload: bytes, or a subclass of them."""


class EmitsPayloads(Operator):
    outputs = {"out": "Scalar"}

    def run(self) -> None:
        for index in range(3):
            self.emit("out", PayloadBytes(b'{"value": %d}' % index), index)


registry.register("test_emits_payloads", EmitsPayloads)


def into_a_sink(tmp_path, namespace: str, source_type: str) -> dict[str, Operator]:
    """The operators of a run of one source into a collecting sink, in one process, which must end well."""
    code, ops, _ = run(
        load_text(
            tmp_path,
            f"""
name: {source_type}
namespace: {namespace}
operators:
  - {{name: src, type: {source_type}, outputs: {{out: x}}}}
  - {{name: sink, type: test_collect, inputs: {{a: x}}}}
""",
        )
    )
    assert code == 0
    return ops


def test_a_payload_emitted_as_a_bytes_subclass_reaches_an_operator_of_the_same_process(tmp_path, namespace):
    ops = into_a_sink(tmp_path, namespace, "test_emits_payloads")
    assert [data["value"] for _, _, data in ops["sink"].seen] == [0.0, 1.0, 2.0]


def test_an_operator_of_the_same_process_gets_the_very_bytes_published_not_a_copy(tmp_path, namespace):
    ops = into_a_sink(tmp_path, namespace, "test_same_bytes")
    published = np.frombuffer(ops["src"].payload, np.uint8)
    assert len(ops["sink"].seen) == 3
    assert all(np.shares_memory(data, published) and list(data) == [0, 1, 2, 3] for _, _, data in ops["sink"].seen)


def test_operator_exception_names_operator_port_key_and_time(tmp_path, namespace):
    pipe = load_text(
        tmp_path,
        f"""
name: faulty
namespace: {namespace}
operators:
  - {{name: gen, type: generator, params: {{message: Scalar, count: 1000, rate_hz: 10}}, outputs: {{out: x}}}}
  - {{name: fragile, type: test_boom, params: {{at: 3}}, inputs: {{in: x}}, outputs: {{out: y}}}}
  - {{name: sink, type: test_collect, inputs: {{a: y}}}}
""",
    )
    lines: list[str] = []
    runtime = Runtime(pipe, log=lines.append)
    started = time.monotonic()
    assert runtime.run() == 1
    assert time.monotonic() - started < 5
    message = "\n".join(lines)
    assert "operator 'fragile'" in message and "ValueError('boom')" in message
    assert "the run stops (on_error: stop; `on_error: skip` or `restart` on the operator goes on" in message
    assert f"input 'in' key '{namespace}/x' at event time 300000000" in message
    assert "Traceback (most recent call last)" in message and "ValueError: boom" in message  # where it raised
    fragile = next(runner for runner in runtime.runners if runner.name == "fragile")
    assert fragile.stats.errors == 1  # the summary counts the error that stopped the run
    assert [row.split()[6] for row in runtime.summary().splitlines() if row.startswith("fragile")] == ["1"]


def test_on_error_skip_counts_and_goes_on(tmp_path, namespace):
    pipe = load_text(
        tmp_path,
        f"""
name: skipping
namespace: {namespace}
operators:
  - {{name: gen, type: generator, params: {{message: Scalar, count: 10}}, outputs: {{out: x}}}}
  - {{name: fragile, type: test_boom, params: {{at: 3}}, inputs: {{in: x}}, outputs: {{out: y}}, on_error: skip}}
  - {{name: sink, type: test_collect, inputs: {{a: y}}}}
""",
    )
    code, ops, runtime = run(pipe)
    assert code == 0
    assert len(ops["sink"].seen) == 9
    assert next(r for r in runtime.runners if r.name == "fragile").stats.errors == 1


def restarting(namespace: str, max_restarts: int, at: int = 3) -> str:
    return f"""
name: restarting
namespace: {namespace}
operators:
  - {{name: gen, type: generator, params: {{message: Scalar, count: 10}}, outputs: {{out: x}}}}
  - {{name: fragile, type: test_boom, params: {{at: {at}}}, inputs: {{in: x}}, outputs: {{out: y}}, on_error: restart,
     max_restarts: {max_restarts}}}
  - {{name: sink, type: test_collect, params: {{ports: 2}}, inputs: {{a: y, b: x}}}}
"""


def test_on_error_restart_makes_the_operator_anew_and_goes_on(tmp_path, namespace):
    lines: list[str] = []
    runtime = Runtime(load_text(tmp_path, restarting(namespace, 3)), log=lines.append)
    assert runtime.run() == 0
    fragile = next(r for r in runtime.runners if r.name == "fragile")
    seen = runtime.runners[2].operator.seen
    sent = [t for port, t, _ in seen if port == "b"]
    passed = [sent.index(t) for port, t, _ in seen if port == "a"]
    assert passed == [0, 1, 2, 4, 5, 6, 8, 9]  # 3 raised; the new instance counted from 0 again, so 7 raised too
    assert fragile.stats.errors == 2 and fragile.operator.counters["restarts"] == 2
    assert sum("made anew (restart 1 of 3, on_error: restart)" in line for line in lines) == 1
    assert "restarts=2" in runtime.summary()


def test_on_error_restart_stops_the_run_once_its_restarts_are_spent(tmp_path, namespace):
    lines: list[str] = []
    runtime = Runtime(load_text(tmp_path, restarting(namespace, 5, at=0)), log=lines.append)
    assert runtime.run() == 1  # each instance raises on its first sample: five restarts, and the sixth stops the run
    assert [line.split("; ")[1].split("\n")[0] for line in lines if "made anew" in line] == [
        f"skipped, and made anew (restart {n} of 5, on_error: restart)" for n in range(1, 6)
    ]  # each one told
    assert any("raised ValueError('boom')" in line and "no restarts left (max_restarts: 5)" in line for line in lines)
    assert not [port for port, _, _ in runtime.runners[2].operator.seen if port == "a"]


def ticking(tmp_path, namespace: str, count: int, rate_hz: float, tick: str, last: str):
    """The pipeline ``ticking``, with no Ticker made yet: ``count`` Scalars at ``rate_hz`` of wall-clock time into
    a test_ticker (``tick``: more of its YAML fields) and on, over key y, into ``last`` (an operator's YAML)."""
    Ticker.made.clear()
    return load_text(
        tmp_path,
        f"""
name: ticking
namespace: {namespace}
operators:
  - {{name: gen, type: generator, params: {{message: Scalar, count: {count}, rate_hz: {rate_hz}, realtime: true}}, outputs: {{out: x}}}}
  - {{name: tick, type: test_ticker, inputs: {{in: x}}, outputs: {{out: y}}{tick}}}
  - {last}
""",
    )


def test_restart_retires_the_old_instance_and_its_own_thread(tmp_path, namespace):
    pipe = ticking(
        tmp_path,
        namespace,
        5,
        20,
        ", on_error: restart",
        "{name: sink, type: test_collect, inputs: {a: y}, order: arrival}",
    )
    runtime = Runtime(pipe, log=lambda line: None)
    assert runtime.run() == 0
    old, new = Ticker.made  # the third sample raised; the new instance took three, and raised on none
    assert not old.thread.is_alive() and old.stopping
    numbers = [data["value"] for _, _, data in runtime.runners[2].operator.seen]
    restarted = numbers.index(1.0)
    assert numbers[restarted:].count(0.0) <= 1  # one emit may have been under way when it was retired
    assert runtime.runners[1].operator.counters["restarts"] == 1


BURST = "{name: up, type: test_burst, params: {factor: 100}, inputs: {in: x}, outputs: {fine: f, idle: e}}"
"""Each sample made 100 on ``up``'s output f, while e stays idle."""
RELAY = "{name: relay, type: map, params: {message: Scalar}, inputs: {in: f}, outputs: {out: g}, queue: {size: 32}}"


def into_a_merge(tmp_path, namespace: str, count: int, producer: str, inputs: str):
    """``count`` samples through ``producer`` (YAML of the operators between, the first taking x) into a merge with
    a queue of 32 that takes ``inputs``."""
    return load_text(
        tmp_path,
        f"""
name: merging
namespace: {namespace}
operators:
  - {{name: gen, type: generator, params: {{message: Scalar, count: {count}}}, outputs: {{out: x}}}}
  - {producer}
  - {{name: sink, type: test_collect, params: {{ports: 2}}, inputs: {inputs}, queue: {{size: 32}}}}
""",
    )


class SlowOnSparse(Operator):
    """A merge whose handler takes at least 3 ms for each sample of ``sparse``."""

    inputs = {"busy": "Scalar", "sparse": "Scalar"}

    def on_sample(self, port, sample) -> None:
        if port == "sparse":
            time.sleep(0.003)


registry.register("test_slow_on_sparse", SlowOnSparse)


def test_every_handler_call_of_a_merge_is_timed(tmp_path, namespace):
    """Two calls of a merge may come with no sample taken in between (the other input gave a watermark, or had
    passed already): neither call may lose its timing to the other."""
    code, _, runtime = run(
        load_text(
            tmp_path,
            f"""
name: timed
namespace: {namespace}
operators:
  - {{name: gen, type: generator, params: {{message: Scalar, count: 1000}}, outputs: {{out: x}}}}
  - {{name: split, type: test_split, params: {{every: 50}}, inputs: {{in: x}}, outputs: {{busy: b, sparse: s}}}}
  - {{name: merge, type: test_slow_on_sparse, inputs: {{busy: b, sparse: s}}}}
""",
        )
    )
    stats = next(runner for runner in runtime.runners if runner.name == "merge").stats
    assert code == 0 and stats.handled == stats.received == 1020
    assert stats.p99_us() >= 3000, "the 2% of calls that take 3 ms are the p99"


def test_a_burst_on_one_output_does_not_leave_a_merge_waiting_on_the_idle_one(tmp_path, namespace):
    """The producer fills the merge's queue for ``fine`` with one sample's burst: unless it tells ``idle``'s
    watermark while emitting, the merge waits on ``idle`` and the producer on ``fine`` for ever."""
    runtime = Runtime(into_a_merge(tmp_path, namespace, 20, BURST, "{a: f, b: e}"), log=lambda line: None)
    assert run_within(runtime, 20, "the merge waited for ever on the idle output") == 0
    assert len(runtime.runners[2].operator.seen) == 2000


@pytest.mark.parametrize("queue", ["{size: 32}", "{size: 32, max_bytes: 100}"], ids=["32", "room for 3"])
@pytest.mark.parametrize("inputs", ["{a: sparse, b: busy}", "{a: busy, b: sparse}"])
def test_a_merge_of_a_busy_and_a_sparse_output_of_one_producer_runs_with_the_smallest_queue(
    tmp_path, namespace, inputs, queue
):
    """The sparse output's watermark lags up to two punctuations: the merge must say how far it has taken the busy
    one whenever it waits, or the producer is held back with less than the merge's queue waiting. With room for
    fewer samples than a punctuation's 16 (Scalars of about 30 bytes within max_bytes 100), the producer must also
    tell the sparse output how far it has got whenever it is held back on the busy one."""
    pipe = into_a_merge(
        tmp_path,
        namespace,
        2000,
        "{name: split, type: test_split, params: {every: 50}, inputs: {in: x}, outputs: {busy: busy, sparse: sparse}}",
        inputs,
    )
    pipe = load_text(tmp_path, pipe.source.replace("queue: {size: 32}", f"queue: {queue}"))
    runtime = Runtime(pipe, log=lambda line: None)
    assert run_within(runtime, 20, "the merge waited for ever on the sparse output") == 0
    assert len(runtime.runners[2].operator.seen) == 2040


class CatchUp(Operator):
    """For each sample, emits on a and b in turn at four times up to the sample's, 1 ms apart: a simulation that
    catches up to its command, as the MuJoCo operator does in lockstep."""

    inputs = {"in": "Scalar"}
    outputs = {"a": "Scalar", "b": "Scalar"}

    def on_sample(self, port, sample) -> None:
        for lag in (3, 2, 1, 0):
            self.emit("a", sample.data, sample.time_ns - lag * 1_000_000)
            self.emit("b", sample.data, sample.time_ns - lag * 1_000_000)


registry.register("test_catch_up", CatchUp)


def test_a_producer_held_back_tells_its_other_outputs_the_time_of_what_it_holds_back(tmp_path, namespace):
    """Held back on a in the middle of a handler that stamps its samples before the input's time, the producer tells
    b that it has got to the held sample's time, not to the input's: b's next samples come before the input's."""
    pipe = load_text(
        tmp_path,
        f"""
name: told
namespace: {namespace}
operators:
  - {{name: gen, type: generator, params: {{message: Scalar, count: 1}}, outputs: {{out: x}}}}
  - {{name: catch, type: test_catch_up, inputs: {{in: x}}, outputs: {{a: a, b: b}}}}
  - {{name: slow, type: test_sleepy, params: {{seconds: 0.05}}, inputs: {{in: a}}, queue: {{max_bytes: 1}}}}
  - {{name: sink, type: test_collect, inputs: {{a: b}}}}
""",
    )
    runtime = Runtime(pipe, log=lambda line: None)  # its session listens on the rendezvous the listener meets
    listener = bus.open_session({"connect": {"endpoints": [bus.RENDEZVOUS]}})
    heard = listener.declare_subscriber(f"{namespace}/b", zenoh.handlers.FifoChannel(64))
    assert wait_for(lambda: subscribed_outside(runtime, "catch", "b"))
    code = runtime.run()
    headers = [HEADER.unpack(sample.attachment.to_bytes()) for sample in iter(heard.try_recv, None)]
    listener.close()
    assert code == 0 and len(runtime.runners[3].operator.seen) == 4
    watermarks = [time_ns for kind, time_ns, _, _ in headers if kind == WATERMARK]
    assert watermarks and watermarks[0] == -2_000_000, headers


@pytest.mark.parametrize(
    "operators, inputs, ring",
    [
        (
            BURST,
            "{a: e, b: f}",
            [
                "'sink' waits for input 'a' (key {ns}/e) from 'up'",
                "'up' waits for 'sink' to take more of {ns}/f (input 'b', queue 32)",
            ],
        ),
        (
            BURST + "\n  - " + RELAY,
            "{a: e, b: g}",
            [
                "'sink' waits for input 'a' (key {ns}/e) from 'up'",
                "'up' waits for 'relay' to take more of {ns}/f (input 'in', queue 32)",
                "'relay' waits for 'sink' to take more of {ns}/g (input 'b', queue 32)",
            ],
        ),
    ],
    ids=["direct", "through a relay"],
)
def test_operators_that_wait_on_each_other_fail_the_run_saying_why(tmp_path, namespace, operators, inputs, ring):
    """With the idle output first in port order, the merge must see it pass the burst's time (a later sample on
    it would come first); the producer cannot get there before the merge takes more of the burst."""
    lines: list[str] = []
    runtime = Runtime(into_a_merge(tmp_path, namespace, 20, operators, inputs), log=lines.append)
    assert run_within(runtime, 20, "the operators waited on each other for ever") == 1
    told = "operator 'sink': " + "; ".join(ring).replace("{ns}", namespace) + ": each waits on the next"
    advice = "give the merge a queue that holds the burst (queue: {size: N}, or {size: N, max_bytes: B} for large"
    assert any(line.startswith(told) and advice in line for line in lines), lines


@pytest.mark.parametrize("first_s", [0.3, 1.2], ids=["first tick early", "first tick after the watch's second"])
def test_a_wait_on_an_operator_whose_own_thread_emits_is_no_deadlock(tmp_path, namespace, first_s):
    """The merge waits on ``clock``, whose handler waits on ``up``, which the merge holds back: a ring, but the
    clock's own thread ends the merge's wait (at event time 1 s, past the whole burst)."""
    clock = f"{{name: clock, type: test_clock, params: {{first_s: {first_s}}}, inputs: {{in: e}}, outputs: {{out: c}}}}"
    runtime = Runtime(
        into_a_merge(tmp_path, namespace, 20, BURST + "\n  - " + clock, "{a: c, b: f}"), log=lambda line: None
    )
    assert run_within(runtime, 20, "the merge waited for ever") == 0
    assert [port for port, _, _ in runtime.runners[3].operator.seen].count("b") == 2000


def test_a_ring_through_an_operator_whose_own_thread_has_ended_is_a_deadlock(tmp_path, namespace):
    """Its one tick (event time 0) leaves the merge waiting on it for ever: nothing else will emit for it."""
    clock = "{name: clock, type: test_clock, params: {first_s: 0.1, ticks: 1}, inputs: {in: e}, outputs: {out: c}}"
    lines: list[str] = []
    runtime = Runtime(into_a_merge(tmp_path, namespace, 20, BURST + "\n  - " + clock, "{a: c, b: f}"), log=lines.append)
    assert run_within(runtime, 20, "the operators waited on each other for ever") == 1
    assert any(
        line.startswith(
            f"operator 'sink': 'sink' waits for input 'a' (key {namespace}/c) from 'clock'; "
            f"'clock' waits for input 'in' (key {namespace}/e) from 'up'"
        )
        for line in lines
    ), lines


@contextmanager
def running(*runtimes: Runtime):
    """The runtimes running side by side, each on a thread, for the block; stopped and joined after it."""
    threads = [threading.Thread(target=runtime.run) for runtime in runtimes]
    for thread in threads:
        thread.start()
    try:
        yield
    finally:
        for runtime in runtimes:
            runtime.stop()
        for thread in threads:
            thread.join(10)


def test_a_burst_into_a_merge_in_another_group_does_not_leave_it_waiting(tmp_path, namespace, router):
    """As above, across sessions: the producer waits for the merge to take its samples, so the merge must say
    how far it has taken ``fine`` before it waits on ``idle``."""
    pipe = load_text(
        tmp_path,
        f"""
name: bursting
namespace: {namespace}
{meeting_at(router)}
operators:
  - {{name: gen, type: generator, group: work, params: {{message: Scalar, count: 20}}, outputs: {{out: x}}}}
  - {{name: up, type: test_burst, group: work, params: {{factor: 100}}, inputs: {{in: x}}, outputs: {{fine: f, idle: e}}}}
  - {{name: sink, type: test_collect, group: merge, params: {{ports: 2}}, inputs: {{a: f, b: e}}, queue: {{size: 32}}}}
""",
    )
    merge = Runtime(pipe, groups=["merge"], log=lambda line: None)
    work = Runtime(pipe, groups=["work"], log=lambda line: None)
    assert run_groups(merge, work, seconds=30, hung="the merge and its producer waited on each other") == [0, 0]
    times = [time_ns for _, time_ns, _ in merge.runners[0].operator.seen]
    assert len(times) == 2000 and times == sorted(times)


def slow_consumer_groups(
    tmp_path, namespace: str, count: int, seconds: float, pace: str = "", zenoh: str = ""
) -> tuple[Runtime, Runtime]:
    """Group compute (a consumer that sleeps ``seconds`` a sample, queue 32) and group sensors (``count``
    samples as fast as it may, or as ``pace``'s generator parameters say), each with a session of its own (its
    ``zenoh:`` section's, if any)."""
    pipe = load_text(
        tmp_path,
        f"""
name: paced
namespace: {namespace}
{zenoh}
operators:
  - {{name: gen, type: generator, group: sensors, params: {{message: Scalar, count: {count}{pace}}}, outputs: {{out: x}}}}
  - {{name: slow, type: test_sleepy, group: compute, params: {{seconds: {seconds}}}, inputs: {{in: x}}, queue: {{size: 32}}}}
""",
    )
    return Runtime(pipe, groups=["compute"], log=lambda line: None), Runtime(
        pipe, groups=["sensors"], log=lambda line: None
    )


def test_a_merge_that_waits_on_a_producer_of_another_group_feeding_it_twice_is_told_why(
    tmp_path, namespace, monkeypatch
):
    """The wait of the test above, across groups: this process cannot see that the producer waits too, so the
    merge's group says what it sees and what would undo it, once."""
    monkeypatch.setattr(watchdog, "STALL_NOTICE_S", 0.5)
    text = into_a_merge(tmp_path, namespace, 20, BURST, "{a: e, b: f}").source
    pipe = load_text(
        tmp_path,
        text.replace("outputs: {out: x}}", "outputs: {out: x}, group: work}").replace(
            "outputs: {fine: f, idle: e}}", "outputs: {fine: f, idle: e}, group: work}"
        ),
    )
    lines: list[str] = []
    merge, work = (
        Runtime(pipe, groups=["main"], log=lines.append),
        Runtime(pipe, groups=["work"], log=lambda line: None),
    )
    with running(merge, work):
        assert wait_for(lambda: any("has waited" in line for line in lines), 20), lines
    told = [line for line in lines if "has waited" in line]
    assert len(told) == 1 and told[0].startswith("operator 'sink': has waited "), told
    for part in (
        f"s for input 'a' (key {namespace}/e) to pass event time 0; 'up' (group work) publishes it and "
        f"input 'b''s key {namespace}/f",
        "give 'sink' a queue that holds them (queue: {size: N}, or {size: N,",
    ):
        assert part in told[0], told


def how_far_ahead(sent, taken, after: int, every_s: float) -> list[int]:
    """How many samples a running producer (its Stats ``sent``) was ahead of its consumer (``taken``), looked at 50
    times ``every_s`` apart once the consumer has taken ``after``."""
    assert wait_for(lambda: taken.received >= after, 20)
    ahead = []
    for _ in range(50):
        ahead.append(sent.emitted - taken.received)  # the producer's count read first: this can only be less
        time.sleep(every_s)
    return ahead


def test_a_producer_runs_at_most_a_queue_ahead_of_a_consumer_in_another_group(tmp_path, namespace, router):
    """Zenoh's own buffers between sessions hold thousands of small samples: without the consumer's word the
    producer would be done before the consumer had taken a tenth."""
    compute, sensors = slow_consumer_groups(tmp_path, namespace, zenoh=meeting_at(router), count=5000, seconds=0.002)
    with running(compute, sensors):
        ahead = how_far_ahead(sensors.runners[0].stats, compute.runners[0].stats, after=50, every_s=0.01)
    assert 0 < max(ahead) <= 32, ahead


LARGE = "message: Tensor, channels: 8192"  # 65,664 bytes a sample: 64 KiB of float64 and the .npy header


@pytest.mark.parametrize("apart", [False, True], ids=["one process", "two groups"])
def test_a_producer_of_large_samples_runs_at_most_max_bytes_ahead_of_its_consumer(tmp_path, namespace, router, apart):
    """A queue of 4096 such samples would hold 256 MiB: the producer stops once what its consumer has not taken
    would pass the consumer's max_bytes, here 3 samples."""
    pipe = load_text(
        tmp_path,
        f"""
name: large
namespace: {namespace}
{meeting_at(router)}
operators:
  - {{name: gen, type: generator, group: sensors, params: {{{LARGE}, count: 400}}, outputs: {{out: x}}}}
  - {{name: slow, type: test_sleepy, group: {"compute" if apart else "sensors"}, params: {{seconds: 0.002}},
     inputs: {{in: x}}, queue: {{max_bytes: 262144}}}}
""",
    )
    runtimes = [
        Runtime(pipe, groups=[group], log=lambda line: None) for group in (["compute"] if apart else []) + ["sensors"]
    ]
    runners = {runner.name: runner for runtime in runtimes for runner in runtime.runners}
    with running(*runtimes):
        ahead = how_far_ahead(runners["gen"].stats, runners["slow"].stats, after=20, every_s=0.005)
    assert 0 < max(ahead) <= 3, ahead


@pytest.mark.parametrize("order", ["one input", "event_time", "arrival"])
def test_samples_larger_than_max_bytes_go_one_at_a_time_into_every_kind_of_input(tmp_path, namespace, order):
    """With room for one sample, and a word from the consumer only every quarter queue (1024 samples), the
    consumer must say how far it has taken whenever it runs dry, or each waits on the other."""
    two = order != "one input"
    pipe = load_text(
        tmp_path,
        f"""
name: alone
namespace: {namespace}
operators:
  - {{name: a, type: generator, params: {{{LARGE}, count: 30}}, outputs: {{out: a}}}}
  - {{name: b, type: generator, params: {{{LARGE}, count: 30}}, outputs: {{out: b}}}}
  - {{name: sink, type: test_collect, params: {{ports: {2 if two else 1}}}, inputs: {{a: a{", b: b" if two else ""}}},
     queue: {{max_bytes: 1000}}{f", order: {order}" if two else ""}}}
  - {{name: other, type: test_collect, inputs: {{a: b}}}}
""",
    )
    runtime = Runtime(pipe, log=lambda line: None)
    assert run_within(runtime, 20, "producer and consumer waited on each other") == 0
    assert len(runtime.runners[2].operator.seen) == (60 if two else 30)


class SlowArrivals(Operator):
    """Notes the port of each sample it takes, taking 1 ms for each."""

    inputs = {"a": "*", "b": "*"}

    def setup(self) -> None:
        self.ports: list[str] = []

    def on_sample(self, port, sample) -> None:
        self.ports.append(port)
        time.sleep(0.001)


registry.register("test_slow_arrivals", SlowArrivals)


def test_an_arrival_merge_lets_a_producer_of_large_samples_go_on_while_its_other_input_stays_busy(tmp_path, namespace):
    """Room for three large samples on b, while a brings samples faster than the merge takes them, so it never
    waits: b must say how far it has taken each time it runs dry, not only every quarter queue, or its producer
    waits until a ends, 3 s on. (Each word waits behind what a has queued before it, which grows: a few rounds of
    three, not many.)"""
    runtime = Runtime(
        load_text(
            tmp_path,
            f"""
name: arrivals
namespace: {namespace}
operators:
  - {{name: busy, type: generator, params: {{message: Scalar, rate_hz: 2000, duration_s: 3, realtime: true}},
     outputs: {{out: a}}}}
  - {{name: large, type: generator, params: {{{LARGE}, count: 9}}, outputs: {{out: b}}}}
  - {{name: merge, type: test_slow_arrivals, inputs: {{a: a, b: b}}, order: arrival, queue: {{max_bytes: 262144}}}}
""",
        ),
        log=lambda line: None,
    )
    with running(runtime):
        assert wait_for(lambda: runtime.runners[2].ready.is_set(), 10)
        ports = runtime.runners[2].operator.ports
        assert wait_for(lambda: ports.count("b") == 9, 2), f"{ports.count('b')} of 9 large samples in 2 s"


def test_what_another_run_says_on_a_pipelines_keys_does_not_move_a_producer_in_its_consumers_process(
    tmp_path, namespace
):
    """Another run of the same pipeline on the machine says how far its consumer has taken the stream on the same
    key as this run's consumer: the producer beside its consumer reads the consumer itself, so it stays a queue
    ahead of it."""
    runtime = Runtime(
        load_text(
            tmp_path,
            f"""
name: twice
namespace: {namespace}
operators:
  - {{name: gen, type: generator, params: {{message: Scalar, count: 3000}}, outputs: {{out: x}}}}
  - {{name: sink, type: test_sleepy, params: {{seconds: 0.005}}, inputs: {{in: x}}, queue: {{size: 32}}}}
""",
        ),
        log=lambda line: None,
    )
    other = bus.open_session({"connect": {"endpoints": [bus.RENDEZVOUS]}})
    word = other.declare_publisher(f"@flowcore/{namespace}/twice/taken/sink/in")
    taken, sent = runtime.runners[1].stats, runtime.runners[0].stats
    with running(runtime):
        assert wait_for(lambda: taken.received >= 5, 10)
        for _ in range(50):
            word.put((10**6).to_bytes(8, "little", signed=True))  # the other run's consumer is far ahead
            time.sleep(0.004)
        ahead = sent.emitted - taken.received
    other.close()
    assert ahead <= 32 + 1, f"the producer ran {ahead} samples ahead of its consumer"


def test_a_producer_held_back_by_a_consumer_of_its_process_goes_on_a_quarter_queue_at_a_time(
    tmp_path, namespace, monkeypatch
):
    """Let go for every sample the consumer takes, the producer would wake and wait again for each one."""
    waits = []
    await_credit = Outputs._await_credit
    monkeypatch.setattr(
        Outputs,
        "_await_credit",
        lambda outputs, output, time_ns: waits.append(output.next_seq) or await_credit(outputs, output, time_ns),
    )
    code, ops, _ = run(
        load_text(
            tmp_path,
            f"""
name: held
namespace: {namespace}
operators:
  - {{name: gen, type: generator, params: {{message: Scalar, count: 400}}, outputs: {{out: x}}}}
  - {{name: sink, type: test_sleepy, params: {{seconds: 0.001}}, inputs: {{in: x}}, queue: {{size: 32}}}}
""",
        )
    )
    assert code == 0 and ops["sink"].handled == 400
    assert len(waits) <= 400 // 8 + 2, f"held back {len(waits)} times for 400 samples through a queue of 32"


def test_a_producer_waits_again_for_a_consumer_group_started_anew(tmp_path, namespace, router):
    """Once the first consumer's group has gone, the producer does not wait for it; the new one, once heard
    from, holds it back again."""
    compute, sensors = slow_consumer_groups(
        tmp_path,
        namespace,
        zenoh=meeting_at(router),
        count=100_000,
        seconds=0.002,
        pace=", rate_hz: 2000, realtime: true",
    )
    producer = sensors.runners[0]
    with running(compute, sensors):
        assert wait_for(lambda: producer.outputs.held_back is not None, 20)
        compute.session.close()  # as its process dying would: no word comes from it any more
        assert wait_for(lambda: producer.outputs.held_back is None, 10)  # so it let go of the producer
        again = Runtime(compute.pipeline, groups=["compute"], log=lambda line: None)  # once it has gone
        with running(again):
            assert wait_for(lambda: producer.outputs.held_back is not None, 20), "the new consumer did not hold it back"


class Gated(Operator):
    """A source that emits ``burst`` samples each time the test releases ``Gated.gate``, and nothing between: a
    producer that sends seldom (an episode at a time), so it looks at its consumers' credit seldom too."""

    outputs = {"out": "Scalar"}
    gate = threading.Semaphore(0)

    class Params(Params):
        burst: int = 1

    def run(self) -> None:
        sent = 0
        while not self.stopping:
            if Gated.gate.acquire(timeout=0.05):
                for _ in range(self.params.burst):
                    self.emit("out", {"value": float(sent)}, sent * 1_000_000)
                    sent += 1


registry.register("test_gated", Gated)


def test_a_consumer_group_gone_and_back_between_two_emits_is_not_waited_for_as_it_was(tmp_path, namespace, router):
    """The consumer's token goes and comes back while its producer sends nothing, so the producer hears both at
    its next send: it must count what the consumer that went had not acknowledged as missed, and not wait for the
    new one to acknowledge samples it was never sent (it would wait for ever, out of credit)."""
    Gated.gate = threading.Semaphore(0)
    pipe = load_text(
        tmp_path,
        f"""
name: seldom
namespace: {namespace}
{meeting_at(router)}
operators:
  - {{name: gen, type: test_gated, group: sensors, params: {{burst: 32}}, outputs: {{out: x}}}}
  - {{name: slow, type: test_lingering, group: compute, inputs: {{in: x}}, queue: {{size: 32}}}}
""",
    )
    compute, sensors = (Runtime(pipe, groups=[group], log=lambda line: None) for group in ("compute", "sensors"))
    gen, key = sensors.runners[0], f"{namespace}/x"
    consumers = gen.outputs.outputs["out"].consumers
    with running(compute, sensors):
        assert wait_for(lambda: "slow" in sensors.presence.present("ready"), 20)
        Gated.gate.release()  # 0 to 31, a queue's worth: the consumer takes 0 and holds it, acknowledging none
        assert wait_for(lambda: gen.stats.emitted == 32, 10)
        compute.session.close()  # as its process dying would
        assert wait_for(lambda: "slow" not in sensors.presence.present("ready"), 10)
        again = Runtime(pipe, groups=["compute"], log=lambda line: None)  # its group started anew
        with running(again):
            assert wait_for(lambda: "slow" in sensors.presence.present("ready"), 20)
            Gated.gate.release()  # 32 on: the consumer that went left the producer no credit
            assert wait_for(lambda: again.runners[0].stats.received >= 1, 10), (
                f"the producer waited for the new consumer, out of credit (it sent {gen.stats.emitted})"
            )
            assert consumers.missed_text(key, gen.outputs.outputs["out"].next_seq) == [
                f"'slow/in' missed at most 32 samples of {key} while it was gone"
            ]


def test_a_producer_group_started_anew_feeds_the_consumer_group_that_ran_on(tmp_path, namespace, router):
    """The new producer numbers its samples from 0 again: the consumer must say how far it has taken the new
    stream, not wait to reach the old one's numbers (the producer would wait for ever after a queue)."""

    def group(name: str, count: int) -> Runtime:
        pipe = load_text(
            tmp_path,
            f"""
name: restarted
namespace: {namespace}
{meeting_at(router)}
operators:
  - {{name: gen, type: generator, group: sensors, params: {{message: Scalar, count: {count}}}, outputs: {{out: x}}}}
  - {{name: slow, type: test_sleepy, group: compute, params: {{seconds: 0.001}}, inputs: {{in: x}}, queue: {{size: 32}}}}
""",
            f"{name}.yaml",
        )
        return Runtime(pipe, groups=[name.rstrip("0123456789")], log=lambda line: None)

    compute, first = group("compute", 100_000), group("sensors1", 100_000)
    codes = []
    consumer = threading.Thread(target=lambda: codes.append(compute.run()))
    consumer.start()
    threading.Thread(target=first.run, daemon=True).start()
    try:
        assert wait_for(lambda: compute.runners[0].stats.received >= 100, 20)
        first.stop()
        time.sleep(0.2)  # what was on its way is taken; well within the consumer's grace for a producer gone
        assert run_groups(group("sensors2", 300), seconds=20, hung="the new producer waited for ever") == [0]
        consumer.join(20)
    finally:
        compute.stop()
    assert codes == [0] and compute.runners[0].operator.handled >= 400


def test_a_thread_of_an_operator_held_back_when_the_run_stops_ends_quietly(tmp_path, namespace, monkeypatch):
    """It waits for room in its emit; the stop closes the session it looks at."""
    raised: list = []
    monkeypatch.setattr(threading, "excepthook", raised.append)
    pipe = ticking(
        tmp_path,
        namespace,
        100,
        1,
        "",
        "{name: slow, type: test_sleepy, params: {seconds: 5}, inputs: {in: y}, queue: {size: 32}}",
    )
    runtime = Runtime(pipe, log=lambda line: None)
    thread = threading.Thread(target=runtime.run)
    thread.start()
    assert wait_for(lambda: runtime.runners[1].outputs.held_back is not None, 10)
    runtime.stop()
    thread.join(10)
    Ticker.made[0].thread.join(5)
    assert not Ticker.made[0].thread.is_alive() and raised == []


def test_a_producer_held_back_by_a_consumer_whose_group_goes_away_goes_on(tmp_path, namespace, router):
    compute, sensors = slow_consumer_groups(tmp_path, namespace, count=300, seconds=0.05, zenoh=meeting_at(router))
    threading.Thread(target=compute.run, daemon=True).start()
    codes = []
    producer = threading.Thread(target=lambda: codes.append(sensors.run()))
    producer.start()
    assert wait_for(lambda: compute.runners[0].stats.received >= 3, 20)
    assert sensors.runners[0].stats.emitted < 300  # held back by the slow consumer
    compute.session.close()  # as its process dying would
    producer.join(10)
    if producer.is_alive():
        sensors.stop()
        pytest.fail("the producer waited for ever on a consumer that had gone")
    assert codes == [0] and sensors.runners[0].stats.emitted == 300


def test_an_acknowledgement_read_after_its_consumer_went_does_not_hold_the_producer_back(tmp_path, namespace, router):
    """What the consumer acknowledged before its group went can be read after its token's going (they come by
    different ways): the producer must not wait for it again, as it would for one whose token came back."""
    compute, sensors = slow_consumer_groups(
        tmp_path, namespace, count=600, seconds=0.05, pace=", rate_hz: 200, realtime: true", zenoh=meeting_at(router)
    )
    threading.Thread(target=compute.run, daemon=True).start()
    codes = []
    producer = threading.Thread(target=lambda: codes.append(sensors.run()))
    producer.start()
    gen = sensors.runners[0]
    assert wait_for(lambda: gen.outputs.held_back is not None, 20), "the consumer never held the producer back"
    consumer = gen.outputs.outputs["out"].consumers.consumers["slow/in"]
    compute.session.close()  # as its process dying would
    assert wait_for(lambda: not consumer.waited, 10), "the producer did not hear its consumer go"
    with client_of(router) as late:
        late.put(
            f"{presence_prefix(sensors.pipeline)}/taken/slow/in", consumer.taken.to_bytes(8, "little", signed=True)
        )
        producer.join(15)
    if producer.is_alive():
        sensors.stop()
        pytest.fail(f"a late acknowledgement held the producer back for ever (it sent {gen.stats.emitted})")
    assert codes == [0] and gen.stats.emitted == 600


def stopped_once_busy(runtime: Runtime) -> tuple[int, float]:
    """Run ``runtime`` and stop it (as Ctrl-C and SIGTERM do) once its second operator has a sample: the exit code,
    and how long the run took to return after the stop."""
    codes = []
    thread = threading.Thread(target=lambda: codes.append(runtime.run()))
    thread.start()
    assert wait_for(lambda: runtime.runners[1].stats.received >= 1)
    stopped = time.monotonic()
    runtime.stop()
    thread.join(10)
    assert not thread.is_alive(), "the stopped run did not return"
    return codes[0], time.monotonic() - stopped


def test_a_stop_ends_the_run_within_2_s_though_an_operator_is_busy_in_its_handler(tmp_path, namespace):
    pipe = load_text(
        tmp_path,
        f"""
name: busy
namespace: {namespace}
operators:
  - {{name: gen, type: generator, params: {{message: Scalar, count: 5}}, outputs: {{out: x}}}}
  - {{name: trainer, type: test_sleepy, params: {{seconds: 30}}, inputs: {{in: x}}}}
""",
    )
    code, seconds = stopped_once_busy(Runtime(pipe, log=lambda line: None))
    assert seconds < 3


@pytest.mark.parametrize("on_error", ["stop", "restart"])
def test_a_handler_that_fails_because_the_run_stopped_is_no_fault(tmp_path, namespace, on_error):
    Lingering.setups.clear()
    pipe = load_text(
        tmp_path,
        f"""
name: lingering
namespace: {namespace}
operators:
  - {{name: gen, type: generator, params: {{message: Scalar, count: 5}}, outputs: {{out: x}}}}
  - {{name: slow, type: test_lingering, inputs: {{in: x}}, on_error: {on_error}}}
""",
    )
    lines: list[str] = []
    code, _ = stopped_once_busy(Runtime(pipe, log=lines.append))
    assert code == 0 and lines == [] and len(Lingering.setups) == 1  # no fault, no restart


def test_blocking_operator_does_not_stall_the_others(tmp_path, namespace):
    pipe = load_text(
        tmp_path,
        f"""
name: concurrent
namespace: {namespace}
operators:
  - {{name: gen, type: generator, params: {{message: Scalar, count: 200}}, outputs: {{out: x}}}}
  - {{name: trainer, type: test_sleepy, params: {{seconds: 0.5}}, inputs: {{in: x}}, queue: {{size: 1000}}}}
  - {{name: fast, type: test_collect, inputs: {{a: x}}}}
""",
    )
    runtime = Runtime(pipe, log=lambda line: None)
    thread = threading.Thread(target=runtime.run)
    thread.start()
    fast = next(r for r in runtime.runners if r.name == "fast")
    deadline = time.monotonic() + 3
    while len(fast.operator.__dict__.get("seen", [])) < 200 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert len(fast.operator.seen) == 200, "a fast operator waited on a blocking one"
    trainer = next(r for r in runtime.runners if r.name == "trainer")
    assert trainer.operator.handled < 200
    runtime.stop()
    thread.join(3)
    assert not thread.is_alive()


def test_arrival_order_takes_every_input_as_it_comes_and_ends(tmp_path, namespace):
    text = two_sources(namespace, 100, 40, 300).replace("inputs: {a: a, b: b}", "inputs: {a: a, b: b}, order: arrival")
    code, ops, _ = run(load_text(tmp_path, text))
    assert code == 0 and ops["sink"].ended
    seen = ops["sink"].seen
    for port in ("a", "b"):
        times = [t for p, t, _ in seen if p == port]
        assert len(times) == 300 and times == sorted(times), f"input {port} lost or reordered samples"


def test_a_group_whose_partner_came_and_went_ends_instead_of_waiting(tmp_path, namespace, router):
    pipe = load_text(
        tmp_path,
        f"""
name: quick
namespace: {namespace}
{meeting_at(router)}
operators:
  - {{name: gen, type: generator, group: sensors, params: {{message: Scalar, count: 3}}, outputs: {{out: x}}}}
  - {{name: sink, type: test_collect, group: compute, inputs: {{a: x}}}}
""",
    )
    # what a partner group that ran and exited before this one looked for it leaves: its samples and end of stream
    compute = Runtime(pipe, groups=["compute"], log=lambda line: None)
    partner = compute.session.declare_publisher(f"{namespace}/x", encoding=bus.encoding("Scalar"))
    for seq in range(3):
        partner.put(messages.encode({"value": seq}), attachment=HEADER.pack(DATA, seq, seq, seq))
    partner.put(b"", attachment=HEADER.pack(END, 3, 3, 3))
    assert run_within(compute, 10, "the group waited for a partner that had already come and gone") == 0
    assert [data["value"] for _, _, data in compute.runners[0].operator.seen] == [0, 1, 2]


def test_a_group_stays_until_the_groups_that_take_its_keys_have_ended(tmp_path, namespace, router):
    """Closing a session can drop what is still on its way, so the source group waits for its consumer (the groups
    meet through a router, as `flow run --connect` makes them)."""
    pipe = load_text(
        tmp_path,
        f"""
name: linger
namespace: {namespace}
{meeting_at(router)}
operators:
  - {{name: gen, type: generator, group: sensors, params: {{message: Scalar, count: 100}}, outputs: {{out: x}}}}
  - {{name: slow, type: test_sleepy, group: compute, params: {{seconds: 0.01}}, inputs: {{in: x}}}}
""",
    )
    compute = Runtime(pipe, groups=["compute"], log=lambda line: None)
    sensors = Runtime(pipe, groups=["sensors"], log=lambda line: None)
    returned: dict[str, tuple[int, float]] = {}

    def run(name: str, runtime: Runtime) -> None:
        code = runtime.run()
        returned[name] = code, time.monotonic()

    threads = [threading.Thread(target=run, args=item) for item in (("compute", compute), ("sensors", sensors))]
    for thread in threads:
        thread.start()
    compute.runners[0].ended.wait(30)
    consumer_ended = time.monotonic()
    for thread in threads:
        thread.join(30)
    assert compute.runners[0].operator.handled == 100
    assert returned["compute"][0] == returned["sensors"][0] == 0
    assert returned["sensors"][1] > consumer_ended  # the source's emits were done a second before


def codes_once_the_producer_goes(consumer: Runtime, producer: Runtime, ready) -> list[int]:
    """Run both groups; once ``ready()``, close the producer's session, as its process dying would (no end of
    stream will come); the consumer's exit code, which it must give within 10 s."""
    codes = []
    threads = [
        threading.Thread(target=lambda: codes.append(consumer.run())),
        threading.Thread(target=producer.run, daemon=True),
    ]
    for thread in threads:
        thread.start()
    assert wait_for(ready)
    producer.session.close()
    threads[0].join(10)
    if threads[0].is_alive():
        consumer.stop()
        pytest.fail("the group waited for ever for a producer that had gone")
    return codes


def test_a_group_whose_producer_goes_away_before_its_end_fails_instead_of_hanging(tmp_path, namespace, router):
    pipe = load_text(
        tmp_path,
        f"""
name: orphan
namespace: {namespace}
{meeting_at(router)}
operators:
  - {{name: gen, type: generator, group: sensors, params: {{message: Scalar, count: 1000, rate_hz: 20, realtime: true}}, outputs: {{out: x}}}}
  - {{name: sink, type: test_collect, group: compute, inputs: {{a: x}}}}
""",
    )
    lines: list[str] = []
    compute = Runtime(pipe, groups=["compute"], log=lines.append)
    sensors = Runtime(pipe, groups=["sensors"], log=lambda line: None)
    assert codes_once_the_producer_goes(compute, sensors, lambda: compute.runners[0].stats.received >= 3) == [1]
    assert any(
        line.startswith(f"operator 'gen': went away before the end of stream of {namespace}/x") for line in lines
    )


def test_a_recording_of_a_key_whose_producer_goes_away_ends_with_what_it_has(tmp_path, namespace, router):
    """The recorder (a tap) waits for the end of stream of another group's key: that group dies instead."""
    path = tmp_path / "orphan.mcap"
    pipe = load_text(
        tmp_path,
        f"""
name: taped
namespace: {namespace}
{meeting_at(router)}
record: {{path: '{path}', keys: [x]}}
operators:
  - {{name: gen, type: generator, group: sensors, params: {{message: Scalar, count: 1000, rate_hz: 20, realtime: true}}, outputs: {{out: x}}}}
  - {{name: tick, type: generator, params: {{message: Scalar, count: 3}}, outputs: {{out: y}}}}
""",
    )
    lines: list[str] = []
    main = Runtime(pipe, groups=["main"], log=lines.append)
    sensors = Runtime(pipe, groups=["sensors"], log=lambda line: None)

    def ready() -> bool:  # the main group's own operator is done: only its recorder waits, for x
        return main.runners[0].ended.is_set() and sensors.runners[0].stats.emitted >= 5

    assert codes_once_the_producer_goes(main, sensors, ready) == [1]
    assert any(
        line.startswith(f"operator 'gen': went away before the end of stream of {namespace}/x") for line in lines
    )
    assert inspect(path).complete and len(list(read(path))) >= 5


def test_an_operator_given_a_cpu_runs_its_handlers_there(tmp_path, namespace):
    class WhereAmI(Operator):
        inputs = {"in": "Scalar"}

        def on_sample(self, port, sample) -> None:
            self.count(f"cpus={','.join(map(str, sorted(os.sched_getaffinity(0))))}")

    registry.register("test_where_am_i", WhereAmI)
    before = os.sched_getaffinity(0)
    code, ops, _ = run(
        load_text(
            tmp_path,
            f"""
name: pinned
namespace: {namespace}
operators:
  - {{name: gen, type: generator, params: {{message: Scalar, count: 3}}, outputs: {{out: x}}}}
  - {{name: here, type: test_where_am_i, cpu: 0, inputs: {{in: x}}}}
""",
        )
    )
    assert code == 0 and dict(ops["here"].counters) == {f"cpus={min(os.sched_getaffinity(0))}": 3}  # the first
    assert os.sched_getaffinity(0) == before  # the test's own thread is left as it was
