"""Recordings on real MCAP files: round trip, order, filters, ROS 2 bags, kill -9, cut files and bad input."""

import json
import math
import os
import re
import signal
import struct
import subprocess
import sys
from pathlib import Path

import jsonschema
import orjson
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer
from mcap_ros2.writer import Writer as Ros2Writer

from flowcore import messages
from flowcore.files import partial_of
from flowcore.recording import (
    MAGIC,
    ReadReport,
    RecordingError,
    RecordingWriter,
    _index,
    attachment,
    channels,
    damage,
    inspect,
    read,
    recover,
    versions_metadata,
)
from flowcore.viewer import RerunConfig
from flowcore.viewer.convert import view
from operators.replay import RecordingPlayer

REPO = Path(__file__).resolve().parents[1]


def joint_state(i: int) -> bytes:
    return messages.encode({"name": [f"j{k}" for k in range(7)], "position": [i + k / 10 for k in range(7)]})


def write_demo(path, flush_interval_s=1.0, count=100):
    """Two interleaved channels (arm/state at even ms, arm/cost at odd ms) plus a pose; written in time order."""
    with RecordingWriter(
        path,
        attachments={"pipeline.yaml": b"name: demo\n"},
        metadata={"versions": versions_metadata()},
        flush_interval_s=flush_interval_s,
    ) as recording:
        for i in range(count):
            recording.write("arm/state", "JointState", joint_state(i), time_ns=2 * i * 1_000_000)
            recording.write("arm/cost", "Scalar", messages.encode({"value": i / 2}), time_ns=(2 * i + 1) * 1_000_000)
        pose = {"position": {"x": 1, "y": 2, "z": 3}, "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}}
        recording.write("hand/pose", "Pose", messages.encode(pose), time_ns=2 * count * 1_000_000)
    return path


def test_round_trip_keeps_payloads_and_follows_the_conventions(tmp_path):
    path = write_demo(tmp_path / "demo.mcap")
    got = list(read(path))
    assert len(got) == 201
    states = [m for m in got if m.key == "arm/state"]
    assert [m.payload for m in states] == [joint_state(i) for i in range(100)]  # bytes as written
    assert [m.sequence for m in states] == list(range(100))
    assert [m.time_ns for m in states] == [2 * i * 1_000_000 for i in range(100)]
    assert {m.type_name for m in got} == {"JointState", "Scalar", "Pose"}

    with open(path, "rb") as file:  # what any other MCAP tool sees
        reader = make_reader(file)
        summary = reader.get_summary()
        assert {c.topic: c.message_encoding for c in summary.channels.values()} == {
            "/arm/state": "json",
            "/arm/cost": "json",
            "/hand/pose": "json",
        }
        assert {s.name: (s.encoding, s.data) for s in summary.schemas.values()} == {
            name: messages.get(name).mcap_schema() for name in ("JointState", "Scalar", "Pose")
        }
        assert {chunk.compression for chunk in summary.chunk_indexes} == {"zstd"}
        assert all(m.publish_time == m.log_time for _, _, m in reader.iter_messages())
        assert [(a.name, a.media_type, a.data) for a in reader.iter_attachments()] == [
            ("pipeline.yaml", "application/yaml", b"name: demo\n")
        ]
        assert [(m.name, m.metadata) for m in reader.iter_metadata()] == [("versions", versions_metadata())]
    assert set(versions_metadata()) >= {"flowcore", "zenoh", "python"}


def test_messages_come_in_log_time_order_across_channels_and_chunks(tmp_path):
    path = tmp_path / "order.mcap"
    with RecordingWriter(path, flush_interval_s=0) as recording:  # a chunk per message
        for i in range(50):  # a late channel: its samples are written after the other's, with earlier times
            recording.write("a", "Scalar", messages.encode({"value": i}), time_ns=10 * i)
        for i in range(50):
            recording.write("b", "Scalar", messages.encode({"value": i}), time_ns=10 * i + 5)
    times = [m.time_ns for m in read(path)]
    assert times == sorted(times) and len(times) == 100
    assert [m.key for m in read(path)][:4] == ["a", "b", "a", "b"]


def test_key_filter_takes_zenoh_key_expressions(tmp_path):
    path = write_demo(tmp_path / "demo.mcap", count=10)
    assert {m.key for m in read(path, keys=["arm/*"])} == {"arm/state", "arm/cost"}
    assert {m.key for m in read(path, keys=["**/pose", "arm/cost"])} == {"hand/pose", "arm/cost"}
    assert {m.key for m in read(path, keys=["**"])} == {"arm/state", "arm/cost", "hand/pose"}
    with pytest.raises(RecordingError, match=r"demo.mcap: no channel matches \['leg/\*'\]; its keys: arm/state"):
        read(path, keys=["leg/*"])
    with pytest.raises(
        RecordingError, match=r"'arm//x' is not a valid Zenoh key expression .*; write a/b, a/\* or a/\*\*"
    ):
        read(path, keys=["arm//x"])


def test_time_range_is_inclusive_start_exclusive_end(tmp_path):
    path = write_demo(tmp_path / "demo.mcap", count=10)
    got = list(read(path, start_ns=4_000_000, end_ns=8_000_000))
    assert [m.time_ns for m in got] == [4_000_000, 5_000_000, 6_000_000, 7_000_000]
    assert [m.time_ns for m in read(path, keys=["arm/state"], start_ns=16_000_000)] == [16_000_000, 18_000_000]
    with pytest.raises(RecordingError, match="start_ns 9 is after end_ns 1"):
        read(path, start_ns=9, end_ns=1)


# ROS 2 message definitions as rosbag2 stores them: the type, then each dependency after a separator.
_SEPARATOR = "\n" + "=" * 80 + "\nMSG: "
_ROS2 = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1",
    "geometry_msgs/Pose": "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation",
    "geometry_msgs/Transform": "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation",
    "sensor_msgs/JointState": "std_msgs/Header header\nstring[] name\n"
    "float64[] position\nfloat64[] velocity\nfloat64[] effort",
    "sensor_msgs/Imu": "std_msgs/Header header\n"
    "geometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\n"
    "geometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\n"
    "geometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance",
    "geometry_msgs/PoseStamped": "std_msgs/Header header\ngeometry_msgs/Pose pose",
    "geometry_msgs/TransformStamped": "std_msgs/Header header\nstring child_frame_id\n"
    "geometry_msgs/Transform transform",
    "std_msgs/String": "string data",
}


def dependencies(ros_type: str) -> list[str]:
    """The types a definition uses, directly or through others."""
    found = []
    for used in (t for t in _ROS2 if re.search(rf"^{t} ", _ROS2[ros_type], re.MULTILINE)):
        found += [t for t in (used, *dependencies(used)) if t not in found]
    return found


def ros2_schema(writer: Ros2Writer, ros_type: str):
    text = _ROS2[ros_type] + "".join(_SEPARATOR + t + "\n" + _ROS2[t] for t in dependencies(ros_type))
    return writer.register_msgdef(ros_type.replace("/", "/msg/"), text)


def header(frame_id=""):
    return {"stamp": {"sec": 7, "nanosec": 0}, "frame_id": frame_id}


QUATERNION = {"x": 0.0, "y": 0.0, "z": 0.6, "w": 0.8}
POINT = {"x": 1.0, "y": 2.0, "z": 3.0}


def write_ros2_bag(path):
    with open(path, "wb") as file:
        bag = Ros2Writer(file)
        schemas = {
            t: ros2_schema(bag, t)
            for t in (
                "sensor_msgs/JointState",
                "sensor_msgs/Imu",
                "geometry_msgs/PoseStamped",
                "geometry_msgs/TransformStamped",
            )
        }
        bag.write_message(
            "/joint_states",
            schemas["sensor_msgs/JointState"],
            {
                "header": header(),
                "name": ["shoulder", "elbow"],
                "position": [0.1, 0.2],
                "velocity": [1.0, 2.0],
                "effort": [],
            },
            log_time=1000,
        )
        bag.write_message(
            "/imu",
            schemas["sensor_msgs/Imu"],
            {
                "header": header("imu_link"),
                "orientation": QUATERNION,
                "orientation_covariance": [-1.0] + [0.0] * 8,
                "angular_velocity": {"x": 0.1, "y": 0.2, "z": 0.3},
                "angular_velocity_covariance": [0.0] * 9,
                "linear_acceleration": {"x": 0.0, "y": 0.0, "z": 9.81},
                "linear_acceleration_covariance": [0.0] * 9,
            },
            log_time=2000,
        )
        bag.write_message(
            "/hand/pose",
            schemas["geometry_msgs/PoseStamped"],
            {
                "header": header("world"),
                "pose": {"position": POINT, "orientation": QUATERNION},
            },
            log_time=3000,
        )
        bag.write_message(
            "/tf/hand",
            schemas["geometry_msgs/TransformStamped"],
            {
                "header": header("base"),
                "child_frame_id": "hand",
                "transform": {"translation": {"x": 0.5, "y": 0.0, "z": 0.25}, "rotation": QUATERNION},
            },
            log_time=4000,
        )
        bag.finish()
    return path


def test_ros2_bag_is_read_as_flowcore_messages(tmp_path):
    path = write_ros2_bag(tmp_path / "bag.mcap")
    got = {m.key: m for m in read(path)}
    assert [(m.key, m.type_name, m.time_ns) for m in got.values()] == [  # time from log_time, not the header
        ("joint_states", "JointState", 1000),
        ("imu", "Imu", 2000),
        ("hand/pose", "Pose", 3000),
        ("tf/hand", "Pose", 4000),
    ]
    decoded = {key: messages.get(m.type_name).decode(m.payload) for key, m in got.items()}
    assert decoded["joint_states"] == {"name": ["shoulder", "elbow"], "position": [0.1, 0.2], "velocity": [1.0, 2.0]}
    assert decoded["imu"] == {  # no orientation: its covariance starts with -1
        "angular_velocity": {"x": 0.1, "y": 0.2, "z": 0.3},
        "linear_acceleration": {"x": 0.0, "y": 0.0, "z": 9.81},
        "frame_id": "imu_link",
    }
    assert decoded["hand/pose"] == {"position": POINT, "orientation": QUATERNION, "frame_id": "world"}
    translation = {"x": 0.5, "y": 0.0, "z": 0.25}
    assert decoded["tf/hand"] == {"position": translation, "orientation": QUATERNION, "frame_id": "base"}
    for m in got.values():  # the converted payloads satisfy our published schemas, checked independently
        jsonschema.validate(orjson.loads(m.payload), messages.get(m.type_name).schema)
    assert [m.key for m in read(path, keys=["tf/*"])] == ["tf/hand"]
    imu = {c.key: c for c in channels(path)}["imu"]
    assert (imu.type_name, imu.schema_name, imu.message_encoding, imu.count) == ("Imu", "sensor_msgs/msg/Imu", "cdr", 1)


def test_a_ros2_message_that_converts_to_an_invalid_payload_goes_on_for_its_consumers_to_count(tmp_path):
    """A NaN joint position in a bag: the replay does not stop there; the operators that take it count it."""
    path = tmp_path / "nan.mcap"
    with open(path, "wb") as file:
        bag = Ros2Writer(file)
        schema = ros2_schema(bag, "sensor_msgs/JointState")
        for index, position in enumerate([0.1, math.nan, 0.3]):
            bag.write_message(
                "/joint_states",
                schema,
                {"header": header(), "name": ["a"], "position": [position], "velocity": [], "effort": []},
                log_time=1000 * (index + 1),
            )
        bag.finish()
    got = list(read(path))
    assert [m.time_ns for m in got] == [1000, 2000, 3000]
    with pytest.raises(
        messages.InvalidPayload, match=r"position.0: .*\(got None: JSON's null, which is what a NaN or infinity"
    ):
        messages.get("JointState").decode(got[1].payload)  # NaN is null in JSON


def test_recordings_validate_against_their_own_json_schemas(tmp_path):
    path = write_demo(tmp_path / "demo.mcap", count=20)
    with open(path, "rb") as file:
        checked = 0
        for schema, _, message in make_reader(file).iter_messages():
            jsonschema.validate(orjson.loads(message.data), json.loads(schema.data))
            checked += 1
    assert checked == 41
    with pytest.raises(jsonschema.ValidationError):  # the validator does reject what our types refuse
        jsonschema.validate({"position": ["high"]}, messages.get("JointState").schema)


CRASHING_RECORDER = """
import sys, time
from flowcore.recording import RecordingWriter
recording = RecordingWriter(sys.argv[1], attachments={"pipeline.yaml": b"name: crash"})
start, i = time.monotonic(), 0
print("ready", flush=True)
while True:  # about 2500 samples/s: 1.5 s of them fill a fraction of one 1 MiB chunk
    payload = b'{"position":[%d.0,0.5,0.5,0.5,0.5,0.5,0.5]}' % i
    recording.write("arm/state", "JointState", payload, time_ns=i * 1000000)
    i += 1
    if i % 100 == 0:
        print(i, time.monotonic() - start, flush=True)
        time.sleep(0.04)
"""


def test_kill_9_loses_at_most_the_last_flush_interval(tmp_path):
    path = tmp_path / "crash.mcap"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    command = [sys.executable, "-c", CRASHING_RECORDER, str(path)]
    recorder = subprocess.Popen(command, stdout=subprocess.PIPE, text=True, env=env)
    assert recorder.stdout.readline().strip() == "ready"
    lines = []
    while not lines or float(lines[-1].split()[1]) < 1.5:  # it has written for 1.5 s, by its own clock
        lines.append(recorder.stdout.readline())
    os.kill(recorder.pid, signal.SIGKILL)
    lines += recorder.communicate()[0].splitlines()
    progress = [(int(count), float(t)) for count, t in (line.split() for line in lines)]
    written, last = progress[-1]
    flushed_for_sure = max((count for count, t in progress if t <= last - 1.2), default=0)  # default interval 1 s

    assert not path.exists()  # the recording is renamed into place only once complete
    path = partial_of(path)  # a recorder killed leaves what it wrote beside it
    report = ReadReport()
    got = list(read(path, report=report))
    assert not report.complete and report.stopped_at > 0 and report.reason
    assert flushed_for_sure <= len(got) <= written + 100 and len(got) >= written / 2, (len(got), written)
    assert report.recovered == len(got)
    assert [m.sequence for m in got] == list(range(len(got)))  # a gapless prefix
    assert got[-1].payload.startswith(b'{"position":[%d.0,' % (len(got) - 1))

    saved = recover(path, tmp_path / "saved.mcap")
    assert (saved.complete, saved.recovered) == (False, len(got))
    info = inspect(tmp_path / "saved.mcap")
    assert info.complete and info.message_count == len(got) and info.attachments == ["pipeline.yaml"]
    assert list(read(tmp_path / "saved.mcap")) == got
    with open(tmp_path / "saved.mcap", "rb") as file:  # other tools find the rebuilt summary
        assert make_reader(file).get_summary().statistics.message_count == len(got)


def test_a_truncated_copy_reads_up_to_the_cut(tmp_path):
    path = write_demo(tmp_path / "demo.mcap", flush_interval_s=0, count=60)  # a chunk per message
    full, data = list(read(path)), path.read_bytes()
    cut = tmp_path / "cut.mcap"
    recovered = []
    for size in [9, 20, 300, *range(400, len(data), len(data) // 23), len(data) - 1]:
        cut.write_bytes(data[:size])
        report = ReadReport()
        got = list(read(cut, report=report))
        assert got == full[: len(got)] and not report.complete and report.stopped_at <= size, size
        recovered.append(len(got))
        recover(cut, tmp_path / "fixed.mcap")
        assert list(read(tmp_path / "fixed.mcap")) == got
    assert recovered == sorted(recovered) and recovered[0] == 0 and recovered[-1] == len(full)
    cut.write_bytes(data[: len(data) // 2])
    assert attachment(cut, "pipeline.yaml") == "name: demo\n"  # written first: `flow view` finds the rerun: section
    info = inspect(cut)
    assert not info.complete and 0 < info.message_count < len(full)
    assert re.fullmatch(r"[A-Z_]+ record at byte \d+ is cut: \d+ of its \d+ bytes are in the file", info.reason)
    assert f"INCOMPLETE: cut at byte {info.stopped_at}" in str(info)


def test_a_file_cut_inside_a_chunk_keeps_the_messages_whole_before_the_cut(tmp_path):
    """A chunk holds up to a second of samples, compressed: a file cut inside it (a full disk, a copy cut short)
    lost all of them, and one cut in its first chunk read as empty; the records whole before the cut are kept, in
    a chunk of their own, by every reader and by flow recover."""
    path = write_demo(tmp_path / "demo.mcap", flush_interval_s=3600, count=2000)
    (chunk,) = _index(path).summary.chunk_indexes
    full, data, cut = list(read(path)), path.read_bytes(), tmp_path / "cut.mcap"
    kept = []
    for fraction in (0.3, 0.6, 0.99):  # zstd gives its output a block (128 KiB of records) at a time
        cut.write_bytes(data[: chunk.chunk_start_offset + round(fraction * chunk.chunk_length)])
        got = list(read(cut))
        assert got == full[: len(got)], fraction
        info = inspect(cut)
        assert not info.complete and info.message_count == len(got)
        if got:
            assert info.reason.endswith(f"bytes are in the file; its first {len(got)} messages, whole, kept")
        recover(cut, tmp_path / "fixed.mcap")
        assert list(read(tmp_path / "fixed.mcap")) == got and inspect(tmp_path / "fixed.mcap").complete
        kept.append(len(got))
    assert kept == sorted(kept) and kept[1] > 0 and kept[2] > len(full) / 2


def test_a_chunk_whose_length_runs_past_the_file_is_damage_the_whole_chunks_after_it_kept(tmp_path):
    """A damaged length looks like a cut: the salvage of a cut chunk took it for the file's last record and lost
    every whole chunk after it (3 messages kept of 41); the chunks after it are read on, as before the salvage."""
    path = write_demo(tmp_path / "demo.mcap", flush_interval_s=0, count=20)  # a chunk per message
    third = _index(path).summary.chunk_indexes[2]
    data = bytearray(path.read_bytes())
    struct.pack_into("<Q", data, third.chunk_start_offset + 1, 1 << 40)
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    info = inspect(damaged)
    assert info.message_count == len(list(read(path))) - 1 and "the whole chunks after it kept" in info.reason


def test_a_cut_chunk_whose_channel_no_record_gives_is_not_salvaged_and_reads(tmp_path):
    """The salvaged records of a cut chunk whose channel was in a skipped damaged part, with no footer to lend it:
    a traceback (McapError) from inspect, read and recover; the cut chunk is left out, as before."""
    from mcap.writer import CompressionType, Writer

    path = tmp_path / "foreign.mcap"
    with open(path, "wb") as file:
        writer = Writer(file, compression=CompressionType.NONE, chunk_size=50)
        writer.start(profile="", library="another")
        schema = writer.register_schema("Scalar", "jsonschema", b"{}")
        rare = writer.register_channel("rare", "json", schema)
        writer.add_message(rare, 0, b'{"value": 0}', 0)
        often = writer.register_channel("arm/cost", "json", schema)
        for i in range(1, 100):
            writer.add_message(often, i * 1000, b'{"value": %d}' % i, i * 1000)
        writer._Writer__chunk_size = 100_000  # the last chunk holds the rare channel's message again
        for i in range(100, 104):
            writer.add_message(often if i % 2 else rare, i * 1000, b'{"value": %d}' % i, i * 1000)
        writer.finish()
    chunks = _index(path).summary.chunk_indexes
    data = bytearray(path.read_bytes())
    data[chunks[0].chunk_start_offset + chunks[0].chunk_length - 5] ^= 0x55  # the chunk of the rare channel's record
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(bytes(data[: chunks[-1].chunk_start_offset + chunks[-1].chunk_length - 30]))
    info = inspect(cut)
    assert not info.complete and info.reason.endswith("bytes are in the file")
    assert recover(cut, tmp_path / "fixed.mcap").recovered == info.message_count


def test_a_damaged_chunk_under_an_intact_footer_is_found_not_trusted(tmp_path):
    """Bytes flipped on disk inside a chunk: the footer and summary still say the file is whole."""
    path = write_demo(tmp_path / "demo.mcap", flush_interval_s=0, count=60)  # a chunk per message
    full = list(read(path))
    tenth = _index(path).summary.chunk_indexes[10]  # the eleventh message's chunk
    data = bytearray(path.read_bytes())
    end = tenth.chunk_start_offset + tenth.chunk_length
    for offset in range(end - 24, end - 8):
        data[offset] ^= 0x55  # in the chunk's compressed records
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    info = inspect(damaged)  # the whole chunks after the damaged one are read on, and counted
    assert not info.complete and info.message_count == 120 and info.stopped_at == tenth.chunk_start_offset
    assert re.fullmatch(
        r"CHUNK record at byte \d+ is damaged \(.+\); 1 damaged part skipped \(%d bytes\), the "
        r"whole chunks after it kept" % (tenth.chunk_length + tenth.message_index_length),
        info.reason,
    )
    assert f"DAMAGED at byte {tenth.chunk_start_offset}" in str(info)
    got = []
    with pytest.raises(RecordingError, match=r"damaged.mcap: damaged after 10 messages .*`flow recover` saves"):
        got.extend(read(damaged))
    assert got == full[:10]
    assert recover(damaged, tmp_path / "fixed.mcap").recovered == 120
    assert list(read(tmp_path / "fixed.mcap")) == full[:10] + full[11:]  # all but the damaged chunk's message
    assert info.reason.startswith(damage(damaged)) and damage(path) is None
    with pytest.raises(RecordingError, match=r"damaged.mcap: CHUNK record at byte \d+ is damaged"):
        view(damaged, RerunConfig(path=str(tmp_path / "damaged.rrd")))  # Rerun's own reader would abort the process


def test_inspect_reports_channels_rates_and_time_range(tmp_path):
    path = write_demo(tmp_path / "demo.mcap")
    info = inspect(path)
    assert info.complete and info.compression == "zstd" and info.size == path.stat().st_size
    assert (info.start_ns, info.end_ns, info.message_count) == (0, 200_000_000, 201)
    by_key = {c.key: c for c in info.channels}
    assert by_key["arm/state"].count == 100 and by_key["arm/state"].rate_hz == pytest.approx(500.0)
    assert by_key["hand/pose"].rate_hz is None
    assert info.metadata == {"versions": versions_metadata()} and info.attachments == ["pipeline.yaml"]
    text = str(info)
    assert "complete" in text and "arm/state  JointState" in text and "500.0" in text
    assert "attachments: pipeline.yaml" in text and "metadata versions: flowcore=" in text


def test_missing_file_and_non_mcap_files_are_refused(tmp_path):
    with pytest.raises(RecordingError, match=r"nothing\.mcap: no such recording"):
        read(tmp_path / "nothing.mcap")
    (tmp_path / "notes.mcap").write_text("a: 1\n" * 20)
    with pytest.raises(
        RecordingError, match=r"notes\.mcap: not an MCAP file \(it does not start with the MCAP magic by"
    ):
        inspect(tmp_path / "notes.mcap")
    (tmp_path / "empty.mcap").write_bytes(b"")
    with pytest.raises(RecordingError, match=r"empty\.mcap: not an MCAP file \(empty\)"):
        channels(tmp_path / "empty.mcap")


def write_foreign(path, message_encoding, schema_name, schema_encoding, schema_data):
    """One file with a channel flowcore cannot read (/robot/odd) and one it can (/robot/cost)."""
    with open(path, "wb") as file:
        writer = Writer(file)
        writer.start()
        odd = writer.register_channel(
            "/robot/odd", message_encoding, writer.register_schema(schema_name, schema_encoding, schema_data)
        )
        scalar = writer.register_schema("Scalar", *messages.get("Scalar").mcap_schema())
        cost = writer.register_channel("/robot/cost", "json", scalar)
        writer.add_message(odd, 1, b"\x01\x02", 1)
        writer.add_message(cost, 2, b'{"value":1.0}', 2)
        writer.finish()
    return path


def changed_joint_state_schema() -> bytes:
    schema = json.loads(messages.get("JointState").mcap_schema()[1])
    del schema["properties"]["effort"]
    return json.dumps(schema).encode()


UNREADABLE = {  # (message encoding, schema name, schema encoding, schema data) -> what read() says
    ("protobuf", "robot.Odd", "protobuf", b""): "message encoding 'protobuf' is not supported; "
    "flowcore reads 'json' and 'npy' (its own recordings) and 'cdr' (ROS 2 bags)",
    ("json", "foxglove.PoseInFrame", "jsonschema", b"{}"): "schema 'foxglove.PoseInFrame' is not "
    "a flowcore message type; known: Event, Imu, JointState",
    ("json", "JointState", "jsonschema", changed_joint_state_schema()): "its JointState schema does "
    "not match flowcore's JointState (fields not in both: effort)",
    ("cdr", "std_msgs/msg/String", "ros2msg", b"string data"): "ROS 2 type 'std_msgs/msg/String' "
    "has no flowcore conversion; supported: sensor_msgs/JointState, sensor_msgs/Imu",
    ("cdr", "std_msgs/msg/String", "ros2idl", b""): "ROS 2 schema encoding 'ros2idl' is not supported; "
    "flowcore reads 'ros2msg'",
    ("json", "Scalar", "jsonschema", b'{"type": galse}'): "its Scalar schema is not JSON (Expecting value",
    ("json", "Scalar", "jsonschema", b"\xf3"): "its Scalar schema is not JSON ('utf-8' codec can't decode",
    ("json", "Scalar", "jsonschema", b"[1]"): "its Scalar schema is not a JSON object",
}


@pytest.mark.parametrize("channel, message", UNREADABLE.items())
def test_channels_flowcore_cannot_read_are_named(tmp_path, channel, message):
    path = write_foreign(tmp_path / "foreign.mcap", *channel)
    with pytest.raises(RecordingError) as refused:
        read(path)
    assert str(refused.value).startswith(f"{path}: channel /robot/odd: {message}")
    assert [m.key for m in read(path, keys=["robot/cost"])] == ["robot/cost"]  # the rest stays readable
    player = RecordingPlayer(path, keys=["robot/cost"], rate=None)  # and playable, its times from the first message
    assert [(key, time_ns) for _, key, _, time_ns in player] == [("robot/cost", 2)] and player.origin_ns == 1
    odd = {c.key: c for c in channels(path)}["robot/odd"]
    assert odd.type_name is None and odd.problem.startswith(message)
    assert "unreadable: " in str(inspect(path))


def test_a_key_keeps_one_message_type(tmp_path):
    with RecordingWriter(tmp_path / "types.mcap") as recording:
        recording.write("arm/state", "JointState", joint_state(0), time_ns=0)
        with pytest.raises(RecordingError, match="key 'arm/state' is recorded as JointState, not Pose"):
            recording.write("arm/state", "Pose", b"{}", time_ns=1)
        with pytest.raises(
            RecordingError, match="types.mcap: key 'odom': unknown message type 'Odometry'; known: Event"
        ):
            recording.write("odom", "Odometry", b"{}", time_ns=1)
    recording.close()  # a second close does nothing
    assert len(list(read(tmp_path / "types.mcap"))) == 1


def test_recover_refuses_to_overwrite_its_input(tmp_path):
    path = write_demo(tmp_path / "demo.mcap", count=2)
    with pytest.raises(RecordingError, match="is the recording it recovers .* never writes over its own input"):
        recover(path, path)


def test_recover_refuses_the_partial_file_of_a_recording_going_on(tmp_path):
    """flow recover of the RECORDING.partial a running recorder writes saved what was flushed so far and said to
    remove the partial: removed, the recorder's end failed and lost what came after; it is refused, and recovers
    once the recording is given up."""
    target = tmp_path / "live.mcap"
    writer = RecordingWriter(target, flush_interval_s=0)
    writer.write("arm/cost", "Scalar", messages.encode({"value": 1.0}), time_ns=1)
    writer.flush()
    partial = partial_of(target)
    with pytest.raises(RecordingError, match=r"live\.mcap\.partial: a command that runs is recording into it now"):
        recover(partial, tmp_path / "saved.mcap")
    assert not (tmp_path / "saved.mcap").exists()
    writer.close(complete=False)  # killed, as far as the file can tell: its lock let go, the partial kept
    assert recover(partial, tmp_path / "saved.mcap").recovered == 1


def damaged_copy(path: Path, at: int, value: bytes) -> Path:
    """A copy of the recording ``path`` with ``value`` written over its bytes from ``at``."""
    data = bytearray(path.read_bytes())
    data[at : at + len(value)] = value
    copy = path.with_name(f"damaged-{at}.mcap")
    copy.write_bytes(bytes(data))
    return copy


def test_damaged_lengths_and_offsets_are_damage_not_a_crash(tmp_path):
    """Found by tests/test_fuzz.py: a length or offset that the chunks' CRCs do not cover, damaged."""
    path = write_demo(tmp_path / "demo.mcap", flush_interval_s=0, count=20)  # a chunk per message
    first, third = _index(path).summary.chunk_indexes[0], _index(path).summary.chunk_indexes[2]
    records_length = third.chunk_start_offset + 9 + 8 + 8 + 8 + 4 + 4 + len("zstd")  # the chunk's own fields
    huge = damaged_copy(path, records_length, b"\xff" * 8)  # more bytes than an index can hold
    info = inspect(huge)  # the chunks after the third are read on
    assert not info.complete and info.message_count == 40 and info.stopped_at == third.chunk_start_offset
    with pytest.raises(RecordingError, match=r"damaged after 2 messages .*`flow recover` saves"):
        list(read(huge))
    index = path.read_bytes().find(
        struct.pack("<QQQ", first.message_start_time, first.message_end_time, first.chunk_start_offset),
        first.chunk_length,
    )
    far = damaged_copy(path, index + 16, struct.pack("<Q", 1 << 63))  # the summary's offset of the first chunk
    assert damage(far).startswith("CHUNK record at byte 9223372036854775808 is damaged")
    with pytest.raises(RecordingError, match="CHUNK record at byte 9223372036854775808 is damaged"):
        view(far, RerunConfig(path=str(tmp_path / "far.rrd")))
    assert inspect(far).complete  # the scan reads the data section, whole; recover rebuilds the summary it trusts
    assert recover(far, tmp_path / "near.mcap").recovered == 41 and list(read(tmp_path / "near.mcap")) == list(
        read(path)
    )
    header_end = len(MAGIC) + 9 + struct.unpack_from("<Q", path.read_bytes(), len(MAGIC) + 1)[0]  # attachments next
    attachment_length = header_end + 9 + 8 + 8 + 4 + len("pipeline.yaml") + 4 + len("application/yaml")
    huge_attachment = damaged_copy(path, attachment_length, struct.pack("<Q", 10 << 56))  # more than memory holds
    with pytest.raises(RecordingError, match=r"damaged-\d+.mcap: cannot read its attachments: MemoryError"):
        attachment(huge_attachment, "pipeline.yaml")
    header_library = len(MAGIC) + 9 + 4  # the header record: opcode, length, profile (empty), library
    long_library = damaged_copy(path, header_library, struct.pack("<I", 3584))  # a string past its record
    assert inspect(long_library).reason.startswith(
        "HEADER record at byte 8 is damaged (a field of 3584 bytes runs past the end of its record)"
    )
    assert recover(long_library, tmp_path / "fixed.mcap").recovered == 0  # nothing is before the damage
    assert inspect(tmp_path / "fixed.mcap").complete and list(read(tmp_path / "fixed.mcap")) == []


def test_a_summary_rerun_cannot_read_is_refused_by_flow_view_in_our_words(tmp_path):
    """Found by tests/test_fuzz.py: the first summary record's opcode damaged; flowcore's reader skips it, Rerun's
    reader raises."""
    path = write_demo(tmp_path / "demo.mcap", count=5)
    data = path.read_bytes()
    summary_start = struct.unpack_from("<Q", data, len(data) - len(MAGIC) - 20)[0]
    damaged = damaged_copy(path, summary_start, b"\xff")
    with pytest.raises(
        RecordingError,
        match=r"damaged-\d+.mcap: Rerun's MCAP reader: Failed to read MCAP summary.*"
        r"`flow recover` saves",
    ):
        view(damaged, RerunConfig(path=str(tmp_path / "damaged.rrd")))


def test_a_chunk_whose_records_are_not_the_size_it_announces_is_damaged(tmp_path):
    """Found by tests/test_fuzz.py: the size lies outside the CRC, and Rerun's reader looped for ever on it."""
    path = write_demo(tmp_path / "demo.mcap", flush_interval_s=0, count=20)  # a chunk per message
    third = _index(path).summary.chunk_indexes[2]
    uncompressed_size = third.chunk_start_offset + 9 + 8 + 8  # after the opcode, length and the two times
    size = struct.unpack_from("<Q", path.read_bytes(), uncompressed_size)[0]
    damaged = damaged_copy(path, uncompressed_size, struct.pack("<Q", size + 4))
    info = inspect(damaged)
    assert not info.complete and info.message_count == 40
    assert info.reason.startswith(
        f"CHUNK record at byte {third.chunk_start_offset} is damaged (its records are "
        f"{size} bytes, not the {size + 4} it announces)"
    ) and info.reason.startswith(damage(damaged))
    with pytest.raises(RecordingError, match="its records are"):
        view(damaged, RerunConfig(path=str(tmp_path / "damaged.rrd")))
    assert not (tmp_path / "damaged.rrd").exists()


def test_a_summary_record_in_the_data_section_is_damage(tmp_path):
    """Found by tests/test_fuzz.py: an attachment's opcode turned into a chunk index's; kept as it was, it made
    what recover wrote unreadable."""
    path = write_demo(tmp_path / "demo.mcap", count=5)
    header_end = len(MAGIC) + 9 + struct.unpack_from("<Q", path.read_bytes(), len(MAGIC) + 1)[0]  # the attachment
    damaged = damaged_copy(path, header_end, bytes([0x08]))
    assert inspect(damaged).reason.startswith(
        f"CHUNK_INDEX record at byte {header_end} is damaged (a CHUNK_INDEX "
        f"record in the data section, where none belongs); 1 damaged part"
    )
    recover(damaged, tmp_path / "fixed.mcap")  # the attachment is lost, the chunks after it are kept
    fixed = inspect(tmp_path / "fixed.mcap")
    assert fixed.complete and fixed.attachments == [] and list(read(tmp_path / "fixed.mcap")) == list(read(path))


@pytest.mark.parametrize("damage_at", ["records", "length"])
def test_recover_keeps_the_whole_chunks_after_a_damaged_one(tmp_path, damage_at):
    """A chunk damaged in a file also cut short (no footer, no summary to trust): its records' bytes flipped, or
    its own length made shorter, so the walk lands inside it. The walk reads on at the next whole chunk, and what
    recover writes holds every message of the whole chunks before the cut but the damaged one's (before, it
    stopped at the damage: 10 messages)."""
    path = write_demo(tmp_path / "demo.mcap", flush_interval_s=0, count=60)  # a chunk per message
    full, chunks = list(read(path)), _index(path).summary.chunk_indexes
    tenth = chunks[10]
    data = bytearray(path.read_bytes())
    if damage_at == "records":
        end = tenth.chunk_start_offset + tenth.chunk_length
        for offset in range(end - 24, end - 8):
            data[offset] ^= 0x55
    else:
        struct.pack_into("<Q", data, tenth.chunk_start_offset + 1, tenth.chunk_length - 9 - 40)
    cut = (chunks[90].chunk_start_offset + chunks[91].chunk_start_offset) // 2  # inside the 91st chunk
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data[:cut]))
    info = inspect(damaged)
    assert not info.complete and info.stopped_at == tenth.chunk_start_offset and info.skipped > 0
    assert info.reason.startswith(f"CHUNK record at byte {tenth.chunk_start_offset} is ")
    assert "1 damaged part skipped" in info.reason and " record at byte " in info.reason.split("kept; ")[1]
    saved = recover(damaged, tmp_path / "fixed.mcap")
    kept = full[:10] + full[11:90]
    assert saved.recovered == len(kept) == info.message_count == 89
    fixed = inspect(tmp_path / "fixed.mcap")
    assert fixed.complete and fixed.attachments == ["pipeline.yaml"] and "versions" in fixed.metadata
    assert list(read(tmp_path / "fixed.mcap")) == kept
    with open(tmp_path / "fixed.mcap", "rb") as file:  # other tools read it whole too
        assert [message.log_time for _, _, message in make_reader(file).iter_messages()] == [m.time_ns for m in kept]


@pytest.mark.parametrize("footer", [True, False])
def test_a_channel_whose_record_was_in_a_damaged_chunk_is_lent_by_the_files_summary(tmp_path, footer):
    """The second chunk holds arm/cost's schema and channel records and its first message. Damaged, the file's own
    summary (when the file ends with one) still names the channel, and recover keeps arm/cost's later messages; in
    a file cut short, which has no summary, the chunks of arm/cost's messages cannot be read and are skipped too."""
    path = write_demo(tmp_path / "demo.mcap", flush_interval_s=0, count=30)  # a chunk per message
    full, chunks = list(read(path)), _index(path).summary.chunk_indexes
    data = bytearray(path.read_bytes())
    end = chunks[1].chunk_start_offset + chunks[1].chunk_length
    for offset in range(end - 24, end - 8):
        data[offset] ^= 0x55
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data) if footer else bytes(data[: chunks[-1].chunk_start_offset]))
    saved = recover(damaged, tmp_path / "fixed.mcap")
    kept = [m for i, m in enumerate(full) if i != 1 and (footer or m.key == "arm/state")]  # (the pose: cut)
    assert list(read(tmp_path / "fixed.mcap")) == kept and saved.recovered == len(kept)
    assert inspect(tmp_path / "fixed.mcap").complete
