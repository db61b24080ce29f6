"""Runs never mixed: a second run of a pipeline's groups is refused before it starts, a run under another namespace
stays apart, and an input that receives a key's samples from a second producer says so and leaves them out."""

from __future__ import annotations

import os
import re
import subprocess
import textwrap
import threading
from contextlib import contextmanager
from pathlib import Path

import orjson
import pytest
from test_groups import FLOW, ROOT, Spawned, recorded, three_groups

import flowcore
from conftest import client_of, load_text, meeting_at, run_groups, wait_for
from flowcore import bus
from flowcore.recording import RecordingWriter
from flowcore.runtime import Runtime
from flowcore.runtime.runs import RunConflict
from flowcore.wire import DATA, HEADER


def summary_rows(err: str) -> dict[str, list[str]]:
    """The summary table's rows, operator -> its cells."""
    return {
        cells[0]: cells for line in err.splitlines() if (cells := line.split())[:1] in (["gen"], ["learner"], ["sink"])
    }


def exact(err: str, count: int) -> None:
    """The three groups' summary says every sample went through once: none dropped, none invalid."""
    rows = summary_rows(err)
    assert rows["gen"][3] == str(count), err
    assert rows["learner"][2:7] == [str(count), str(count), "0", "0", "0"], err
    assert rows["sink"][2:5] == [str(count), "0", "0"], err


def live(tmp_path: Path, namespace: str, recording: Path, count: int = 200) -> Path:
    return three_groups(tmp_path, namespace, recording, count=count, source=", rate_hz: 100, realtime: true")


def generating(
    tmp_path: Path, namespace: str, router: str, name: str, other: str, record: Path | None = None, extra: str = ""
):
    """A pipeline meeting at ``router``: group sensors' generator of 100 Scalars at 50 Hz on x, and ``other``, an
    operator (a YAML flow mapping) of group main; recording x to ``record``, if given; ``extra``, a line more."""
    return load_text(
        tmp_path,
        textwrap.dedent(f"""\
        name: {name}
        namespace: {namespace}
        {f"record: {{path: {record}, keys: [x]}}" if record else ""}
        {extra}
        {meeting_at(router)}
        operators:
          - {{name: gen, type: generator, group: sensors, params: {{message: Scalar, count: 100, rate_hz: 50, realtime: true}}, outputs: {{out: x}}}}
          - {other}
        """),
    )


def with_intruder(router: str, namespace: str, producer: Runtime, other: Runtime, ready) -> tuple[list[int], str]:
    """Run the two groups while a program of its own, once ``ready()``, puts 5 flowcore samples (value 99,
    numbered 0 to 4) on the key x that the producer's generator publishes: their exit codes, and the program's
    Zenoh session id."""
    client = client_of(router)
    intruder = client.declare_publisher(f"{namespace}/x", encoding=bus.encoding("Scalar"))

    def intrude() -> None:
        assert wait_for(lambda: ready() and intruder.matching_status.matching, 10)
        for seq in range(5):
            intruder.put(b'{"value": 99.0}', attachment=HEADER.pack(DATA, seq, 1000 + seq, seq))

    thread = threading.Thread(target=intrude)
    thread.start()
    codes = run_groups(producer, other, seconds=30, hung="the run with a second producer did not end")
    thread.join(10)
    zid = str(client.zid())
    client.close()
    return codes, zid


def test_a_second_spawn_groups_run_of_a_pipeline_is_refused_and_the_first_keeps_its_own_streams(tmp_path, namespace):
    first_recording, second_recording = tmp_path / "first.mcap", tmp_path / "second.mcap"
    path = live(tmp_path, namespace, first_recording)
    first = Spawned(path)
    first.wait_line(first.err, "^group sensors: started")  # its supervisor has claimed the run's groups
    second = subprocess.run(
        [*FLOW, "run", str(path), "--spawn-groups", "--record", str(second_recording)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert second.returncode == 2, second.stderr
    advice = f"`flow run {path} --spawn-groups --namespace {namespace}2 --record {namespace}2.mcap`"
    assert "is running already" in second.stderr and advice in second.stderr, second.stderr
    assert "group: started" not in second.stderr and not second_recording.exists()
    err = first.finish()
    assert first.process.returncode == 0, err
    exact(err, 200)
    messages = recorded(first_recording)
    assert len(messages) == 200 and {key for key, _, _ in messages} == {f"{namespace}/y"}
    assert [orjson.loads(payload)["value"] for _, _, payload in messages] == sorted(
        orjson.loads(payload)["value"] for _, _, payload in messages
    )  # one ramp, not two interleaved


def test_a_second_run_under_another_namespace_runs_beside_the_first_and_neither_sees_the_other(tmp_path, namespace):
    first_recording, second_recording = tmp_path / "first.mcap", tmp_path / "second.mcap"
    path = live(tmp_path, namespace, first_recording)
    first = Spawned(path)
    first.wait_line(first.err, "^group sensors: started")
    second = Spawned(path, "--namespace", f"{namespace}b", "--record", str(second_recording))
    first_err, second_err = first.finish(), second.finish()
    assert first.process.returncode == 0 and second.process.returncode == 0, (first_err, second_err)
    exact(first_err, 200)
    exact(second_err, 200)
    ours, theirs = recorded(first_recording), recorded(second_recording)  # its --record: every key of its run
    assert {key for key, _, _ in ours} == {f"{namespace}/y"}
    assert {key for key, _, _ in theirs} == {f"{namespace}b/x", f"{namespace}b/y"}
    assert [payload for _, _, payload in ours] == [payload for key, _, payload in theirs if key == f"{namespace}b/y"]


def test_a_group_started_twice_is_refused_naming_the_run_that_has_it(tmp_path, namespace, router):
    pipe = load_text(
        tmp_path,
        f"""
name: twice
namespace: {namespace}
{meeting_at(router)}
operators:
  - {{name: gen, type: generator, group: sensors, params: {{message: Scalar, count: 5}}, outputs: {{out: x}}}}
  - {{name: sink, type: test_collect, group: main, inputs: {{a: x}}}}
""",
    )
    runtime = Runtime(pipe, ["sensors"], log=lambda line: None)
    try:
        consumer = Runtime(pipe, ["main"], log=lambda line: None)  # another group of the pipeline: it may join
        consumer.stop()
        said: list[str] = []
        try:  # refused at once, or (a session slow to meet the others) before its sources go
            second = Runtime(pipe, ["sensors"], log=said.append)
        except RunConflict as refused:
            said.append(str(refused))
        else:
            assert second.run() == 2 and second.runners[0].stats.emitted == 0
        assert re.fullmatch(
            r"pipeline 'twice' .* is running already: run \S+, started \d+ s ago, group sensors "
            r"\(process \d+ on \S+\)\..*--namespace \S+",
            said[-1],
        ), said
    finally:
        runtime.stop()


def test_an_input_given_a_keys_samples_by_a_second_producer_leaves_them_out_says_so_and_fails_the_run(
    tmp_path, namespace, router
):
    """A program of its own puts flowcore samples on the key the pipeline's generator publishes: the consumer takes
    the generator's 100, counts the 5 others apart (not as drops), names both producers, and its run exits 1."""
    pipe = generating(
        tmp_path, namespace, router, "shared", "{name: sink, type: test_collect, group: main, inputs: {a: x}}"
    )
    lines: list[str] = []
    producer, consumer = Runtime(pipe, ["sensors"], log=lambda line: None), Runtime(pipe, ["main"], log=lines.append)
    sink = consumer.runners[0]
    codes, intruder_zid = with_intruder(
        router, namespace, producer, consumer, lambda: len(getattr(sink.operator, "seen", [])) >= 1
    )
    assert codes == [0, 1], lines
    seen = [data["value"] for _, _, data in sink.operator.seen]
    assert len(seen) == 100 and 99.0 not in seen
    assert (sink.stats.received, sink.stats.dropped, sink.stats.foreign) == (100, 0, 5)
    said = "\n".join(lines)
    assert f"input 'a' key '{namespace}/x' receives samples from two producers: run " in said, said
    assert f"and Zenoh session {intruder_zid} (no run of this pipeline)" in said, said
    assert any("left out 5 samples of Zenoh session" in line for line in consumer.summary_lines()), (
        consumer.summary_lines()
    )


def test_a_second_producer_whose_numbers_follow_on_from_the_firsts_is_left_out_not_taken_for_it(
    tmp_path, namespace, router
):
    """The producer was looked at for a stream's first sample and for one out of sequence only: a program that puts
    a sample numbered as the generator's next, each time the generator's comes, had it taken as the generator's (28
    of a recording's 68 samples were another program's, "0 lost", nothing said). Every sample's stamp is looked at:
    the consumer takes the generator's 100 and none of the program's, left out, counted and said."""
    path = tmp_path / "recorded.mcap"
    pipe = generating(
        tmp_path, namespace, router, "followon", "{name: sink, type: test_collect, group: main, inputs: {a: x}}", path
    )
    lines: list[str] = []
    producer, consumer = Runtime(pipe, ["sensors"], log=lambda line: None), Runtime(pipe, ["main"], log=lines.append)
    sink = consumer.runners[0]
    intruder = client_of(router)
    intruder_zid = str(intruder.zid())

    def follow_on(zsample) -> None:  # on a Zenoh thread of the intruder's
        kind, time_ns, seq, watermark = HEADER.unpack(zsample.attachment.to_bytes())
        if kind == DATA and str(zsample.timestamp.get_id()) != intruder_zid:
            intruder.put(
                f"{namespace}/x",
                b'{"value": 99.0}',
                encoding=bus.encoding("Scalar"),
                attachment=HEADER.pack(DATA, time_ns, seq + 1, watermark),
            )

    subscriber = intruder.declare_subscriber(f"{namespace}/x", follow_on)
    codes = run_groups(producer, consumer, seconds=30, hung="the run with a second producer did not end")
    subscriber.undeclare()
    intruder.close()
    assert codes == [0, 1], lines
    seen = [data["value"] for _, _, data in sink.operator.seen]
    assert len(seen) == 100 and 99.0 not in seen
    assert sink.stats.received == 100 and sink.stats.dropped == 0 and sink.stats.foreign >= 1
    assert b'{"value": 99.0}' not in {payload for _, _, payload in recorded(path)} and len(recorded(path)) == 100
    said = "\n".join(lines)
    assert f"and Zenoh session {intruder_zid} (no run of this pipeline)" in said, said


def test_a_recorder_given_a_keys_samples_by_a_second_producer_leaves_them_out_says_so_and_fails_the_run(
    tmp_path, namespace, router
):
    """The group that records x takes it from another group's process, and no operator of its own takes it (only
    the recorder could see the second producer): the recording holds the generator's 100 samples and none of the
    program's 5, nor a loss their sequence numbers would have made up; the report names the other producer, and
    the run exits 1."""
    path = tmp_path / "recorded.mcap"
    tick = "{name: tick, type: generator, group: main, params: {message: Scalar, count: 1}, outputs: {out: z}}"
    pipe = generating(tmp_path, namespace, router, "shared", tick, record=path)
    lines: list[str] = []
    producer, recording_group = (
        Runtime(pipe, ["sensors"], log=lambda line: None),
        Runtime(pipe, ["main"], log=lines.append),
    )
    [recorder] = recording_group.taps
    codes, intruder_zid = with_intruder(
        router, namespace, producer, recording_group, lambda: f"{namespace}/x" in recorder.streams.streams
    )
    assert codes == [0, 1], lines
    messages = recorded(path)
    assert len(messages) == 100 and b'{"value": 99.0}' not in {payload for _, _, payload in messages}
    said = "\n".join(lines)
    assert f"key '{namespace}/x' has samples from two producers: run " in said, said
    report = "\n".join(recording_group.summary_lines())
    assert f"recorder: 100 samples on 1 key to {path}, 0 lost" in report, report
    assert f"left out 5 samples on '{namespace}/x' of Zenoh session {intruder_zid} (no run of this pipeline)" in report


@contextmanager
def first_run(tmp_path: Path, namespace: str, router: str):
    """Within the block, a run of pipeline ``advised`` meeting at ``router`` (its generator's 100 samples on x at
    50 Hz) records x to first.mcap; it is stopped after. Yields its pipeline and that recording's path."""
    first_recording = tmp_path / "first.mcap"
    sink = "{name: sink, type: print, group: main, params: {every: 1000}, inputs: {in: x}}"
    pipe = generating(tmp_path, namespace, router, "advised", sink, record=first_recording)
    first = Runtime(pipe, log=lambda line: None)
    running = threading.Thread(target=first.run)
    running.start()
    try:
        yield pipe, first_recording
    finally:
        first.stop()
        running.join(30)


def test_the_command_a_refusal_advises_runs_beside_the_first_run_and_records_apart(tmp_path, namespace, router):
    """The refusal's advice, run as it is written, from where the refused run was started: the second run goes
    beside the first, under the other namespace, its recording another file than the pipeline's `record:` one,
    which the first still writes."""
    with first_run(tmp_path, namespace, router) as (pipe, first_recording):
        try:
            Runtime(pipe, log=lambda line: None).stop()
        except RunConflict as error:
            refusal = str(error)
        else:
            pytest.fail("a second run beside the first was not refused")
        advice = re.search(r"`(flow run [^`]+)`", refusal.split("nothing was started")[1])
        assert advice, refusal
        second = subprocess.run(
            [*FLOW, *advice[1].split()[1:]], cwd=tmp_path, capture_output=True, text=True, timeout=60
        )
    assert second.returncode == 0, (advice[1], second.stderr)
    assert {key for key, _, _ in recorded(tmp_path / f"{namespace}2.mcap")} == {f"{namespace}2/x"}
    assert {key for key, _, _ in recorded(first_recording)} == {f"{namespace}/x"}  # the first's, apart


def test_a_refused_flowcore_run_is_advised_in_its_own_words_and_the_advice_runs(
    tmp_path, namespace, router, monkeypatch
):
    """A ``flowcore.run`` caller refused beside a running run is told the call to make, not ``flow run`` flags,
    and the call, made as written, runs beside the first with a recording of its own."""
    with first_run(tmp_path, namespace, router) as (pipe, _):
        with pytest.raises(RunConflict) as refused:
            flowcore.run(pipe.path, views=False)
        advice = f"`flowcore.run({str(pipe.path)!r}, namespace='{namespace}2', record='{namespace}2.mcap')`"
        assert advice in str(refused.value) and "isolated=True" in str(refused.value), refused.value
        assert "flow run" not in str(refused.value), refused.value
        monkeypatch.chdir(tmp_path)  # where the advice's relative recording goes, as from the caller's own folder
        second = flowcore.run(pipe.path, namespace=f"{namespace}2", record=f"{namespace}2.mcap")
    assert second.exit_code == 0
    assert {key for key, _, _ in recorded(tmp_path / f"{namespace}2.mcap")} == {f"{namespace}2/x"}


def test_a_run_that_would_publish_a_key_another_pipeline_publishes_is_refused_naming_it(tmp_path, namespace, router):
    """A copy of a running pipeline under another name, and a replay of its recording: each would publish the
    running one's key x, and is refused before it starts, naming the operator and run that publish it. A replay of
    the key it takes from outside (its external y) is what a replay is for, and goes."""
    sinks = "{name: sink, type: print, group: main, inputs: {in: x}}"
    sinks += "\n          - {name: outside, type: print, group: main, inputs: {in: y}}"  # as the template's lines
    live = generating(tmp_path, namespace, router, "live", sinks, extra="external: {y: Scalar}")
    copy = generating(tmp_path, namespace, router, "copy", "{name: other, type: print, inputs: {in: x}}")
    played = tmp_path / "played.mcap"
    with RecordingWriter(played) as recording:
        for key in ("x", "y"):
            recording.write(f"{namespace}/{key}", "Scalar", b'{"value": 1.0}', 1)

    def replay(key: str):
        params = f"{{path: {played}, keys: [{namespace}/{key}]}}"
        text = f"name: replay\n{meeting_at(router)}\noperators:\n  - {{name: replay, type: replay, params: {params}}}\n"
        return load_text(tmp_path, text, "replay.yaml")

    running = Runtime(live, log=lambda line: None)
    try:
        for second in (copy, replay("x")):
            with pytest.raises(RunConflict) as refused:
                Runtime(second, log=lambda line: None).stop()
            assert re.match(
                rf"key {namespace}/x is published already by operator 'gen' of pipeline 'live' \(run \S+, group "
                rf"main,sensors \(process {os.getpid()} on \S+\)\)\. A second run on the same keys would mix",
                str(refused.value),
            ), refused.value
        Runtime(replay("y"), log=lambda line: None).stop()
    finally:
        running.stop()


def cut_off(tmp_path: Path, namespace: str, endpoint: str, name: str, record: str = "", every: int = 1000):
    """Pipeline ``cutoff`` in file ``name``, meeting only at ``endpoint``: group sensors' generator of 400 Scalars
    at 100 Hz on x, printed by group main's sink (every ``every``-th); ``record``: its record: line, if any."""
    return load_text(
        tmp_path,
        textwrap.dedent(f"""\
        name: cutoff
        namespace: {namespace}
        {record}
        {meeting_at(endpoint)}
        operators:
          - {{name: gen, type: generator, group: sensors, params: {{message: Scalar, count: 400, rate_hz: 100, realtime: true}}, outputs: {{out: x}}}}
          - {{name: sink, type: print, group: main, params: {{every: {every}}}, inputs: {{in: x}}}}
        """),
        name,
    )


def test_a_run_that_meets_an_earlier_run_of_its_pipeline_as_it_runs_stops_naming_it(tmp_path, namespace, router):
    """Two runs of one pipeline cut off from each other (each meets the others only at a router of its own, as two
    sessions that each took the rendezvous do) both go; once a third router links the two, the later run stops at
    once, as a refusal would: exit 2, naming the earlier run, its recording kept; the earlier goes on to its end."""
    other_router, [other] = bus.open_router([bus.LOOPBACK])
    recording = tmp_path / "later.mcap"
    said: list[str] = []
    earlier = Runtime(cut_off(tmp_path, namespace, router, "earlier.yaml"), log=lambda line: None)
    record = f"record: {{path: {recording}, keys: [x]}}"
    later = Runtime(cut_off(tmp_path, namespace, other, "later.yaml", record), log=said.append)
    codes: dict[str, int] = {}
    threads = [
        threading.Thread(target=lambda name=name, runtime=runtime: codes.__setitem__(name, runtime.run()))
        for name, runtime in (("earlier", earlier), ("later", later))
    ]
    threads[1].start()
    try:
        assert wait_for(lambda: later.runners[0].stats.emitted > 0, 20), "the later run did not start"
        threads[0].start()  # claimed first, it runs from now: the two run side by side, apart
        assert wait_for(lambda: earlier.runners[0].stats.emitted > 0, 20), "the earlier run did not start"
        bridge, _ = bus.open_router([bus.LOOPBACK], {"connect": {"endpoints": [router, other]}})
        try:
            threads[1].join(20)
            assert codes.get("later") == 2, (codes, said)
            threads[0].join(20)
        finally:
            bridge.close()
    finally:
        for runtime in (earlier, later):
            runtime.stop()
        for thread in threads:
            if thread.ident:
                thread.join(10)
        other_router.close()
    assert re.fullmatch(
        rf"{later.pipeline.path}: pipeline 'cutoff' .* is running already: run {earlier.announcement.run}, .*"
        r"this run, started later, "
        r"stopped\. .*`flow run \S+ --namespace \S+ --record \S+`.*",
        said[-1],
    ), said
    assert codes["earlier"] == 0 and earlier.runners[0].stats.emitted == 400, codes
    emitted = later.runners[0].stats.emitted
    assert 0 < emitted < 400
    assert 0 < len(recorded(recording)) <= emitted  # what it took before it stopped, kept


def test_a_spawn_groups_run_that_meets_an_earlier_run_as_it_runs_stops_every_group_once(tmp_path, namespace, router):
    """A `--spawn-groups` run cut off from an earlier run of its pipeline, once a third router links the two: its
    supervisor says so once and stops its groups (none is started anew, though on_failure: restart would), exit 2;
    the earlier run goes on to its end."""
    other_router, [other] = bus.open_router([bus.LOOPBACK])
    earlier = Runtime(cut_off(tmp_path, namespace, router, "earlier.yaml"), log=lambda line: None)  # claimed first
    restarting = "groups: {main: {on_failure: restart}, sensors: {on_failure: restart}}"
    later = Spawned(cut_off(tmp_path, namespace, other, "later.yaml", restarting, every=1).path)
    codes: list[int] = []
    running = threading.Thread(target=lambda: codes.append(earlier.run()))
    try:
        later.wait_line(later.out, f"^{namespace}/x @ ")  # its groups run: the sink prints what it takes
        running.start()
        assert wait_for(lambda: earlier.runners[0].stats.emitted > 0, 20), "the earlier run did not start"
        bridge, _ = bus.open_router([bus.LOOPBACK], {"connect": {"endpoints": [router, other]}})
        try:
            err = later.finish()
        finally:
            bridge.close()
        running.join(20)
    finally:
        earlier.stop()
        if running.ident:
            running.join(10)
        other_router.close()
    assert later.process.returncode == 2, err
    refusals = [line for line in err.splitlines() if "is running already" in line]
    assert len(refusals) == 1 and refusals[0].startswith(f"{tmp_path / 'later.yaml'}: pipeline 'cutoff' "), err
    assert f"run {earlier.announcement.run}," in refusals[0], err
    assert "this run, started later, stopped" in refusals[0] and "--spawn-groups --namespace" in refusals[0], err
    assert "started anew" not in err and "exited with code" not in err, err
    assert codes == [0] and earlier.runners[0].stats.emitted == 400, codes
