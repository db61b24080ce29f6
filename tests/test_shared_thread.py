"""Operators that share a thread (``thread: NAME``): the same samples, handler calls and recordings as on threads of
their own, one handler at a time on one thread, with nothing recursing or growing, and refused where they cannot."""

from __future__ import annotations

import os
import sys
import threading

import pytest
from test_loops import by_key, closed_form, loop_text, runner, values

from conftest import load_text, meeting_at, run, run_groups, run_within, unavailable
from flowcore import registry
from flowcore.operator import Operator
from flowcore.pipeline import PipelineError
from flowcore.runtime import Runtime, shared_thread


class Merge3(Operator):
    """Keeps every sample of its three inputs, in the order it is handed them."""

    inputs = {"a": "*", "b": "*", "c": "*"}

    def setup(self) -> None:
        self.seen: list = []

    def on_sample(self, port, sample) -> None:
        self.seen.append((sample.time_ns, port, sample.data))


class Depth(Operator):
    """Keeps each sample's value, and how deep in its thread's stack the handler ran, and on which thread."""

    inputs = {"in": "*"}

    def setup(self) -> None:
        self.seen: list = []
        self.depths: set[int] = set()
        self.threads: set[int] = set()

    def on_sample(self, port, sample) -> None:
        self.seen.append((sample.time_ns, sample.data))
        frame, depth = sys._getframe(), 0
        while frame is not None:
            frame, depth = frame.f_back, depth + 1
        self.depths.add(depth)
        self.threads.add(threading.get_ident())


registry.register("test_merge3", Merge3)
registry.register("test_depth", Depth)


def on_one_thread(text: str, *operators: str, thread: str = "loop") -> str:
    """``text`` with ``thread: NAME`` on the named operators (each written `- {name: X, type: ...` or as a block)."""
    for name in operators:
        flow, block = f"{{name: {name}, ", f"  - name: {name}\n"
        assert (flow in text) != (block in text), name
        text = text.replace(flow, f"{{name: {name}, thread: {thread}, ").replace(
            block, f"{block}    thread: {thread}\n"
        )
    return text


# --- the same run on one thread as on several --------------------------------------------------------------------


def test_a_loop_on_one_thread_records_what_it_records_on_two_byte_for_byte(tmp_path, namespace, router):
    """The halving loop, lockstep: controller and plant on one thread, on two, and on one thread fed by a source in
    another process (a group of its own), record the same payloads, event times and sequence numbers."""
    recordings = []
    for attempt, (shared, groups) in enumerate(
        ((False, ("main", "main")), (True, ("main", "main")), (True, ("source", "main")))
    ):
        out = tmp_path / f"run{attempt}.mcap"
        record = f"record: {{path: '{out}'}}"
        text = loop_text(f"{namespace}x{attempt}", 2_000, record=record, rate_hz=1000.0, zenoh=meeting_at(router))
        if groups[0] != "main":
            text = text.replace("type: generator, group: main", f"type: generator, group: {groups[0]}")
        if shared:
            text = on_one_thread(text, "controller", "plant")
        pipe = load_text(tmp_path, text, name=f"p{attempt}.yaml")
        runtimes = [Runtime(pipe, groups=[group], log=lambda line: None) for group in sorted(set(groups))]
        assert run_groups(*runtimes, seconds=120, hung=f"the loop did not end ({shared=}, {groups=})") == [0] * len(
            runtimes
        )
        main = next(runtime for runtime in runtimes if "main" in runtime.groups)
        assert (runner(main, "controller").thread is runner(main, "plant").thread) == shared
        recordings.append(by_key(out))
    assert recordings[1] == recordings[0], "on one thread the loop recorded otherwise than on two"
    assert recordings[2] == recordings[0], "on one thread fed from another process, the loop recorded otherwise"
    assert [len(recordings[0][key]) for key in ("target", "command", "state")] == [2_000, 2_000, 2_001]
    commands, states = closed_form(values(recordings[0]["target"]))
    assert values(recordings[0]["command"]) == commands and values(recordings[0]["state"]) == states


CHAIN = """
name: chain
namespace: {namespace}
record: {{path: '{out}'}}
operators:
  - {{name: source, type: generator, params: {{count: 3000, rate_hz: 1000, channels: 3}}, outputs: {{out: raw}}}}
  - {{name: double, type: map, params: {{gain: 2.0}}, inputs: {{in: raw}}, outputs: {{out: doubled}}}}
  - {{name: triple, type: map, params: {{gain: 3.0}}, inputs: {{in: doubled}}, outputs: {{out: tripled}}}}
  - {{name: sink, type: test_depth, inputs: {{in: tripled}}}}
"""


def test_a_chain_on_one_thread_is_called_there_and_gives_what_it_gives_on_threads_of_its_own(tmp_path, namespace):
    results = []
    for attempt, shared in enumerate((False, True)):
        out = tmp_path / f"chain{attempt}.mcap"
        text = CHAIN.format(namespace=f"{namespace}x{attempt}", out=out)
        if shared:
            text = on_one_thread(text, "double", "triple", "sink", thread="chain")
        code, ops, runtime = run(load_text(tmp_path, text, name=f"c{attempt}.yaml"))
        assert code == 0
        results.append((ops["sink"].seen, by_key(out)))
        if shared:
            assert ops["sink"].threads == {runner(runtime, "double").outputs.handler_thread}
            assert len({runner(runtime, name).thread for name in ("double", "triple", "sink")}) == 1
            assert runner(runtime, "source").thread is not runner(runtime, "sink").thread
            assert len(ops["sink"].depths) == 1  # every call from the thread's own loop, none inside an emit
    assert len(results[0][0]) == 3000
    assert results[1] == results[0]


def test_a_merge_on_a_shared_thread_takes_three_inputs_in_event_time_order(tmp_path, namespace):
    """Three sources at three rates, each through an operator on the thread, into a merge on it: every sample, in
    event-time order, ties in port order (the sources' first samples are all at time 0)."""
    text = f"""
name: merge
namespace: {namespace}
operators:
  - {{name: fast, type: generator, params: {{count: 900, rate_hz: 300}}, outputs: {{out: fast}}}}
  - {{name: mid, type: generator, params: {{count: 700, rate_hz: 233}}, outputs: {{out: mid}}}}
  - {{name: slow, type: generator, params: {{count: 100, rate_hz: 33}}, outputs: {{out: slow}}}}
  - {{name: a, type: map, thread: m, inputs: {{in: fast}}, outputs: {{out: a}}}}
  - {{name: b, type: map, thread: m, inputs: {{in: mid}}, outputs: {{out: b}}}}
  - {{name: c, type: map, thread: m, inputs: {{in: slow}}, outputs: {{out: c}}}}
  - {{name: merge, type: test_merge3, thread: m, inputs: {{a: a, b: b, c: c}}}}
"""
    code, ops, _ = run(load_text(tmp_path, text))
    assert code == 0
    seen = ops["merge"].seen
    assert sorted(port for _, port, _ in seen) == sorted(["a"] * 900 + ["b"] * 700 + ["c"] * 100)
    assert [(time_ns, port) for time_ns, port, _ in seen] == sorted((time_ns, port) for time_ns, port, _ in seen)
    assert [port for time_ns, port, _ in seen if time_ns == 0] == ["a", "b", "c"]


def test_an_arrival_merge_on_a_shared_thread_takes_every_sample_of_its_inputs_and_ends_with_them(tmp_path, namespace):
    text = f"""
name: arrival
namespace: {namespace}
operators:
  - {{name: left, type: generator, params: {{count: 500, rate_hz: 100}}, outputs: {{out: left}}}}
  - {{name: right, type: generator, params: {{count: 300, rate_hz: 70}}, outputs: {{out: right}}}}
  - {{name: a, type: map, thread: m, inputs: {{in: left}}, outputs: {{out: a}}}}
  - {{name: b, type: map, thread: m, inputs: {{in: right}}, outputs: {{out: b}}}}
  - {{name: merge, type: test_collect, thread: m, order: arrival, params: {{ports: 2}}, inputs: {{a: a, b: b}}}}
"""
    runtime = Runtime(load_text(tmp_path, text), log=lambda line: None)
    assert run_within(runtime, 60, "the arrival merge did not end with its inputs") == 0
    ops = {runner.name: runner.operator for runner in runtime.runners}
    assert ops["merge"].ended
    for port, count in (("a", 500), ("b", 300)):
        times = [time_ns for seen_port, time_ns, _ in ops["merge"].seen if seen_port == port]
        assert len(times) == count and times == sorted(times)


def test_a_burst_larger_than_the_queue_queues_on_the_thread_without_recursing_or_growing(tmp_path, namespace):
    """Each of 40 samples becomes 100 on a shared thread, into an input whose queue holds 32: all 4000 arrive in order,
    each handler call from the thread's loop at one depth, and the consumer's mailbox never holds more than one
    call's burst (it is drained before the producer takes its next sample)."""
    text = f"""
name: burst
namespace: {namespace}
operators:
  - {{name: source, type: generator, params: {{message: Scalar, count: 40, rate_hz: 100, waveform: ramp}},
     outputs: {{out: raw}}}}
  - {{name: burst, type: test_burst, thread: b, params: {{factor: 100}}, inputs: {{in: raw}},
     outputs: {{fine: fine, idle: idle}}}}
  - {{name: sink, type: test_depth, thread: b, queue: {{size: 32}}, inputs: {{in: fine}}}}
"""
    runtime = Runtime(load_text(tmp_path, text), log=lambda line: None)
    mailbox = runner(runtime, "sink").inputs.inputs[0].channel
    output, held = runner(runtime, "burst").outputs.outputs["fine"], []

    def put(header: bytes, payload: bytes) -> None:
        mailbox.put(header, payload)
        held.append(len(mailbox.queued))

    output.observers = tuple(put if observer == mailbox.put else observer for observer in output.observers)
    assert run_within(runtime, 60, "the burst did not end") == 0
    sink = runner(runtime, "sink").operator
    assert len(sink.seen) == 40 * 100 and sink.seen == sorted(sink.seen, key=lambda seen: seen[0])
    assert len(sink.depths) == 1
    assert len(held) == 40 * 100 + 1 and max(held) == 100  # (and the end) one call's burst, however long the stream


def test_an_operator_that_raises_on_a_shared_thread_follows_its_own_on_error_and_the_others_go_on(tmp_path, namespace):
    text = f"""
name: errors
namespace: {namespace}
operators:
  - {{name: source, type: generator, params: {{message: Scalar, count: 50, rate_hz: 100}}, outputs: {{out: raw}}}}
  - {{name: skipping, type: test_boom, thread: t, on_error: skip, params: {{at: 3}}, inputs: {{in: raw}},
     outputs: {{out: skipped}}}}
  - {{name: restarting, type: test_boom, thread: t, on_error: restart, params: {{at: 30}}, inputs: {{in: raw}},
     outputs: {{out: restarted}}}}
  - {{name: after_skip, type: test_depth, thread: t, inputs: {{in: skipped}}}}
  - {{name: after_restart, type: test_depth, thread: t, inputs: {{in: restarted}}}}
"""
    code, ops, runtime = run(load_text(tmp_path, text))
    assert code == 0
    assert runner(runtime, "skipping").stats.errors == 1 and len(ops["after_skip"].seen) == 49
    assert ops["restarting"].counters["restarts"] == 1  # raised on its 31st sample; its new instance counts anew
    assert runner(runtime, "restarting").stats.errors == 1 and len(ops["after_restart"].seen) == 49
    assert runner(runtime, "after_skip").stats.errors == 0 and runner(runtime, "after_restart").stats.errors == 0


def test_a_handler_that_blocks_a_shared_thread_is_named_with_the_operators_it_holds_up(
    tmp_path, namespace, monkeypatch
):
    monkeypatch.setattr(shared_thread, "HOLD_NOTICE_S", 0.3)
    text = f"""
name: blocking
namespace: {namespace}
operators:
  - {{name: source, type: generator, params: {{message: Scalar, count: 3, rate_hz: 100}}, outputs: {{out: raw}}}}
  - {{name: trainer, type: test_sleepy, thread: t, params: {{seconds: 0.8}}, inputs: {{in: raw}}}}
  - {{name: control, type: test_depth, thread: t, inputs: {{in: raw}}}}
"""
    lines: list[str] = []
    runtime = Runtime(load_text(tmp_path, text), log=lines.append)
    assert run_within(runtime, 60, "the blocking run did not end") == 0
    said = [line for line in lines if "its handler has held thread 't'" in line]
    assert said and said[0].startswith("operator 'trainer': its handler has held thread 't' for ")
    assert "holding up 'control', which run on it too" in said[0] and "leave its thread out" in said[0]
    assert len(runner(runtime, "control").operator.seen) == 3


def test_many_short_handler_calls_in_a_row_on_a_shared_thread_are_no_hold(tmp_path, namespace, monkeypatch):
    """An operator with nothing downstream of it that can go on takes its samples one after another without handing
    the thread back: 300 calls of 3 ms in a row, longer than the watchdog's notice, are steps, not one held call."""
    monkeypatch.setattr(shared_thread, "HOLD_NOTICE_S", 0.3)
    text = f"""
name: steps
namespace: {namespace}
operators:
  - {{name: source, type: generator, params: {{message: Scalar, count: 300, rate_hz: 100}}, outputs: {{out: raw}}}}
  - {{name: trainer, type: test_sleepy, thread: t, queue: {{size: 1000}}, params: {{seconds: 0.003}},
     inputs: {{in: raw}}}}
  - {{name: control, type: test_depth, thread: t, queue: {{size: 1000}}, inputs: {{in: raw}}}}
"""
    lines: list[str] = []
    runtime = Runtime(load_text(tmp_path, text), log=lines.append)
    steps = []
    original = runtime.runners[1].shared.goes_on
    runtime.runners[1].shared.goes_on = lambda member: steps.append(original(member)) or steps[-1]
    assert run_within(runtime, 60, "the run did not end") == 0
    assert steps.count(True) > 100  # it went on from one sample to the next on the thread, many times over
    assert not [line for line in lines if "has held thread" in line], lines
    assert runner(runtime, "trainer").operator.handled == 300 and len(runner(runtime, "control").operator.seen) == 300


def test_a_loop_on_one_thread_with_nothing_on_its_way_fails_saying_so(tmp_path, namespace):
    """Controller and plant parked on each other on one thread (the plant emits no first state): the watchdog sees
    the ring as it does across two threads."""
    lines: list[str] = []
    text = on_one_thread(loop_text(namespace, 5, plant="emit_first: false"), "controller", "plant")
    runtime = Runtime(load_text(tmp_path, text), log=lines.append)
    assert run_within(runtime, 30, "a loop on one thread with nothing on its way hung") == 1
    said = "\n".join(lines)
    assert "'controller' waits for feedback input 'state'" in said and "initial_state: true" in said


# --- validation --------------------------------------------------------------------------------------------------

VALID = """name: threads
namespace: {namespace}
operators:
  - name: source
    type: generator
    params: {{message: Scalar, count: 5}}
    outputs: {{out: raw}}
  - name: first
    type: test_boom
    thread: work
    inputs: {{in: raw}}
    outputs: {{out: once}}
  - name: second
    type: test_boom
    thread: work
    inputs: {{in: once}}
    outputs: {{out: twice}}
"""


@pytest.mark.parametrize(
    "edit, line, says",
    [
        (
            ("    thread: work\n    inputs: {in: once}", "    thread: wrk\n    inputs: {in: once}"),
            [10, 15],
            "operator 'second': no other operator names thread 'wrk'; did you mean 'work'?",
        ),
        (
            (
                "    type: test_boom\n    thread: work\n    inputs: {in: raw}",
                "    type: test_boom\n    inputs: {in: raw}",
            ),
            14,
            "operator 'second': no other operator names thread 'work'; a thread is shared by naming it on two operators",
        ),
        (
            ("    params: {message: Scalar, count: 5}", "    thread: work\n    params: {message: Scalar, count: 5}"),
            6,
            "operator 'source' is a source: its run() keeps its thread to itself; leave thread out",
        ),
        (
            ("    thread: work\n    inputs: {in: once}", "    thread: work\n    group: other\n    inputs: {in: once}"),
            15,
            "operator 'second' is in group 'other', operator 'first' on thread 'work' in group 'main': a thread runs in one "
            "process; give them one group, or this one another thread",
        ),
        (
            ("    thread: work\n    inputs: {in: raw}", "    thread: work\n    cpu: 0\n    inputs: {in: raw}"),
            None,
            None,
        ),
    ],
)
def test_threads_that_cannot_be_shared_are_refused_at_their_line_with_the_fix(tmp_path, namespace, edit, line, says):
    text = VALID.format(namespace=namespace).replace(*edit)
    assert text != VALID.format(namespace=namespace)
    if says is None:  # one cpu on a thread: the thread takes it
        assert load_text(tmp_path, text)
        return
    with pytest.raises(PipelineError) as refused:
        load_text(tmp_path, text)
    assert [problem.line for problem in refused.value.problems] == (line if isinstance(line, list) else [line])
    assert says in str(refused.value)


def test_operators_of_one_thread_with_two_cpus_are_refused_at_the_second(tmp_path, namespace):
    text = VALID.format(namespace=namespace).replace(
        "    thread: work\n    inputs: {in: raw}", "    thread: work\n    cpu: 0\n    inputs: {in: raw}"
    )
    text = text.replace(
        "    thread: work\n    inputs: {in: once}", "    thread: work\n    cpu: 1\n    inputs: {in: once}"
    )
    if len(os.sched_getaffinity(0)) < 2:
        unavailable("needs two CPUs to give the second a valid cpu")
    with pytest.raises(PipelineError) as refused:
        load_text(tmp_path, text)
    assert [problem.line for problem in refused.value.problems] == [17]
    assert (
        "operator 'second': cpu 1, but operator 'first' on thread 'work' has cpu 0: a thread runs on one CPU; "
        "give them one cpu, or set it on one of them (the thread takes it)"
    ) in str(refused.value)
