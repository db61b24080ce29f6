"""Replay on real MCAP files through real pipelines: bytes and times as recorded, rates, determinism, bad input."""

from __future__ import annotations

import os
import pty
import select
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import zenoh
from test_recording import write_ros2_bag

from conftest import load_text, run, unavailable
from flowcore import Operator, Params, bus, cli, messages, registry
from flowcore.pipeline import PipelineError
from flowcore.recording import RecordingError, RecordingWriter, inspect, read
from flowcore.runtime import Runtime
from operators.replay import NS, RecordingPlayer, remap_ports

REPO = Path(__file__).resolve().parents[1]
SWIVEL = REPO / "recordings" / "swivel.mcap"
ENV = {**os.environ, "PYTHONPATH": str(REPO)}
MS = 1_000_000


def write_two_channels(path, count: int = 100) -> Path:
    """arm/a every 2 ms from 0, arm/b every 3 ms from 1 ms (ties with a at 4, 10, 16 ... ms)."""
    with RecordingWriter(path) as recording:
        samples = [(2 * i * MS, "arm/a", i) for i in range(count)] + [
            ((3 * i + 1) * MS, "arm/b", i) for i in range(count)
        ]
        for time_ns, key, i in sorted(samples):
            recording.write(key, "Scalar", messages.encode({"value": i / 7}), time_ns)
    return Path(path)


def recorded(path, keys=None) -> list[tuple[str, bytes, int]]:
    return [(m.key, m.payload, m.time_ns) for m in read(path, keys)]


class Pair(Operator):
    """On every sample, emits the latest value of each input: the output depends on the order of arrival."""

    inputs = {"a": "Scalar", "b": "Scalar"}
    outputs = {"out": "Vector"}

    class Params(Params):
        pass

    def setup(self) -> None:
        self.latest = {"a": 0.0, "b": 0.0}

    def on_sample(self, port, sample) -> None:
        self.latest[port] = sample.data["value"]
        self.emit("out", {"values": [self.latest["a"], self.latest["b"]]})


registry.register("test_pair", Pair)


class Arrivals(Operator):
    """Notes when each sample arrives (monotonic clock) with its event time."""

    inputs = {"a": "*"}

    class Params(Params):
        pass

    def setup(self) -> None:
        self.arrived: list[tuple[float, int]] = []

    def on_sample(self, port, sample) -> None:
        self.arrived.append((time.monotonic(), sample.time_ns))


registry.register("test_arrivals", Arrivals)


def replay_pipeline(namespace: str, params: str, rest: str = "", record: str = "") -> str:
    return f"""
name: replayed
namespace: {namespace}
{record}
operators:
  - {{name: replay, type: replay, params: {{{params}}}{rest}}}
"""


# --- the player ---------------------------------------------------------------------------------------


def test_player_cuts_paces_and_loops_with_increasing_times(tmp_path):
    path = write_two_channels(tmp_path / "two.mcap", count=10)  # a: 0..18 ms, b: 1..28 ms
    player = RecordingPlayer(path, keys=["arm/b"], rate=0.5, start_s=0.004, end_s=0.0101)
    assert player.types == {"arm/b": "Scalar"}
    assert [(due, key, t) for due, key, _, t in player] == [
        (0.0, "arm/b", 4 * MS),
        (pytest.approx(0.006), "arm/b", 7 * MS),
        (pytest.approx(0.012), "arm/b", 10 * MS),
    ]
    looped = [t for _, (_, _, _, t) in zip(range(60), RecordingPlayer(path, rate=None, loop=True))]
    assert looped == sorted(looped) and len(set(looped)) > 50
    span, gap = 28 * MS, 28 * MS // 19  # the pass's span and its mean interval between the 20 messages
    assert looped[20:40] == [t + span + gap for t in looped[:20]]
    assert [m.payload for m in read(path)] == [
        payload for _, (_, _, payload, _) in zip(range(20), RecordingPlayer(path, rate=None, loop=True))
    ]
    with RecordingWriter(tmp_path / "instant.mcap") as recording:  # every message at one time: a pass a second
        for key in ("arm/a", "arm/b"):
            recording.write(key, "Scalar", b'{"value": 1}', time_ns=MS)
    cues = [(due, t) for _, (due, _, _, t) in zip(range(6), RecordingPlayer(tmp_path / "instant.mcap", loop=True))]
    assert cues == [(0.0, MS), (0.0, MS), (1.0, MS + NS), (1.0, MS + NS), (2.0, MS + 2 * NS), (2.0, MS + 2 * NS)]


# --- in a pipeline ------------------------------------------------------------------------------------


def test_replay_publishes_the_recorded_bytes_and_times_on_the_recorded_keys(tmp_path, namespace):
    source = write_two_channels(tmp_path / "in.mcap")
    out = tmp_path / "out.mcap"
    pipe = load_text(
        tmp_path, replay_pipeline(namespace, f"path: '{source}', rate: max", record=f"record: {{path: '{out}'}}")
    )
    assert pipe.nodes[0].output_keys == {"arm/a": f"{namespace}/arm/a", "arm/b": f"{namespace}/arm/b"}
    code, _, runtime = run(pipe)
    assert code == 0 and runtime.runners[0].stats.emitted == 200
    assert recorded(out) == [(f"{namespace}/{key}", payload, t) for key, payload, t in recorded(source)]


def test_remap_and_outputs_declared_per_channel(tmp_path, namespace):
    source = write_two_channels(tmp_path / "in.mcap", count=20)
    out = tmp_path / "remapped.mcap"
    pipe = load_text(
        tmp_path,
        replay_pipeline(
            namespace, f"path: '{source}', rate: max, remap: {{arm/a: left}}", record=f"record: {{path: '{out}'}}"
        ),
    )
    assert run(pipe)[0] == 0
    assert {c.key: c.count for c in inspect(out).channels} == {f"{namespace}/left": 20, f"{namespace}/arm/b": 20}
    declared = load_text(
        tmp_path,
        replay_pipeline(
            namespace, f"path: '{source}', rate: max", ", outputs: {arm/b: only/b}", record=f"record: {{path: '{out}'}}"
        ),
    )
    assert declared.nodes[0].output_keys == {"arm/b": f"{namespace}/only/b"}
    assert run(declared)[0] == 0
    assert {c.key: c.count for c in inspect(out).channels} == {f"{namespace}/only/b": 20}


def test_remap_merges_channels_of_one_type_onto_one_output_in_log_time_order(tmp_path, namespace):
    source = write_two_channels(tmp_path / "in.mcap")  # arm/a and arm/b interleaved, with ties
    out = tmp_path / "merged.mcap"
    pipe = load_text(
        tmp_path,
        replay_pipeline(
            namespace,
            f"path: '{source}', rate: max, remap: {{arm/a: arm/both, arm/b: arm/both}}",
            record=f"record: {{path: '{out}'}}",
        ),
    )
    node = pipe.nodes[0]
    assert node.output_types == {"arm/both": "Scalar"} and node.output_keys == {"arm/both": f"{namespace}/arm/both"}
    code, _, runtime = run(pipe)
    assert code == 0 and runtime.runners[0].stats.emitted == 200
    assert recorded(out) == [(f"{namespace}/arm/both", payload, t) for _, payload, t in recorded(source)]


def test_a_key_expression_in_remap_plays_the_swivel_trajectories_as_one_stream(tmp_path, namespace):
    keys = ["swivel/*/hand_pose", "swivel/*/swivel_angle"]
    out = tmp_path / "swivel.mcap"
    pipe = load_text(
        tmp_path,
        replay_pipeline(
            namespace,
            f"path: '{SWIVEL}', rate: max, keys: [{', '.join(keys)}], "
            f"remap: {{swivel/*/hand_pose: hand_pose, swivel/*/swivel_angle: swivel_angle}}",
            record=f"record: {{path: '{out}'}}",
        )
        + """
  - {name: sink, type: test_collect, inputs: {a: hand_pose}}
""",
    )
    assert pipe.nodes[0].output_types == {"hand_pose": "Vector", "swivel_angle": "Scalar"}
    code, ops, _ = run(pipe)
    assert code == 0
    times = [t for _, t, _ in ops["sink"].seen]
    poses = [m for m in read(SWIVEL, keys) if m.key.endswith("hand_pose")]
    assert len(times) == 2000 + 4 * 1500 and times == [m.time_ns for m in poses]
    assert all(earlier < later for earlier, later in zip(times, times[1:]))  # strictly, across each seam too
    seam = 2000  # train's last sample, then test1's first
    assert [m.key for m in poses[seam - 1 : seam + 1]] == ["swivel/train/hand_pose", "swivel/test1/hand_pose"]
    assert times[seam] - times[seam - 1] == NS  # the recording's 1 s gap between trajectories
    for name in ("hand_pose", "swivel_angle"):
        assert [(payload, t) for _, payload, t in recorded(out, [f"{namespace}/{name}"])] == [
            (m.payload, m.time_ns) for m in read(SWIVEL, [f"swivel/*/{name}"])
        ]


@pytest.mark.parametrize("remap", ["{arm/a: arm/x, arm/p: arm/x}", "{arm/*: arm/x}"])
def test_channels_of_different_types_onto_one_key_are_refused(tmp_path, namespace, remap):
    source = tmp_path / "mixed.mcap"
    with RecordingWriter(source) as recording:
        recording.write("arm/a", "Scalar", messages.encode({"value": 1}), MS)
        recording.write("arm/p", "Vector", messages.encode({"values": [1.0]}), 2 * MS)
    with pytest.raises(PipelineError) as caught:
        load_text(tmp_path, replay_pipeline(namespace, f"path: '{source}', rate: max, remap: {remap}"))
    assert [str(p) for p in caught.value.problems] == [
        f"{tmp_path}/p.yaml:6: operator 'replay' (replay): {source}: remap puts channels of different types onto key "
        f"'arm/x': arm/a (Scalar) and arm/p (Vector); a key carries one type: remap only channels of one type onto it, "
        f"and the others onto keys of their own"
    ]


def test_remap_exact_entries_win_over_expressions_and_merged_ports_do_not_collide():
    types = {"a/x": "Scalar", "a/y": "Scalar", "b/x": "Scalar"}
    ports = remap_ports("r.mcap", types, {"a/*": "a", "a/y": "y"})
    assert ports.port_of == {"a/x": "a/x", "a/y": "a/y", "b/x": "b/x"}
    assert ports.keys == {"a/x": "a", "a/y": "y", "b/x": "b/x"}
    assert remap_ports("r.mcap", types, {"a/*": "a", "a/**": "a"}).keys == {"a": "a", "b/x": "b/x"}
    with pytest.raises(
        RecordingError,
        match="merges a/y, b/x onto 'a/x', which is also the port of channel a/x, "
        "remapped to 'elsewhere'; merge them onto another key",
    ):
        remap_ports("r.mcap", types, {"a/x": "elsewhere", "a/y": "a/x", "b/x": "a/x"})


def test_max_rate_through_a_two_input_operator_gives_identical_recordings(tmp_path, namespace):
    source = write_two_channels(tmp_path / "in.mcap", count=3000)
    outputs = []
    for attempt in range(2):
        out = tmp_path / f"run{attempt}.mcap"
        pipe = load_text(
            tmp_path,
            f"""
name: merged
namespace: {namespace}x{attempt}
record: {{path: '{out}', keys: [pair]}}
operators:
  - {{name: replay, type: replay, params: {{path: '{source}', rate: max}}}}
  - {{name: pair, type: test_pair, inputs: {{a: arm/a, b: arm/b}}, outputs: {{out: pair}}, queue: {{size: 32}}}}
""",
        )
        assert run(pipe)[0] == 0
        outputs.append([(m.payload, m.time_ns, m.sequence) for m in read(out)])
    assert len(outputs[0]) == 6000
    assert outputs[0] == outputs[1]
    times = [t for _, t, _ in outputs[0]]
    assert times == sorted(times)
    assert outputs[0][:3] == [
        (b'{"values":[0.0,0.0]}', 0, 0),
        (b'{"values":[0.0,0.0]}', MS, 1),
        (b'{"values":[0.14285714285714285,0.0]}', 2 * MS, 2),
    ]


def test_100k_samples_at_max_rate_all_come_out(tmp_path, namespace):
    source = tmp_path / "big.mcap"
    payload = messages.encode({"values": [0.5] * 7})
    with RecordingWriter(source) as recording:
        for i in range(100_000):
            recording.write("big/a" if i % 2 else "big/b", "Vector", payload, i * 1000)
    out = tmp_path / "out.mcap"
    pipe = load_text(
        tmp_path, replay_pipeline(namespace, f"path: '{source}', rate: max", record=f"record: {{path: '{out}'}}")
    )
    code, _, runtime = run(pipe)
    assert code == 0 and runtime.taps[0].lost == 0
    counts = {c.key: c.count for c in inspect(out).channels}
    assert counts == {f"{namespace}/big/a": 50_000, f"{namespace}/big/b": 50_000}


@pytest.mark.parametrize("rate, seconds", [(1.0, 0.6), (4.0, 0.15)])
def test_rate_paces_the_recording_in_wall_time(tmp_path, namespace, rate, seconds):
    source = tmp_path / "slow.mcap"
    with RecordingWriter(source) as recording:
        for i in range(31):
            recording.write("tick", "Scalar", messages.encode({"value": i}), 10**12 + i * 20 * MS)  # 0.6 s
    pipe = load_text(
        tmp_path,
        replay_pipeline(namespace, f"path: '{source}', rate: {rate}")
        + """
  - {name: sink, type: test_arrivals, inputs: {a: tick}}
""",
    )
    code, ops, _ = run(pipe)
    arrived = ops["sink"].arrived
    assert code == 0 and [t for _, t in arrived] == [10**12 + i * 20 * MS for i in range(31)]
    span = arrived[-1][0] - arrived[0][0]  # the paced part: the run's start and end are not the rate's to keep
    assert 0.9 * seconds <= span < seconds + 0.25, span  # the first arrival may wake later than the last


@pytest.mark.parametrize("rate", ["max", 1000])
def test_a_looping_replay_goes_on_with_increasing_times_until_stopped(tmp_path, namespace, rate):
    source = write_two_channels(tmp_path / "in.mcap", count=10)
    pipe = load_text(
        tmp_path,
        replay_pipeline(namespace, f"path: '{source}', rate: {rate}, loop: true")
        + """
  - {name: sink, type: test_collect, inputs: {a: arm/a}}
""",
    )
    runtime = Runtime(pipe, log=lambda line: None)
    threading.Timer(0.5, runtime.stop).start()
    started = time.monotonic()
    assert runtime.run() == 0
    assert time.monotonic() - started < 2.5
    times = [t for _, t, _ in next(r for r in runtime.runners if r.name == "sink").operator.seen]
    assert len(times) >= 60 and times == sorted(times) and len(set(times)) == len(times)
    assert times[10:20] == [t + 28 * MS + 28 * MS // 19 for t in times[:10]]  # pass 2, after pass 1's span and a gap


def test_ros2_bag_is_replayed_as_flowcore_messages(tmp_path, namespace):
    bag = write_ros2_bag(tmp_path / "bag.mcap")
    out = tmp_path / "out.mcap"
    pipe = load_text(
        tmp_path,
        replay_pipeline(
            namespace, f"path: '{bag}', rate: max, keys: [joint_states, imu]", record=f"record: {{path: '{out}'}}"
        ),
    )
    assert {port: t for port, t in pipe.nodes[0].output_types.items()} == {"joint_states": "JointState", "imu": "Imu"}
    assert run(pipe)[0] == 0
    assert recorded(out) == [
        (f"{namespace}/{key}", payload, t) for key, payload, t in recorded(bag, ["joint_states", "imu"])
    ]


# --- bad input ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "params, message",
    [
        ("path: '{tmp}/none.mcap'", "operator 'replay' (replay): {tmp}/none.mcap: no such recording"),
        ("path: '{tmp}/p.yaml'", "{tmp}/p.yaml: not an MCAP file"),
        ("path: '{tmp}/in.mcap', keys: [leg/*]", "{tmp}/in.mcap: no channel matches ['leg/*']; its keys: arm/a, arm/b"),
        ("path: '{tmp}/in.mcap', remap: {arm/c: c}", "{tmp}/in.mcap: remap names arm/c, which it does not play"),
        (
            "path: '{tmp}/in.mcap', remap: {leg/*: c}",
            "{tmp}/in.mcap: remap's leg/* matches no key it plays; keys played",
        ),
        (
            "path: '{tmp}/in.mcap', remap: {arm/*: c, arm/**: d}",
            "{tmp}/in.mcap: remap sends arm/a to different keys: arm/* -> c, arm/** -> d; give it an entry of its own",
        ),
        (
            "path: '{tmp}/in.mcap', remap: {'arm/*/**/': c}",
            "{tmp}/in.mcap: remap: 'arm/*/**/' is not a valid Zenoh key",
        ),
        ("path: '{tmp}/in.mcap', rate: 0", "parameter 'rate': rate is a factor of real time of at least 0.001"),
        ("path: '{tmp}/in.mcap', rate: 1.0e-300", "parameter 'rate': rate is a factor of real time of at least"),
        ("path: '{tmp}/in.mcap', rate: fast", "parameter 'rate': rate is a factor"),
        ("path: '{tmp}/in.mcap', start_s: 2, end_s: 1", "end_s (1.0) must come after start_s (2.0)"),
        (
            "path: '{tmp}/in.mcap', start_s: 1",
            "{tmp}/in.mcap: a start 1.0 s in is past its end: its messages span 0.013 s",
        ),
    ],
)
def test_bad_replay_input_is_one_problem_at_the_operators_line(tmp_path, namespace, params, message):
    write_two_channels(tmp_path / "in.mcap", count=5)
    text = (
        replay_pipeline(namespace, params.replace("{tmp}", str(tmp_path)))
        + """
  - {name: sink, type: test_collect, inputs: {a: arm/a}}
"""
    )
    with pytest.raises(PipelineError) as caught:
        load_text(tmp_path, text)
    found = [str(p) for p in caught.value.problems]
    assert len(found) == 1, found  # what reads the replayed keys is not refused as well
    assert message.replace("{tmp}", str(tmp_path)) in found[0] and ":6:" in found[0], found


# --- the command line ---------------------------------------------------------------------------------


def flow(*args: str, **popen) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "flowcore.cli", *args], env=popen.pop("env", ENV), text=True, **popen
    )


def test_flow_replay_publishes_the_recording_for_outside_subscribers(tmp_path, namespace):
    source = tmp_path / "out.mcap"
    with RecordingWriter(source) as recording:
        for i in range(500):
            recording.write(f"{namespace}/arm/{'ab'[i % 2]}", "Scalar", messages.encode({"value": i}), i * MS)
    session = bus.open_session()
    got, lock = [], threading.Lock()

    def keep(zsample: zenoh.Sample) -> None:
        if zsample.payload.to_bytes():
            with lock:
                got.append((str(zsample.key_expr), str(zsample.encoding), zsample.payload.to_bytes()))

    subscriber = session.declare_subscriber(f"{namespace}/**", keep)
    assert flow("replay", str(source), "--rate", "max", "--keys", f"{namespace}/arm/a", "--quiet").wait(20) == 0
    deadline = time.monotonic() + 3
    while len(got) < 250 and time.monotonic() < deadline:
        time.sleep(0.01)
    subscriber.undeclare()
    session.close()
    assert got == [(m.key, "application/json;Scalar", m.payload) for m in read(source, [f"{namespace}/arm/a"])]


def test_flow_replays_of_disjoint_keys_run_side_by_side_and_one_of_the_same_key_is_refused_in_one_line(
    tmp_path, namespace
):
    """Every `flow replay` is a run of one pipeline, `replay`, but what a second replay could mix is only the keys
    it plays: one of other keys beside one running goes, one of a key the first plays is refused, as a second `flow
    run` is: one line naming the key and the running replay and advising `flow replay FILE --namespace NAME`, exit 2;
    the advice, followed, goes. All run in a network namespace of their own, where the first is the only process that can hold the
    rendezvous (another program's session there, going away, would leave them apart)."""
    if os.geteuid() != 0:
        unavailable("a network namespace of its own needs root")
    first_file, second_file = tmp_path / "first.mcap", tmp_path / "second.mcap"
    for path, key in ((first_file, "arm"), (second_file, "other")):  # recordings of keys of their own
        with RecordingWriter(path) as recording:
            for i in range(100):
                recording.write(f"{namespace}/{key}", "Scalar", messages.encode({"value": i}), i * MS)
    flow_command = f"{sys.executable} -m flowcore.cli"
    script = f"""
        ip link set lo up
        {flow_command} replay {first_file} --loop --quiet 2> first.err &
        first=$!
        echo $first > first.pid
        tries=0  # until the first replay listens on the rendezvous, its run announced as it opened its session
        until ss -ltn | grep -q '127.0.0.1:7447 ' || [ $tries -ge 3000 ]; do tries=$((tries + 1)); done
        {flow_command} replay {second_file} --quiet 2> second.err
        echo $? > second.code
        {flow_command} replay {first_file} --quiet 2> third.err
        echo $? > third.code
        {flow_command} replay {first_file} --quiet --namespace replay2 2> fourth.err
        echo $? > fourth.code
        kill -TERM $first  # not Ctrl-C's SIGINT, which a script's background commands ignore
        wait $first
    """
    done = subprocess.run(["unshare", "--net", "sh", "-c", script], cwd=tmp_path, env=ENV, timeout=120)
    if done.returncode and not (tmp_path / "third.code").exists():
        unavailable(f"this machine does not allow network namespaces (unshare --net exited {done.returncode})")
    first_err, first_pid = (tmp_path / "first.err").read_text(), (tmp_path / "first.pid").read_text().strip()
    assert (tmp_path / "second.code").read_text().strip() == "0", ((tmp_path / "second.err").read_text(), first_err)
    err = (tmp_path / "third.err").read_text()
    assert (tmp_path / "third.code").read_text().strip() == "2", (err, first_err)
    assert err.startswith(
        f"flow replay: key {namespace}/arm is published already by operator 'replay' of pipeline 'replay' (run "
    ), err
    assert f"(process {first_pid} on " in err and len(err.splitlines()) == 1, err
    assert err.endswith(
        f"play this one apart under another namespace: `flow replay {first_file} --namespace replay2`\n"
    )
    assert (tmp_path / "fourth.code").read_text().strip() == "0", (tmp_path / "fourth.err").read_text()  # as advised


def test_flow_replay_inspect_and_recover_refuse_bad_files_with_exit_2(tmp_path):
    text = tmp_path / "notes.txt"
    text.write_text("not a recording")
    for command in (["replay", str(text)], ["inspect", str(text)], ["recover", str(text), str(tmp_path / "x.mcap")]):
        process = flow(*command, stderr=subprocess.PIPE)
        assert process.wait(20) == 2, command
        assert f"{text}: not an MCAP file" in process.stderr.read(), command


def test_flow_replay_takes_a_rate_written_with_an_exponent(tmp_path):
    write_two_channels(tmp_path / "in.mcap", count=5)  # YAML 1.1 reads 1e+20, as JSON writes it, as text
    process = flow("replay", str(tmp_path / "in.mcap"), "--rate", "1e20", "--quiet", stderr=subprocess.PIPE)
    assert process.wait(20) == 0, process.stderr.read()


@pytest.mark.parametrize(
    "flags, message",
    [
        (
            ["--start", "0.01", "--end", "0.005"],
            "flow replay: --end 0.005 must come after --start 0.01: give a later --end, or leave it out; "
            "`flow replay --help` lists the flags",
        ),
        (["--rate", "1e-300"], "flow replay: --rate 1e-300: rate is a factor of real time of at least 0.001"),
        (["--start", "-1"], "flow replay: --start -1.0: Input should be greater than or equal to 0"),
        (["--keys", "a//b"], "flow replay: --keys: 'a//b' is not a valid Zenoh key expression"),
        (["--start", "5"], "in.mcap: --start 5.0 s in is past its end: its messages span 0.013 s"),
    ],
    ids=["end before start", "rate", "start", "keys", "start past the end"],
)
def test_flow_replay_names_its_own_flags_in_what_it_refuses(tmp_path, flags, message):
    """Each refused value is told by the flag that gave it and what it must be, in one line: not in the words of
    the replay operator's parameters (start_s, `flow operators replay`) that the flags set."""
    write_two_channels(tmp_path / "in.mcap", count=5)
    process = flow("replay", str(tmp_path / "in.mcap"), *flags, stderr=subprocess.PIPE)
    assert process.wait(20) == 2
    err = process.stderr.read()
    assert message in err and err.count("\n") == 1, err
    assert "start_s" not in err and "operator 'replay'" not in err and "flow operators" not in err, err


def test_flow_inspect_and_recover_a_cut_recording(tmp_path, capsys):
    source = tmp_path / "in.mcap"
    with RecordingWriter(source, flush_interval_s=0) as recording:  # a chunk per message
        for i in range(200):
            recording.write("arm/a", "Scalar", messages.encode({"value": i}), i * MS)
    data = source.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 3])
    assert cli.main(["inspect", str(source)]) == 0
    shown = capsys.readouterr().out
    assert "complete" in shown and "arm/a  Scalar" in shown and "200 messages" in shown
    assert cli.main(["recover", str(cut), str(tmp_path / "fixed.mcap")]) == 0
    said = capsys.readouterr().out
    info = inspect(tmp_path / "fixed.mcap")
    assert info.complete and 0 < info.message_count < 200
    assert f"{info.message_count} messages recovered" in said and "it was cut at byte" in said
    assert recorded(tmp_path / "fixed.mcap") == recorded(source)[: info.message_count]


def test_flow_replay_and_flow_view_of_a_cut_recording_say_it_is_cut(tmp_path):
    """A replay of a cut file played its intact part and said nothing of the cut; flow view of one cut before its
    first channel wrote an empty .rrd, exit 0, and said nothing either."""
    source = tmp_path / "in.mcap"
    with RecordingWriter(source, flush_interval_s=0) as recording:  # a chunk per message
        for i in range(50):
            recording.write("arm/a", "Scalar", messages.encode({"value": i}), i * MS)
    data, cut, early = source.read_bytes(), tmp_path / "cut.mcap", tmp_path / "early.mcap"
    cut.write_bytes(data[: len(data) // 2])
    early.write_bytes(data[:100])  # in the header, before any channel
    played = flow("replay", str(cut), "--rate", "max", "--namespace", f"cut{os.getpid()}", stderr=subprocess.PIPE)
    assert played.wait(60) == 0
    assert f"replay: {cut} is cut short at byte " in played.stderr.read()
    viewed = subprocess.run(
        [sys.executable, "-m", "flowcore.cli", "view", str(early), "-o", str(tmp_path / "v.rrd")],
        env=ENV,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert "the recording is cut short (at byte " in viewed.stdout + viewed.stderr, viewed


def progress_output(source: Path, env: dict) -> str:
    """What `flow replay` writes on stderr when stderr is a terminal."""
    leader, follower = pty.openpty()
    process = flow("replay", str(source), "--rate", "4", "--quiet", stderr=follower, env=env)
    os.close(follower)
    chunks = []
    while True:
        ready, _, _ = select.select([leader], [], [], 20)
        try:
            chunk = os.read(leader, 4096) if ready else b""
        except OSError:  # the terminal closed with the process
            break
        if not chunk:
            break
        chunks.append(chunk)
    os.close(leader)
    assert process.wait(20) == 0
    return b"".join(chunks).decode()


def test_progress_bar_only_on_a_terminal_and_not_in_ci(tmp_path):
    source = tmp_path / "bar.mcap"
    with RecordingWriter(source) as recording:
        for i in range(120):
            recording.write("bar/x", "Scalar", messages.encode({"value": i}), i * 20 * MS)  # 2.4 s, played in 0.6 s
    terminal = progress_output(source, {k: v for k, v in ENV.items() if k != "CI"})
    assert "replay bar.mcap" in terminal and "samples/s" in terminal and "left" in terminal and "\r" in terminal
    assert "100%" in terminal or " 9" in terminal  # it got near the end
    assert "samples/s" not in progress_output(source, {**ENV, "CI": "true"})
    piped = flow("replay", str(source), "--rate", "max", "--quiet", stderr=subprocess.PIPE)
    assert piped.wait(20) == 0 and piped.stderr.read() == ""
