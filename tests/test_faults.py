"""Faults named where they happen: an emit that meets the session a stopping run has closed, a handler stuck for
seconds, an operator that emits what its output's type refuses."""

from __future__ import annotations

import re
import threading

import pytest

from conftest import load_text, meeting_at, run_groups, run_within, wait_for
from flowcore import Operator, registry
from flowcore.runtime import Runtime, outputs, watchdog


class EmitsAtEnd(Operator):
    """Passes its samples through and emits one more, of value -1, at its end."""

    inputs = {"in": "Scalar"}
    outputs = {"out": "Scalar"}

    def on_sample(self, port, sample) -> None:
        self.emit("out", sample.data, sample.time_ns)

    def on_end(self) -> None:
        self.emit("out", {"value": -1.0})


registry.register("test_emits_at_end", EmitsAtEnd)


def test_an_emit_that_meets_the_session_of_a_stopping_run_ends_it_without_a_word(tmp_path, namespace, capfd):
    """The run stops just before the last emit goes to Zenoh (as Ctrl-C may, at any moment): it meets the closed
    session, which is no fault of the operator's, and nothing is printed of it."""
    lines: list[str] = []
    runtime = Runtime(
        load_text(
            tmp_path,
            f"""
name: closing
namespace: {namespace}
operators:
  - {{name: gen, type: generator, params: {{message: Scalar, count: 3}}, outputs: {{out: x}}}}
  - {{name: last, type: test_emits_at_end, inputs: {{in: x}}, outputs: {{out: y}}}}
""",
        ),
        log=lines.append,
    )
    output = runtime.runners[1].outputs.outputs["out"]
    output.observers += (lambda header, payload: payload == b'{"value":-1.0}' and runtime.stop(),)
    assert run_within(runtime, 20, "the stopped run did not end") == 0
    assert runtime.stop_event.is_set() and runtime.runners[1].stats.emitted == 3  # the last emit went nowhere
    err = capfd.readouterr().err
    assert not lines and "Traceback" not in err and "ZError" not in err, (lines, err)


class EmitsText(Operator):
    """Emits its sample's value as text on a Scalar output from its ``at``-th sample on: a bug of its own."""

    inputs = {"in": "Scalar"}
    outputs = {"out": "Scalar"}

    class Params(Operator.Params):
        at: int = 2

    def setup(self) -> None:
        self.seen = 0

    def on_sample(self, port, sample) -> None:
        self.seen += 1
        value = sample.data["value"]
        self.emit("out", {"value": str(value) if self.seen >= self.params.at else value})


registry.register("test_emits_text", EmitsText)


def invalid_emits(tmp_path, namespace: str, on_error: str) -> tuple[int, Runtime, list[str]]:
    lines: list[str] = []
    runtime = Runtime(
        load_text(
            tmp_path,
            f"""
name: wrong
namespace: {namespace}
operators:
  - {{name: gen, type: generator, params: {{message: Scalar, count: 5}}, outputs: {{out: x}}}}
  - {{name: bad, type: test_emits_text, on_error: {on_error}, inputs: {{in: x}}, outputs: {{out: y}}}}
  - {{name: sink, type: test_collect, inputs: {{a: y}}}}
""",
        ),
        log=lines.append,
    )
    return run_within(runtime, 20, "the run did not end"), runtime, lines


def test_an_operator_that_emits_an_invalid_payload_is_blamed_and_fails_the_run(tmp_path, namespace):
    code, runtime, lines = invalid_emits(tmp_path, namespace, "stop")
    bad, sink = runtime.runners[1], runtime.runners[2]
    assert code == 1 and bad.stats.errors == 1 and sink.stats.invalid == 0, lines
    assert len(sink.operator.seen) <= 1 and all(type(data["value"]) is float for _, _, data in sink.operator.seen)
    said = "\n".join(lines)
    assert (
        f"operator 'bad': raised InvalidEmit(\"output 'out' key '{namespace}/y': not a valid Scalar: value: " in said
    ), said


def test_an_invalid_payload_under_on_error_skip_is_counted_and_not_sent(tmp_path, namespace):
    code, runtime, lines = invalid_emits(tmp_path, namespace, "skip")
    bad, sink = runtime.runners[1], runtime.runners[2]
    assert code == 0, lines
    assert (bad.stats.errors, bad.stats.emitted, len(sink.operator.seen), sink.stats.invalid) == (4, 1, 1, 0), lines
    assert any(
        "output 'out'" in line and "not a valid Scalar" in line and "skipped (on_error: skip)" in line for line in lines
    ), lines


class Stuck(Operator):
    """Blocks in its first handler call until the run stops."""

    inputs = {"in": "Scalar"}

    def on_sample(self, port, sample) -> None:
        self.wait(120)


registry.register("test_stuck", Stuck)


def test_a_handler_stuck_in_one_call_is_named_by_the_watchdog(tmp_path, namespace):
    lines: list[str] = []
    runtime = Runtime(
        load_text(
            tmp_path,
            f"""
name: stuck
namespace: {namespace}
operators:
  - {{name: gen, type: generator, params: {{message: Scalar, count: 3}}, outputs: {{out: x}}}}
  - {{name: n, type: test_stuck, inputs: {{in: x}}}}
""",
        ),
        log=lines.append,
    )
    thread = threading.Thread(target=runtime.run)
    thread.start()
    try:
        assert wait_for(
            lambda: any(line.startswith("operator 'n': in on_sample (the sample at event time ") for line in lines),
            watchdog.STUCK_NOTICE_S + 10,
        ), lines
    finally:
        runtime.stop()
        thread.join(10)
    said = [line for line in lines if line.startswith("operator 'n': in on_sample")]
    assert len(said) == 1, said  # once a call
    assert watchdog.STUCK_NOTICE_S <= int(re.search(r" for (\d+) s; ", said[0]).group(1)) < watchdog.STUCK_NOTICE_S + 3


@pytest.mark.parametrize("groups", [False, True], ids=["one process", "two groups"])
def test_an_invalid_payload_its_emit_did_not_check_is_blamed_on_its_sender_by_the_consumer(
    tmp_path, namespace, monkeypatch, groups, router
):
    """Emits are checked only now and then past an output's first samples: what an unchecked one sent wrong, its
    consumer counts invalid, names the operator that sent it, and applies that operator's on_error: stop, exit 1.
    In one process the run stops there (a stream of 1000 s at 100 Hz ends within seconds); across groups the
    consumer's group says the fault and exits 1 (its source is short: group a does not stop with b)."""
    monkeypatch.setattr(outputs, "CHECK_FIRST", 1)
    monkeypatch.setattr(outputs, "CHECK_EVERY", 1 << 40)  # no emit is checked after the first
    lines: list[str] = []
    source = "count: 5" if groups else "count: 100000, rate_hz: 100, realtime: true"  # group a does not stop with b
    pipe = load_text(
        tmp_path,
        f"""
name: unchecked
namespace: {namespace}
{meeting_at(router) if groups else ""}
operators:
  - {{name: gen, type: generator, group: a, params: {{message: Scalar, {source}}}, outputs: {{out: x}}}}
  - {{name: bad, type: test_emits_text, group: a, inputs: {{in: x}}, outputs: {{out: y}}}}
  - {{name: sink, type: test_collect, group: {"b" if groups else "a"}, inputs: {{a: y}}}}
""",
    )
    if groups:
        runtimes = [Runtime(pipe, ["a"], log=lines.append), Runtime(pipe, ["b"], log=lines.append)]
        codes = run_groups(*runtimes, seconds=30, hung="the groups did not end")
    else:
        runtimes = [Runtime(pipe, log=lines.append)]
        codes = [run_within(runtimes[0], 20, "the run did not stop at the invalid sample")]
    sink = next(runner for runtime in runtimes for runner in runtime.runners if runner.name == "sink")
    assert sink.stats.invalid >= 1 and len(sink.operator.seen) == 1, lines
    assert codes[-1] == 1, (codes, lines)
    assert any(
        f"input 'a' key '{namespace}/y'" in line
        and "not a valid Scalar" in line
        and "sent by operator 'bad' (output 'out'), which emitted what its type refuses" in line
        for line in lines
    ), lines
    assert (
        f"operator 'sink': input 'a' key '{namespace}/y' got what its type refuses from operator 'bad' (output "
        f"'out'), whose on_error: stop stops the run" in lines
    ), lines


@pytest.mark.parametrize("on_error, code", [("skip", 0), ("restart", 1)])
def test_an_unchecked_invalid_payload_of_a_sender_that_does_not_stop_is_counted_and_the_run_goes_on(
    tmp_path, namespace, monkeypatch, on_error, code
):
    """The sender's on_error where its consumer finds what its emit did not check: counted there, and the run goes
    on to its end; skip exits 0, restart 1 (the consumer cannot make the sender anew)."""
    monkeypatch.setattr(outputs, "CHECK_FIRST", 1)
    monkeypatch.setattr(outputs, "CHECK_EVERY", 1000)
    exit_code, runtime, lines = invalid_emits(tmp_path, namespace, on_error)
    bad, sink = runtime.runners[1], runtime.runners[2]
    assert exit_code == code and (bad.stats.errors, sink.stats.invalid, len(sink.operator.seen)) == (0, 4, 1), lines
    assert not any("stops the run" in line for line in lines), lines
