"""Fuzzed input: every broken pipeline, recording or sample ends in a clear error or a counted invalid sample.

Hypothesis generates and mutates pipeline YAML (from the files in pipelines/ and from scratch), the bytes of real
recordings (cut, bit-flipped, overwritten) and the payloads and attachments of samples put on a running operator's
input. Each case must end in the project's own error with a message, a valid result, or a sample counted invalid:
never another exception, a traceback or a hang, and nothing written beside the output asked for.

The ``ci`` hypothesis profile (tests/conftest.py, the default) runs a bounded, fixed set of examples;
``python -m pytest -m fuzz tests/test_fuzz.py --hypothesis-profile long --timeout 1800`` runs many random ones
(the timeout: a hang is a failure too).
"""

from __future__ import annotations

import contextlib
import io
import shutil
import tempfile
import threading
from pathlib import Path

import numpy as np
import orjson
import pytest
import yaml
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_cli import flow
from test_interop import fed_by_a_plain_publisher, plain_session

from conftest import load_text, meeting_at, run_groups, wait_for
from flowcore import cli, messages, pipeline, recording, registry
from flowcore.runtime import Runtime
from flowcore.wire import DATA, END, HEADER, HEADER_SIZE, WATERMARK
from operators.replay import ReplayOperator, ReplayParams

pytestmark = pytest.mark.fuzz

ROOT = Path(__file__).resolve().parent.parent
FUZZED = "fuzzed.yaml"  # the file name the fuzzed pipelines are validated under


def examples(fraction: float) -> settings:
    """The loaded profile's settings with ``fraction`` of its examples, for a test whose example costs more."""
    return settings(
        max_examples=max(5, int(settings.default.max_examples * fraction)),
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )


# ---------------------------------------------------------------------------------------------------- mutations


@st.composite
def edited(draw, original, pieces: st.SearchStrategy, edits: int = 4):
    """``original`` (a str, bytes or list) after 1 to ``edits`` random edits: cut at a point, a span deleted,
    duplicated, or overwritten with or preceded by a drawn piece."""
    value = original
    for _ in range(draw(st.integers(1, edits))):
        start = draw(st.integers(0, len(value)))
        end = draw(st.integers(start, min(len(value), start + 64)))
        kind = draw(st.sampled_from(["cut", "delete", "duplicate", "overwrite", "insert"]))
        if kind == "cut":
            value = value[:start]
        elif kind == "delete":
            value = value[:start] + value[end:]
        elif kind == "duplicate":
            value = value[:end] + value[start:end] + value[end:]
        else:
            value = value[:start] + draw(pieces) + value[end if kind == "overwrite" else start :]
    return value


@st.composite
def bit_flips(draw, original: bytes) -> bytes:
    """``original`` with 1 to 8 bits flipped."""
    data = bytearray(original)
    for position in draw(st.lists(st.integers(0, len(data) - 1), min_size=1, max_size=8)):
        data[position] ^= 1 << draw(st.integers(0, 7))
    return bytes(data)


# ---------------------------------------------------------------------------------------------------- pipelines


def shipped_pipelines() -> list[str]:
    """The pipelines in pipelines/, their recordings named by absolute path (the tests run from anywhere)."""
    return [
        path.read_text().replace("recordings/", f"{ROOT}/recordings/")
        for path in sorted((ROOT / "pipelines").glob("*.yaml"))
    ]


PIPELINES = shipped_pipelines()
LINES = sorted({line for text in PIPELINES for line in text.splitlines()})
YAML_TEXT = st.text(alphabet=":-[]{}&*!|>'\"#%@`,?~. \n\t\\0123456789abxyz", max_size=12)
KEYS = st.sampled_from(["s", "x", "a/b", "a//b", "/a", "*", "a/**", "$*", "@flowcore/x", ""]) | st.text(max_size=6)
VALUES = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=12) | KEYS,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12,
)
MUTATED_PIPELINES = st.sampled_from(PIPELINES).flatmap(
    lambda text: (
        edited(text, YAML_TEXT) | edited(text.splitlines(), st.lists(st.sampled_from(LINES), max_size=3)).map("\n".join)
    )
)


def maybe(draw, section: dict, field: str, values: st.SearchStrategy) -> None:
    """Set ``section[field]`` to a drawn value, or leave it out."""
    if draw(st.booleans()):
        section[field] = draw(values)


@st.composite
def pipeline_documents(draw) -> dict:
    """A pipeline as a mapping, from the schema's own fields, operator types and parameters with random values."""
    operators = []
    for index in range(draw(st.integers(0, 4))):
        type_name = draw(st.sampled_from([*registry.names(), "nonesuch"]))
        params = [] if type_name == "nonesuch" else list(registry.resolve(type_name).Params.model_fields)
        operator = {"name": draw(st.sampled_from([f"op{index}", "op0", "bad name"])), "type": type_name}
        maybe(draw, operator, "params", st.dictionaries(st.sampled_from([*params, "nonesuch"]), VALUES, max_size=3))
        for field in ("inputs", "outputs"):
            maybe(
                draw,
                operator,
                field,
                st.dictionaries(
                    st.sampled_from(["in", "out", "a", "state", "command"]),
                    KEYS | st.fixed_dictionaries({"key": KEYS}, optional={"feedback": VALUES}),
                    max_size=3,
                ),
            )
        for field, values in (
            ("group", KEYS),
            ("order", st.sampled_from(["event_time", "arrival"]) | VALUES),
            ("on_error", st.sampled_from(["stop", "skip", "restart"]) | VALUES),
            ("max_restarts", VALUES),
            ("cpu", st.integers(-1, 3) | VALUES),
            ("queue", st.dictionaries(st.sampled_from(["size", "max_bytes", "policy"]), VALUES)),
        ):
            maybe(draw, operator, field, values)
        operators.append(operator)
    document = {"name": draw(st.sampled_from(["fuzzed", "bad name"]) | VALUES), "operators": operators}
    for field, values in (
        ("namespace", KEYS),
        ("external", st.dictionaries(KEYS, st.sampled_from(messages.names()) | VALUES, max_size=2)),
        (
            "record",
            st.fixed_dictionaries({}, optional={"path": st.text(max_size=8), "keys": st.lists(KEYS, max_size=2)}),
        ),
        (
            "rerun",
            st.dictionaries(st.sampled_from(["mode", "path", "robots", "blueprint", "keys"]), VALUES, max_size=3),
        ),
        ("description", VALUES),
        ("nonesuch", VALUES),
    ):
        maybe(draw, document, field, values)
    return document


def validated_or_refused(text: str) -> None:
    """Validating ``text`` gives a pipeline, or a PipelineError whose every problem has a message in the file."""
    try:
        pipeline.loads(text, FUZZED)
    except pipeline.PipelineError as error:
        assert error.problems and all(problem.file == FUZZED and problem.message for problem in error.problems)


@given(MUTATED_PIPELINES)
def test_a_mutated_shipped_pipeline_validates_or_is_refused(text):
    validated_or_refused(text)


@given(pipeline_documents())
def test_a_generated_pipeline_validates_or_is_refused(document):
    validated_or_refused(yaml.safe_dump(document, allow_unicode=True))


@given(st.text() | YAML_TEXT | st.lists(YAML_TEXT, max_size=20).map("".join))
def test_random_text_is_refused_as_a_pipeline(text):
    validated_or_refused(text)


def test_flow_validate_refuses_a_broken_pipeline_without_a_traceback(tmp_path):
    broken = tmp_path / "broken.yaml"
    broken.write_text(PIPELINES[0].replace("operators:", "operators: [[[", 1))
    result = flow("validate", str(broken))
    assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr
    assert f"{broken}:" in result.stderr and "nothing was started" in result.stderr


# ---------------------------------------------------------------------------------------------------- recordings

RECORDED = """
name: fuzzed
namespace: {namespace}
record: {{path: '{path}'}}
rerun: {{path: '{rrd}', blueprint: {{up: "+z"}}}}
operators:
  - {{name: cost, type: generator, params: {{message: Scalar, count: 40}}, outputs: {{out: arm/cost}}}}
  - {{name: joints, type: generator, params: {{message: JointState, channels: 3, count: 40}}, outputs: {{out: arm/joints}}}}
  - {{name: depth, type: generator, params: {{message: Tensor, channels: 4, count: 8}}, outputs: {{out: cam/depth}}}}
"""


@pytest.fixture(scope="module")
def recordings(tmp_path_factory) -> list[bytes]:
    """The bytes of two real recordings: one a pipeline run recorded (Scalar, JointState and Tensor keys, the
    pipeline with a rerun: section attached), one written with a chunk every 10 messages."""
    folder = tmp_path_factory.mktemp("recordings")
    run = folder / "run.mcap"
    pipe = load_text(folder, RECORDED.format(namespace=f"fuzz{id(folder)}", path=run, rrd=folder / "run.rrd"))
    assert Runtime(pipe, log=lambda line: None).run() == 0
    chunked = folder / "chunked.mcap"
    with recording.RecordingWriter(
        chunked, attachments={"notes.txt": b"fuzzed"}, metadata={"versions": recording.versions_metadata()}
    ) as writer:
        for index in range(60):
            writer.write("arm/cost", "Scalar", b'{"value":%d}' % index, index * 10_000_000)
            writer.write("arm/pose", "Vector", b'{"values":[%d,1.5]}' % index, index * 10_000_000 + 1)
            if index % 10 == 9:
                writer.flush()
    return [run.read_bytes(), chunked.read_bytes()]


@st.composite
def broken_recordings(draw, originals: list[bytes]) -> bytes:
    """A recording cut, bit-flipped or overwritten, or random bytes (with the MCAP magic or without)."""
    original = draw(st.sampled_from(originals))
    return draw(
        st.one_of(
            st.integers(0, len(original)).map(lambda end: original[:end]),
            bit_flips(original),
            edited(original, st.binary(max_size=16)),
            st.binary(max_size=64).map(lambda tail: recording.MAGIC + tail),
            st.binary(max_size=64),
        )
    )


@pytest.fixture(scope="module")
def workplace(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzzed")


@contextlib.contextmanager
def only_writing(workplace: Path, data: bytes, *outputs: str):
    """A folder of its own holding ``data`` as broken.mcap, for one example: yields (the file, the paths of
    ``outputs`` in it); afterwards the folder holds nothing but the file and those outputs."""
    folder = Path(tempfile.mkdtemp(dir=workplace))
    try:
        (folder / "broken.mcap").write_bytes(data)
        before = {path.name for path in folder.iterdir()}
        yield folder / "broken.mcap", [folder / name for name in outputs]
        left = {path.name for path in folder.iterdir()} - before - set(outputs)
        assert not left, f"written beside the output: {sorted(left)}"
    finally:
        shutil.rmtree(folder)


HUNG_S = 60.0  # a call on one broken file that takes longer has hung: the slowest take about a second


def finished(call):
    """What ``call()`` returns (or raises), run on a thread of its own; one still running after HUNG_S fails the
    example, which hypothesis then shows, where the test's own timeout would show no example."""
    outcome: list = []

    def run() -> None:
        try:
            outcome.append((call(), None))
        except BaseException as error:  # raised again in the test's thread
            outcome.append((None, error))

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(HUNG_S)
    assert outcome, f"hung: still running after {HUNG_S} s"
    result, error = outcome[0]
    if error is not None:
        raise error
    return result


def flow_in_process(*args: str) -> tuple[int, str, str]:
    """``flow ARGS`` in this process: (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = finished(lambda: cli.main(list(args)))
    return code, out.getvalue(), err.getvalue()


def clear_exit(code: int, stderr: str, allowed: tuple[int, ...] = (0, 2)) -> None:
    """The command exited with an allowed code; one that failed said why."""
    assert code in allowed, (code, stderr)
    assert code == 0 or stderr.strip(), "it failed without a word"


@pytest.mark.parametrize("command", ["inspect", "recover", "view"])
def test_a_broken_recording_gets_a_clear_answer_from_flow(recordings, workplace, command):
    outputs = {"inspect": (), "recover": ("recovered.mcap",), "view": ("views.rrd",)}[command]
    flags = {"view": ("-o",)}.get(command, ())

    @examples(0.5 if command == "view" else 1)
    @given(broken_recordings(recordings))
    def check(data):
        with only_writing(workplace, data, *outputs) as (broken, written):
            code, stdout, stderr = flow_in_process(command, str(broken), *flags, *map(str, written))
            if command == "inspect" and code == 1:  # cut or damaged, and it says where in its table
                assert "INCOMPLETE: cut at byte" in stdout or "DAMAGED at byte" in stdout, stdout
            else:
                clear_exit(code, stderr)
            if command == "recover" and code == 0:
                recovered_reads_whole(written[0])

    check()


def recovered_reads_whole(path: Path) -> None:
    """What `flow recover` wrote is a complete recording that reads to its end (or refuses a channel it
    cannot decode, with its name) and holds the messages it counts."""
    info = recording.inspect(path)
    assert info.complete, info
    try:
        assert sum(1 for _ in recording.read(path)) == info.message_count
    except recording.RecordingError as error:
        assert "channel" in str(error), error


def test_replay_plays_a_broken_recording_or_refuses_it(recordings, workplace):
    @examples(1)
    @given(broken_recordings(recordings))
    def check(data):
        with only_writing(workplace, data) as (broken, _):
            played: list[tuple[str, bytes]] = []
            try:
                params = ReplayParams(path=str(broken), rate="max")
                _, types = ReplayOperator.ports(params)
                replay = ReplayOperator(params, emit=lambda port, payload, time_ns: played.append((port, payload)))
                replay.setup()
                finished(replay.run)
            except recording.RecordingError as error:
                assert str(broken) in str(error), error
            for port, payload in played:  # a consumer counts what does not decode as invalid
                try:
                    messages.get(types[port]).read(payload)
                except ValueError:
                    pass

    check()


def damaged_chunk(recordings: list[bytes], folder: Path) -> Path:
    """The chunked recording with a byte flipped inside a chunk, whose CRC no longer matches."""
    data = bytearray(recordings[1])
    data[len(data) // 3] ^= 0xFF
    damaged = folder / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    return damaged


def refused_cleanly(*args: str) -> None:
    """The real `flow ARGS` process exits nonzero saying why, without a traceback."""
    result = flow(*args)
    assert result.returncode != 0 and result.stderr.strip(), (args, result.returncode, result.stderr)
    assert "Traceback" not in result.stderr, (args, result.stderr)


def test_the_real_commands_refuse_a_damaged_recording_cleanly(recordings, tmp_path):
    damaged = damaged_chunk(recordings, tmp_path)
    (tmp_path / "notes.txt").write_bytes(b"not a recording")
    refused_cleanly("view", str(damaged), "-o", str(tmp_path / "views.rrd"))
    refused_cleanly("inspect", str(tmp_path / "notes.txt"))
    assert sorted(path.name for path in tmp_path.iterdir()) == ["damaged.mcap", "notes.txt"]


def test_flow_replay_of_a_recording_damaged_midway_stops_without_a_traceback(recordings, tmp_path):
    refused_cleanly("replay", str(damaged_chunk(recordings, tmp_path)), "--rate", "max", "--quiet")


def test_flow_view_of_a_recording_whose_attached_pipeline_nests_deep_refuses_or_shows_it(tmp_path):
    with recording.RecordingWriter(
        tmp_path / "deep.mcap", attachments={"pipeline.yaml": b"rerun: " + b"[" * 5000 + b"]" * 5000}
    ) as writer:
        writer.write("arm/cost", "Scalar", b'{"value":1}', 1)
    clear_exit(*flow_in_process("view", str(tmp_path / "deep.mcap"), "-o", str(tmp_path / "deep.rrd"))[::2])


# ---------------------------------------------------------------------------------------------------- payloads


def valid_payloads() -> list[tuple[str, bytes]]:
    tensor = messages.get("Tensor").encode(np.arange(6, dtype=np.float32).reshape(2, 3))
    return [
        ("Scalar", b'{"value":1.5}'),
        ("Vector", b'{"values":[1.0,2.0],"name":["a","b"]}'),
        ("JointState", b'{"name":["a1"],"position":[0.1],"velocity":[0.0]}'),
        ("Pose", b'{"position":{"x":0,"y":0,"z":1},"orientation":{"x":0,"y":0,"z":0,"w":1}}'),
        ("Event", b'{"kind":"drift","data":{"n":[1,2]}}'),
        ("Tensor", tensor),
    ]


PAYLOADS = valid_payloads()


@given(
    st.sampled_from(PAYLOADS).flatmap(
        lambda typed: st.tuples(
            st.just(typed[0]),
            st.one_of(edited(typed[1], st.binary(max_size=8)), bit_flips(typed[1]), st.binary(max_size=64)),
        )
    )
)
def test_a_mutated_payload_decodes_or_is_invalid(typed):
    """What an input's reader does with each received payload: a value, or a ValueError it counts as invalid."""
    type_name, payload = typed
    message_type = messages.get(type_name)
    try:
        data = message_type.read(payload)
    except ValueError as error:
        assert message_type.why(error)
    else:
        messages.text(data)


# ---------------------------------------------------------------------------------------------------- a live input


def headers(draw_kind: st.SearchStrategy) -> st.SearchStrategy:
    return st.builds(
        HEADER.pack,
        draw_kind,
        st.integers(-(1 << 63), (1 << 63) - 1),
        st.integers(0, (1 << 64) - 1),
        st.integers(-(1 << 63), (1 << 63) - 1),
    )


ATTACHMENTS = st.one_of(
    st.none(),
    st.binary(max_size=64).filter(lambda attachment: len(attachment) != HEADER_SIZE),  # a client's own: no header
    headers(st.sampled_from([DATA, WATERMARK]) | st.integers(END + 1, 255)),
)  # an end ends the input: not fuzzed
SCALAR = messages.get("Scalar")


def counted_invalid(payload: bytes, attachment: bytes | None) -> bool:
    """Whether the input counts the sample invalid: data (a header's or a plain client's) that is not a Scalar, a
    header of a kind flowcore does not know, or one with a sequence number no producer gives (2**63 or more)."""
    ours = attachment is not None and len(attachment) == HEADER_SIZE
    kind, _, seq, _ = HEADER.unpack(attachment) if ours else (DATA, 0, 0, 0)
    if seq >= 1 << 63:
        return True
    if kind == WATERMARK:
        return False
    if kind != DATA:
        return True
    try:
        SCALAR.read(payload)
    except ValueError:
        return True
    return False


def test_random_samples_on_a_running_operators_input_are_counted_invalid(tmp_path, namespace):
    """A real run, its sink on an external key: each example's samples, put by a plain Zenoh session, then a good
    one that the sink must see; the run goes on through every example and ends normally at an end of stream."""
    with fed_by_a_plain_publisher(  # a publisher that waits rather than drops when Zenoh's queue is full
        tmp_path, namespace, congestion_control=zenoh.CongestionControl.BLOCK
    ) as (publisher, runtime, sink, lines):
        good = [0]

        @examples(1)
        @given(
            st.lists(
                st.tuples(
                    st.binary(max_size=64) | st.sampled_from([p for _, p in PAYLOADS]),
                    ATTACHMENTS,
                    st.sampled_from(
                        [
                            "application/json;Scalar",
                            "application/x-npy;Tensor",
                            "text/plain",
                            "application/json;Nonesuch",
                        ]
                    ),
                ),
                min_size=1,
                max_size=8,
            )
        )
        def check(samples):
            invalid = sink.stats.invalid
            for payload, attachment, encoding in samples:
                publisher.put(payload, attachment=attachment, encoding=encoding)
            good[0] += 1
            publisher.put(orjson.dumps({"value": good[0]}))
            assert wait_for(lambda: sink.operator.seen and sink.operator.seen[-1][2] == {"value": good[0]}, 20), lines[
                -3:
            ]
            assert sink.stats.invalid - invalid == sum(counted_invalid(p, a) for p, a, _ in samples), lines[-3:]

        check()
        publisher.put(b"", attachment=HEADER.pack(END, 0, 0, 0))
        assert wait_for(runtime.stop_event.is_set), "the run did not end at the end of stream"
        assert sink.operator.ended and runtime.interrupted is None and not runtime.faults, lines  # exit code 0
        assert f" {sink.stats.invalid} " in runtime.summary().splitlines()[1]


def test_a_foreign_header_on_a_key_another_group_publishes_is_counted_not_fatal(tmp_path, namespace, router):
    pipe = load_text(
        tmp_path,
        f"""
name: split
namespace: {namespace}
{meeting_at(router)}
operators:
  - {{name: source, type: generator, group: a, params: {{message: Scalar, count: 200, rate_hz: 100, realtime: true}},
     outputs: {{out: x}}}}
  - {{name: sink, type: test_collect, group: b, inputs: {{a: x}}}}
""",
    )
    groups = Runtime(pipe, ["a"], log=lambda line: None), Runtime(pipe, ["b"], log=lambda line: None)
    codes: list[int] = []
    thread = threading.Thread(target=lambda: codes.extend(run_groups(*groups, seconds=30, hung="the groups hung")))
    thread.start()
    sink = groups[1].runners[0]
    assert wait_for(lambda: sink.stats.received > 5, 20)
    with plain_session(router) as outside:
        publisher = outside.declare_publisher(f"{namespace}/x")
        assert wait_for(lambda: publisher.matching_status.matching)  # else the put may reach nobody
        publisher.put(b'{"value": 1.0}', attachment=HEADER.pack(DATA, 5, (1 << 64) - 1, 5))
        assert wait_for(lambda: sink.stats.invalid or not thread.is_alive(), 20)
    thread.join(40)
    assert codes == [0, 0] and sink.stats.invalid == 1 and sink.stats.dropped == 0
