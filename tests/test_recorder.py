"""The recorder against real Zenoh sessions and real files: pipelines, `flow record`, signals, kill -9."""

from __future__ import annotations

import io
import json
import os
import re
import resource
import signal
import subprocess
import sys
import threading
import time
from array import array
from pathlib import Path

import pytest
import zenoh

import flowcore.recorder
from conftest import load_text, wait_for
from flowcore import bus, cli, messages
from flowcore.files import partial_of
from flowcore.pipeline import PipelineError
from flowcore.recorder import Recorder
from flowcore.recording import ReadReport, RecordingError, RecordingWriter, inspect, read, versions_metadata
from flowcore.runtime import Runtime
from flowcore.tap import FRAME, _Frames
from flowcore.tap import frames as tap_frames
from flowcore.wire import DATA, END, HEADER, WATERMARK

REPO = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(REPO)}


def generator_pipeline(namespace: str, record: str = "", count: int = 2000, realtime: str = "") -> str:
    return f"""
name: recorded
namespace: {namespace}
{record}
operators:
  - {{name: gen, type: generator, params: {{message: Scalar, count: {count}, rate_hz: 1000, waveform: ramp {realtime}}}, outputs: {{out: x}}}}
  - {{name: double, type: map, params: {{message: Scalar, gain: 2}}, inputs: {{in: x}}, outputs: {{out: y}}}}
"""


def scalar_publisher(session: zenoh.Session, key: str, type_name: str = "Scalar"):
    """A publisher whose encoding names ``type_name`` the way flowcore's do, registered or not."""
    return session.declare_publisher(
        key, encoding=zenoh.Encoding(f"application/json;{type_name}"), congestion_control=zenoh.CongestionControl.BLOCK
    )


def put(publisher, seq: int, kind: int = DATA, value: float | None = None) -> None:
    payload = b"" if kind != DATA else messages.encode({"value": seq if value is None else value})
    publisher.put(payload, attachment=HEADER.pack(kind, seq * 1000, seq, seq * 1000))


def flow(*args: str, **popen) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "flowcore.cli", *args], env=ENV, text=True, **popen)


def started(process: subprocess.Popen) -> None:
    """Wait for the line `flow record` (or a recording `flow run`) prints once it is subscribed."""
    line = process.stderr.readline()
    assert line.startswith("recording "), line


def flow_record(namespace: str, out: Path, *options: str):
    """A running `flow record` of the namespace, and a publisher on its key x that it has matched."""
    session = bus.open_session()
    process = flow("record", f"{namespace}/**", "-o", str(out), *options, stderr=subprocess.PIPE)
    started(process)
    publisher = scalar_publisher(session, f"{namespace}/x")
    assert wait_for(lambda: publisher.matching_status.matching)
    return session, process, publisher


# --- in a pipeline ----------------------------------------------------------------------------------


def test_record_section_records_every_key_as_published_and_the_run_ends_with_the_file(tmp_path, namespace):
    path = tmp_path / "out" / "run.mcap"  # its folder is created
    pipe = load_text(tmp_path, generator_pipeline(namespace, f"record: {{path: '{path}'}}"))
    runtime = Runtime(pipe, log=lambda line: None)
    assert runtime.run() == 0
    (recorder,) = runtime.taps
    assert recorder.done.is_set() and recorder.lost == 0
    info = inspect(path)
    assert info.complete and {c.key: c.count for c in info.channels} == {f"{namespace}/x": 2000, f"{namespace}/y": 2000}
    doubled = [m for m in read(path) if m.key == f"{namespace}/y"]
    assert [m.payload for m in doubled] == [messages.encode({"value": 2 * i / 1999}) for i in range(2000)]
    assert [m.time_ns for m in doubled] == [i * 1_000_000 for i in range(2000)]
    assert [m.sequence for m in doubled] == list(range(2000))
    assert info.attachments == ["pipeline.yaml"] and info.metadata["versions"] == versions_metadata()
    assert info.metadata["recorder"]["keys"] == f"{namespace}/**"
    with open(path, "rb") as file:
        from mcap.reader import make_reader

        assert [a.data for a in make_reader(file).iter_attachments()] == [pipe.source.encode()]
    assert "recorder: 4000 samples on 2 keys" in runtime.summary()


def test_flow_run_record_takes_every_pipeline_key(tmp_path, namespace):
    pipe = tmp_path / "p.yaml"
    pipe.write_text(generator_pipeline(namespace, count=300))
    out = tmp_path / "all.mcap"
    assert cli.main(["run", str(pipe), "--record", str(out), "--quiet"]) == 0
    counts = {c.key: c.count for c in inspect(out).channels}
    assert counts == {f"{namespace}/x": 300, f"{namespace}/y": 300}


def test_overlapping_key_expressions_record_each_sample_once(tmp_path, namespace):
    path = tmp_path / "once.mcap"
    pipe = load_text(tmp_path, generator_pipeline(namespace, f"record: {{path: '{path}', keys: [x, '*', '**']}}", 500))
    runtime = Runtime(pipe, log=lambda line: None)
    assert runtime.run() == 0
    assert {c.key: c.count for c in inspect(path).channels} == {f"{namespace}/x": 500, f"{namespace}/y": 500}


@pytest.mark.parametrize(
    "record, line, message",
    [
        (
            "record: {path: a.mcap, keys: [x, nothing/here]}",
            4,
            "record key 'nothing/here' matches none of the pipeline's keys",
        ),
        ("record: {path: a.mcap, keys: ['a//b']}", 4, "record key 'a//b': "),
        ("record: {path: a.mcap, keys: []}", 4, "'record.keys'"),
    ],
)
def test_record_section_problems_name_the_line(tmp_path, namespace, record, line, message):
    with pytest.raises(PipelineError) as caught:
        load_text(tmp_path, generator_pipeline(namespace, record))
    found = [str(p) for p in caught.value.problems]
    assert len(found) == 1 and f"p.yaml:{line}:" in found[0] and message in found[0], found


def test_recording_onto_a_replayed_file_is_refused(tmp_path, namespace, capsys):
    source = tmp_path / "source.mcap"
    with RecordingWriter(source) as recording:
        recording.write("x", "Scalar", b'{"value":1}', 0)
    text = f"""
name: loop
namespace: {namespace}
record: {{path: '{source}'}}
operators:
  - {{name: replay, type: replay, params: {{path: '{source}', rate: max}}}}
"""
    with pytest.raises(
        PipelineError,
        match=r"p.yaml:4: record: path .*source.mcap: is parameter 'path' of operator 'replay' \(.*source.mcap\); "
        r"this command never writes over its own input",
    ):
        load_text(tmp_path, text)
    (tmp_path / "ok.yaml").write_text(text.replace(f"record: {{path: '{source}'}}\n", ""))
    assert cli.main(["run", str(tmp_path / "ok.yaml"), "--record", str(source)]) == 2
    assert f"--record {source}: is parameter 'path' of operator 'replay'" in capsys.readouterr().err
    assert len(list(read(source))) == 1  # untouched


def test_unwritable_record_path_exits_2_naming_it(tmp_path, namespace, capsys):
    pipe = tmp_path / "p.yaml"
    pipe.write_text(generator_pipeline(namespace, count=10))
    assert cli.main(["run", str(pipe), "--record", str(tmp_path)]) == 2  # a directory
    assert f"{tmp_path}: is a folder; name the file to write in it" in capsys.readouterr().err


def test_only_the_main_group_process_records(tmp_path, namespace):
    text = generator_pipeline(namespace, f"record: {{path: '{tmp_path / 'g.mcap'}'}}").replace(
        "outputs: {out: y}}", "outputs: {out: y}, group: gpu}"
    )
    pipe = load_text(tmp_path, text)
    for groups, records in ((["gpu"], False), (["main"], True)):
        runtime = Runtime(pipe, groups, log=lambda line: None)
        assert len(runtime.taps) == records
        runtime.stop()
        for recorder in runtime.taps:
            recorder.close()
            assert recorder.path == tmp_path / "g.mcap"
    assert not (tmp_path / "g.mcap").exists()  # stopped before its sources went, it recorded nothing


# --- the Recorder on live traffic --------------------------------------------------------------------


def test_recorder_counts_gaps_skips_watermarks_and_names_what_it_cannot_record(tmp_path, namespace):
    session = bus.open_session()
    recorder = Recorder(
        session,
        tmp_path / "live.mcap",
        [f"{namespace}/**"],
        types={f"{namespace}/plain": "Scalar"},
        until_ended=[f"{namespace}/typed"],
    )
    recorder.start()
    typed = scalar_publisher(session, f"{namespace}/typed")
    for seq in (0, 1, 5, 6):  # 2, 3 and 4 never arrive
        put(typed, seq)
    put(typed, 7, WATERMARK)
    late = scalar_publisher(session, f"{namespace}/late")
    for seq in (40, 41, 43):  # joined late: 0-39 are no loss, 42 is
        put(late, seq)
    for value in (3.5, 4.5):  # no header, no encoding: a declared type; no sequence numbers, so none lost
        session.put(f"{namespace}/plain", messages.encode({"value": value}))
    session.put(f"{namespace}/raw", b"123")  # no type anywhere
    unknown = scalar_publisher(session, f"{namespace}/odd", "Nope")
    put(unknown, 0)
    put(typed, 8, END)
    assert recorder.done.wait(5)  # it ends by itself with the end of stream of typed, the last sample sent
    session.close()
    got = list(read(tmp_path / "live.mcap"))
    assert [(m.key.rsplit("/", 1)[1], m.payload) for m in got if m.key.endswith("typed")] == [
        ("typed", messages.encode({"value": v})) for v in (0, 1, 5, 6)
    ]
    plain = next(m for m in got if m.key.endswith("plain"))
    assert plain.payload == b'{"value":3.5}' and plain.time_ns > 1_600_000_000 * 10**9  # its Zenoh timestamp
    assert recorder.lost == 4 and recorder.counts() == {
        f"{namespace}/typed": 4,
        f"{namespace}/late": 3,
        f"{namespace}/plain": 2,
    }
    report = recorder.report()
    assert "9 samples on 3 keys" in report and "4 lost" in report
    assert f"1 samples on '{namespace}/raw': its samples carry no flowcore message type" in report
    assert f"'{namespace}/odd'" in report and "unknown message type 'Nope'" in report


def test_recorder_says_so_when_a_program_whose_stream_gave_way_to_another_puts_on_the_key_again(tmp_path, namespace):
    """Two programs of no run put numbered flowcore samples on one key. No token tells whether a program has gone,
    so the second's stream is taken as a new producer's (a group started anew); the first, sending again, is a
    second producer: its samples are left out and said. (The stream went to whichever had sent last, both
    recorded, nothing said.)"""
    recording, first, second = bus.open_session(), bus.open_session(), bus.open_session()
    first_zid, second_zid = str(first.zid()), str(second.zid())
    lines: list[str] = []
    recorder = Recorder(recording, tmp_path / "two.mcap", [f"{namespace}/**"], log=lines.append)
    recorder.start()
    publishers = [scalar_publisher(session, f"{namespace}/x") for session in (first, second)]
    assert wait_for(lambda: all(publisher.matching_status.matching for publisher in publishers))
    for count, (publisher, seq) in enumerate(((publishers[0], 0), (publishers[1], 100)), 1):
        put(publisher, seq)
        assert wait_for(lambda count=count: recorder.counts() == {f"{namespace}/x": count})
    for seq in (1, 2):
        put(publishers[0], seq)
    assert wait_for(lambda: recorder.foreign == 2)
    recorder.close()
    for session in (recording, first, second):
        session.close()
    assert [m.payload for m in read(tmp_path / "two.mcap")] == [messages.encode({"value": v}) for v in (0, 100)]
    assert f"has samples from two producers: Zenoh session {second_zid} (no flowcore run), whose stream it " in lines[0]
    assert f"left out 2 samples on '{namespace}/x' of Zenoh session {first_zid}" in recorder.report()


def test_recorder_flushes_within_a_second_when_traffic_stops(tmp_path, namespace):
    session = bus.open_session()
    recorder = Recorder(session, tmp_path / "idle.mcap", [f"{namespace}/**"])
    recorder.start()
    publisher = scalar_publisher(session, f"{namespace}/x")
    for seq in range(20):
        put(publisher, seq)
    report = ReadReport()  # nothing else arrives: only the idle timer can flush
    partial = partial_of(tmp_path / "idle.mcap")  # where it is written until complete
    assert wait_for(lambda: len(list(read(partial, report=report))) == 20, 3) and not report.complete
    recorder.close()
    session.close()
    assert inspect(tmp_path / "idle.mcap").complete


# --- flow record -------------------------------------------------------------------------------------


def test_flow_record_stops_after_count_with_a_complete_file(tmp_path, namespace):
    out = tmp_path / "count.mcap"
    session, process, publisher = flow_record(namespace, out, "--count", "30")
    for seq in range(100):
        put(publisher, seq)
    assert process.wait(10) == 0
    session.close()
    info = inspect(out)
    assert info.complete and info.message_count == 30
    assert [m.payload for m in read(out)] == [messages.encode({"value": v}) for v in range(30)]
    assert info.metadata["recorder"] == {"command": "flow record", "keys": f"{namespace}/**"}


def test_flow_record_onto_a_disk_that_fills_exits_1_saying_why(tmp_path, namespace):
    out = tmp_path / "big.mcap"

    def small_files() -> None:  # ignored SIGXFSZ makes the writes fail instead of killing the command
        resource.setrlimit(resource.RLIMIT_FSIZE, (100_000, 100_000))
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)

    session = bus.open_session()
    process = flow(
        "record", f"{namespace}/**", "-o", str(out), "--duration", "3", stderr=subprocess.PIPE, preexec_fn=small_files
    )
    started(process)
    publisher = scalar_publisher(session, f"{namespace}/x")
    assert wait_for(lambda: publisher.matching_status.matching)
    for seq in range(20_000):  # about 1 MB of recording, ten times what the command may write
        put(publisher, seq)
    _, err = process.communicate(timeout=30)
    session.close()
    assert "failed and stopped taking samples: OSError: [Errno 27] File too large" in err
    assert process.returncode == 1, err


def test_flow_record_duration_without_traffic_and_bad_key_expression(tmp_path, namespace):
    out = tmp_path / "empty.mcap"
    assert flow("record", f"{namespace}/**", "-o", str(out), "--duration", "0.3").wait(10) == 0
    assert inspect(out).complete and inspect(out).message_count == 0
    process = flow("record", "a//b", "-o", str(tmp_path / "bad.mcap"), stderr=subprocess.PIPE)
    assert process.wait(10) == 2
    assert "flow record: cannot record: 'a//b' is not a valid Zenoh key expression" in process.stderr.read()
    assert not (tmp_path / "bad.mcap").exists()


def test_flow_record_of_a_key_that_a_run_publishes_leaves_a_second_producers_samples_out_says_so_and_exits_1(
    tmp_path, namespace
):
    """A program puts a flowcore sample on the key a run publishes: the recording holds the run's stream alone,
    with no loss made up of the other's sequence number, and the command names both."""
    out = tmp_path / "two.mcap"
    process = flow("record", f"{namespace}/**", "-o", str(out), stderr=subprocess.PIPE)
    started(process)
    said: list[str] = []
    reader = threading.Thread(target=lambda: said.extend(iter(process.stderr.readline, "")), daemon=True)
    reader.start()
    run = Runtime(load_text(tmp_path, generator_pipeline(namespace, count=100000, realtime=", realtime: true")))
    running = threading.Thread(target=run.run)
    running.start()
    other = bus.open_session()
    try:
        assert wait_for(lambda: len(list(read(partial_of(out)))) >= 10, 10)  # the run's stream is the one it takes
        put(scalar_publisher(other, f"{namespace}/x"), 7, value=99.0)
        assert wait_for(lambda: any("has samples from two producers" in line for line in said), 10), said
    finally:
        process.send_signal(signal.SIGINT)
        run.stop()
        running.join(10)
    assert process.wait(10) == 1
    reader.join(10)
    other_zid = str(other.zid())
    other.close()
    err = "".join(said)
    values = [json.loads(m.payload)["value"] for m in read(out) if m.key == f"{namespace}/x"]
    assert values == [seq / 99999 for seq in range(len(values))], values  # one ramp, none of the other's
    assert f"the recorder: key '{namespace}/x' has samples from two producers: run " in err, err
    assert f", whose stream it takes, and Zenoh session {other_zid} (no flowcore run)" in err, err
    assert re.search(rf"recorder: \d+ samples on 2 keys to {re.escape(str(out))}, 0 lost", err), err
    assert f"the recorder: left out 1 sample on '{namespace}/x' of Zenoh session {other_zid}" in err, err


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_flow_record_finishes_the_file_on_sigterm_and_ctrl_c(tmp_path, namespace, signum):
    out = tmp_path / "signalled.mcap"
    session, process, publisher = flow_record(namespace, out)
    for seq in range(50):
        put(publisher, seq)
    assert wait_for(lambda: len(list(read(partial_of(out)))) == 50, 5)  # all 50 arrived (flushed within a second)
    process.send_signal(signum)
    assert process.wait(10) == 0
    session.close()
    assert "recorder: 50 samples on 1 key to" in process.stderr.read()
    info = inspect(out)
    assert info.complete and info.message_count == 50


def test_kill_9_of_flow_record_keeps_everything_flushed_before(tmp_path, namespace):
    out = tmp_path / "killed.mcap"
    session, process, publisher = flow_record(namespace, out)
    for seq in range(300):
        put(publisher, seq)
        time.sleep(0.001)
    assert wait_for(
        lambda: len(list(read(partial_of(out)))) == 300, 5
    )  # traffic stopped: the recorder's timer flushes them
    process.kill()
    process.wait(10)
    session.close()
    report = ReadReport()
    assert not out.exists()  # renamed into place only once complete: the killed recording stays beside it
    survived = list(read(partial_of(out), report=report))
    assert not report.complete and report.recovered == 300
    assert [m.payload for m in survived] == [messages.encode({"value": v}) for v in range(300)]


def test_kill_9_of_a_recording_pipeline_still_leaves_a_complete_file(tmp_path, namespace):
    """The recorder's own process finishes the file when the pipeline's dies; what is lost is what the operators
    had handed over and not yet sent (at most a frame, 256 samples, or 0.1 s)."""
    out = tmp_path / "pipeline.mcap"
    pipe = tmp_path / "p.yaml"
    pipe.write_text(
        generator_pipeline(
            namespace, f"record: {{path: '{out}', keys: [x]}}", count=100_000, realtime=", realtime: true"
        )
    )  # stamped with the wall clock, 1 kHz
    process = flow("run", str(pipe), stderr=subprocess.PIPE)
    started(process)
    assert wait_for(lambda: len(list(read(partial_of(out)))) > 500, 20)  # it has recorded for half a second
    killed_at = time.time_ns()
    process.kill()
    process.wait(10)
    assert wait_for(lambda: out.exists() and inspect(out).complete, 10), (
        "the recorder's process left the file unfinished"
    )
    survived = list(read(out))
    assert len(survived) > 500
    assert [m.sequence for m in survived] == list(range(len(survived)))  # a gapless prefix
    assert survived[-1].payload == messages.encode({"value": (len(survived) - 1) / 99_999})
    lost_s = (killed_at - survived[-1].time_ns) / 1e9
    assert 0 <= lost_s < 0.5, f"the last {lost_s:.2f} s were lost"


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full, where every write fails: disk full")
def test_a_recording_onto_a_full_disk_is_refused_before_any_operator_starts(tmp_path, namespace):
    pipe = load_text(tmp_path, generator_pipeline(namespace, "record: {path: /dev/full}", count=10))
    with pytest.raises(RecordingError, match="/dev/full: cannot write the recording: No space left on device"):
        Runtime(pipe, log=lambda line: None)


def test_a_recording_that_cannot_grow_lets_the_run_go_on_and_exits_1_saying_why(tmp_path, namespace):
    """The recorder's process meets a full disk mid-run (a file size limit here): the operators run to the end."""
    pipe = tmp_path / "p.yaml"
    pipe.write_text(generator_pipeline(namespace, f"record: {{path: '{tmp_path / 'big.mcap'}'}}", count=50_000))

    def small_files() -> None:  # inherited by the recorder's process; ignored SIGXFSZ makes writes fail instead
        resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, 200_000))
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)

    process = flow("run", str(pipe), stderr=subprocess.PIPE, preexec_fn=small_files)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 1, err
    assert "recorder: failed and stopped taking samples: OSError: [Errno 27] File too large" in err
    assert [line.split()[2:4] for line in err.splitlines() if line.startswith("double")] == [["50000"] * 2]


def test_a_failing_writer_lets_go_of_its_keys_and_says_why(tmp_path, namespace, monkeypatch):
    class FullDisk(RecordingWriter):
        def write(self, key, type_name, payload, time_ns):
            raise OSError(28, "No space left on device")

    monkeypatch.setattr(flowcore.recorder.tracks, "RecordingWriter", FullDisk)  # what open_writer opens
    session = bus.open_session()
    recorder = Recorder(session, tmp_path / "full.mcap", [f"{namespace}/x"], queue_size=64)
    recorder.start()
    publisher = scalar_publisher(session, f"{namespace}/x")
    sender = threading.Thread(target=lambda: [put(publisher, seq) for seq in range(1000)], daemon=True)
    sender.start()
    sender.join(10)
    assert not sender.is_alive(), "the failed recorder's full queue blocked the publisher"
    assert recorder.done.wait(5)
    session.close()
    assert "failed and stopped taking samples: OSError: [Errno 28] No space left on device" in recorder.report()


def frame_of(samples: range) -> bytes:
    """A tap frame (:mod:`flowcore.tap`) of key 0's Scalar samples numbered ``samples``."""
    payloads = [messages.encode({"value": float(i)}) for i in samples]
    headers = [HEADER.pack(DATA, i * 1000, i, i * 1000) for i in samples]
    return (
        FRAME.pack(0, len(headers)) + array("I", map(len, payloads)).tobytes() + b"".join(headers) + b"".join(payloads)
    )


def recorder_process(path: Path, written: bytes) -> dict:
    """The report of the recorder's process (:func:`flowcore.recorder.run.main`) writing key 0 (``k/x``, Scalar) to
    ``path`` from the frames ``written`` to its standard input, then end of file."""
    spec = {
        "path": str(path),
        "types": {"k/x": "Scalar"},
        "until_ended": ["k/x"],
        "metadata": {},
        "flush_interval_s": 1.0,
        "attachments": {},
        "inputs": {},
    }
    child = subprocess.Popen(
        [sys.executable, "-m", "flowcore.recorder"], stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=ENV
    )
    child.stdin.write(json.dumps(spec).encode() + b"\n")
    child.stdin.flush()
    assert json.loads(child.stdout.readline()) == {}
    child.stdin.write(written)
    child.stdin.close()
    report = json.loads(child.stdout.read().decode().splitlines()[-1])
    assert child.wait(10) == 0 and report["failure"] is None
    return report


def test_a_frame_cut_short_by_a_killed_parent_ends_the_recording_with_the_whole_frames_before_it(tmp_path):
    """kill -9 of the pipeline while it writes a frame larger than the pipe: the recorder's process gets half of
    it, then end of file; it keeps the frames that came whole and finishes the file."""
    path = tmp_path / "cut.mcap"
    cut = frame_of(range(100, 200))
    recorder_process(path, frame_of(range(100)) + cut[: len(cut) // 2])
    assert inspect(path).complete
    assert [m.sequence for m in read(path)] == list(range(100))


def test_the_recorders_process_counts_the_gaps_after_the_first_sample_it_gets(tmp_path):
    path = tmp_path / "gaps.mcap"
    report = recorder_process(path, frame_of(range(50, 60)) + frame_of(range(64, 70)))
    assert report["lost"] == 4 and "16 samples on 1 key to" in report["report"] and "4 lost" in report["report"]
    assert [m.payload for m in read(path)][-1] == messages.encode({"value": 69.0})


def test_a_tap_hears_of_an_end_of_stream_only_once_its_frame_is_in_the_pipe():
    """The forwarder closes the pipe once no awaited key is open: told sooner, it could cut off the last frame."""
    readable, writable = os.pipe()
    os.set_blocking(readable, False)
    in_pipe: list[bytes] = []
    with open(writable, "wb") as pipe, open(readable, "rb", buffering=0) as reader:
        frames = _Frames(pipe, lambda index: in_pipe.append(reader.read(1 << 16) or b""))
        frames.write(3, [HEADER.pack(DATA, 5, 0, 5), HEADER.pack(END, 5, 1, 5)], [b'{"value": 1}', b""])
    assert [
        (index, [kind for kind, *_ in headers], payloads)
        for index, headers, payloads in tap_frames(io.BytesIO(in_pipe[0]), lambda: None)
    ] == [(3, [DATA, END], [b'{"value": 1}', b""])]
