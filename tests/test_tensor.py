"""The Tensor message type: arrays as .npy bytes, through a real pipeline, into MCAP and into Rerun."""

from __future__ import annotations

import io
import threading

import numpy as np
import pytest
import zenoh
from mcap.reader import make_reader
from rerun.chunk import RrdReader
from test_interop import free_endpoint, plain_session
from test_rerun import blueprint_views

from conftest import load_text, run, wait_for
from flowcore import messages, recording
from flowcore.runtime import Runtime
from flowcore.viewer import RerunConfig
from flowcore.viewer.convert import view

TENSOR = messages.get("Tensor")


@pytest.mark.parametrize(
    "array",
    [
        np.arange(12, dtype=np.float64).reshape(3, 4),
        np.asfortranarray(np.arange(12, dtype=np.int16).reshape(3, 4)),
        np.array([[True, False]]),
        np.array(2.5, dtype=np.float32),
        np.zeros((0, 3), dtype=np.uint8),
        np.array([np.nan, np.inf, 1.0]),  # kept: a depth camera marks pixels without a return so
        np.arange(4, dtype=">u4"),
    ],
)
def test_arrays_come_back_as_they_went(array):
    back = TENSOR.decode(TENSOR.encode(array))
    assert back.dtype == array.dtype and back.shape == array.shape
    np.testing.assert_array_equal(back, array)
    assert not back.flags.writeable  # a view of the received bytes


def npy(header: bytes) -> bytes:
    """A version 1.0 .npy preamble around ``header``."""
    return b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header


@pytest.mark.parametrize(
    "payload, reason",
    [
        (b'{"values": [1, 2]}', "not an .npy array"),
        (b"\x93NUMPY\x02\x00" + TENSOR.encode(np.zeros(2))[8:], "not an .npy array (flowcore reads .npy version 1.0)"),
        (TENSOR.encode(np.zeros(3))[:-1], "its header announces 24 bytes of float64 data, 23 follow"),
        (TENSOR.encode(np.zeros(3)) + b"x", "its header announces 24 bytes of float64 data, 25 follow"),
        (
            npy(b"{'descr': '|O', 'fortran_order': False, 'shape': (1,), }\n") + bytes(8),
            "dtype object is not a number or bool type",
        ),
        (
            npy(b"{'descr': [('a', '<f8')], 'fortran_order': False, 'shape': (1,), }\n") + bytes(8),
            "dtype [('a', '<f8')] is not a number or bool type",
        ),
        (
            npy(b"{'descr': '<U3', 'fortran_order': False, 'shape': (1,), }\n") + bytes(12),
            "dtype <U3 is not a number or bool type",
        ),
        (
            npy(b"{'descr': '<f4', 'fortran_order': False, 'shape': (-2, -3), }\n")
            + bytes(24),  # NumPy's reader takes it
            "its shape (-2, -3) is not whole numbers of at least 0",
        ),
        (
            npy(b"{'descr': '<f4', 'fortran_order': False, 'shape': (True,), }\n") + bytes(4),
            "its shape (True,) is not whole numbers of at least 0",
        ),
        (
            npy(b"{'descr': '<f4', 'fortran_order': False, 'shape': (9223372036854775811, 2), }\n") + bytes(24),
            "its header announces 73786976294838206488 bytes of float32 data, 24 follow",
        ),  # NumPy's product wraps to 6
        (
            npy(b"{'descr': '<f4', 'fortran_order':(False, 'shape': (1,), }\n")
            + bytes(4),  # found by tests/test_fuzz.py:
            "not an .npy array (('EOF in multi-line statement'",
        ),  # NumPy's reader lets tokenize's error out
    ],
)
def test_what_is_not_a_numeric_npy_array_is_refused_saying_why(payload, reason):
    with pytest.raises(messages.InvalidPayload) as error:
        TENSOR.decode(payload)
    assert str(error.value).startswith(f"not a valid Tensor: {reason}")


@pytest.mark.parametrize("data, dtype", [(np.array(["a", "b"]), "<U1"), ([{"x": 1}], "object")])
def test_an_operator_cannot_emit_what_is_not_numbers(data, dtype):
    with pytest.raises(messages.InvalidPayload, match=f"dtype {dtype} is not a number or bool type"):
        TENSOR.encode(data)


def test_tensors_flow_between_operators_into_mcap_and_rerun(tmp_path, namespace):
    """A generator's 1000-channel tensors go through a map (gain 2) to a collector; a plain Zenoh client sees
    them with their encoding; the recording holds them as npy messages; the live views and ``flow view`` show
    each one as a Rerun Tensor."""
    mcap, rrd, endpoint = tmp_path / "run.mcap", tmp_path / "live.rrd", free_endpoint()
    pipe = load_text(
        tmp_path,
        f"""
name: tensors
namespace: {namespace}
zenoh: {{listen: {{endpoints: ['{endpoint}']}}}}
record: {{path: '{mcap}'}}
operators:
  - {{name: gen, type: generator, params: {{message: Tensor, channels: 1000, count: 20, waveform: ramp}}, outputs: {{out: raw}}}}
  - {{name: double, type: map, params: {{message: Tensor, gain: 2.0}}, inputs: {{in: raw}}, outputs: {{out: doubled}}}}
  - {{name: sink, type: test_collect, inputs: {{a: doubled}}}}
""",
    )
    runtime = Runtime(pipe, log=lambda line: None, rerun=("save", str(rrd)))
    outside = plain_session(endpoint)  # the pipeline's own listener: no other run's process in between
    seen: list[tuple[str, bytes]] = []
    lock = threading.Lock()

    def keep(sample: zenoh.Sample) -> None:
        with lock:
            seen.append((str(sample.encoding), sample.payload.to_bytes()))

    subscriber = outside.declare_subscriber(f"{namespace}/doubled", keep)
    assert wait_for(lambda: runtime.runners[1].outputs.outputs["out"].publisher.matching_status.matching, 30)
    assert runtime.run() == 0
    assert wait_for(lambda: len(seen) >= 21, 30)  # 20 samples and the end of stream
    subscriber.undeclare()
    outside.close()

    ramp = np.arange(20) / 19
    collected = next(r.operator for r in runtime.runners if r.name == "sink").seen
    assert [time_ns for _, time_ns, _ in collected] == [round(i * 1e7) for i in range(20)]
    for (_, _, array), value in zip(collected, ramp):
        assert array.shape == (1000,) and array.dtype == np.float64
        np.testing.assert_allclose(array, 2 * value)
    encoding, payload = seen[1]
    assert encoding == "application/x-npy;Tensor"
    np.testing.assert_allclose(np.load(io.BytesIO(payload)), 2 * ramp[1])  # any NumPy reads it

    with open(mcap, "rb") as stream:
        summary = make_reader(stream).get_summary()
    channels = {channel.topic: channel for channel in summary.channels.values()}
    assert channels[f"/{namespace}/doubled"].message_encoding == "npy"
    assert channels[f"/{namespace}/doubled"].schema_id == 0  # self-describing: no schema
    recorded = [m for m in recording.read(mcap) if m.key == f"{namespace}/doubled"]
    assert {m.type_name for m in recorded} == {"Tensor"}
    np.testing.assert_allclose([TENSOR.decode(m.payload)[0] for m in recorded], 2 * ramp)

    replayed = load_text(
        tmp_path,
        f"""
name: again
namespace: {namespace}x
operators:
  - {{name: play, type: replay, params: {{path: '{mcap}', keys: ['{namespace}/doubled']}}, outputs: {{{namespace}/doubled: d}}}}
  - {{name: sink, type: test_collect, inputs: {{a: d}}}}
""",
        "again.yaml",
    )
    code, operators, _ = run(replayed)
    assert code == 0
    np.testing.assert_allclose([array[0] for _, _, array in operators["sink"].seen], 2 * ramp)

    converted = tmp_path / "view.rrd"
    report = view(mcap, RerunConfig(path=str(converted)))
    assert not report.problems
    entity = f"/{namespace}/doubled"
    for path in (rrd, converted):
        rows = [chunk.to_record_batch() for chunk in RrdReader(path).stream() if chunk.entity_path == entity]
        tensors = [tensor for rows in rows for tensor in rows.column("Tensor:data").to_pylist()]
        assert len(tensors) == 20, path
        assert tensors[-1][0]["shape"] == [1000]
        np.testing.assert_allclose(tensors[-1][0]["buffer"], 2.0)
    views = blueprint_views(converted)
    assert views[entity[1:]]["class"] == "Tensor"  # a tensor view per key, in the default layout
    declared = RerunConfig(
        path=str(tmp_path / "declared.rrd"),
        blueprint={"layout": {"view": "tensor", "name": "signal", "keys": [f"{namespace}/*"]}},
    )
    view(mcap, declared)
    assert blueprint_views(declared.path)["signal"]["class"] == "Tensor"


def test_pictures_show_as_images_and_other_tensors_as_tensors(tmp_path):
    """uint8 height x width x 3 is a picture (a camera's frame): an Image in a 2-D view; a float map stays a
    Tensor in a tensor view."""
    mcap = tmp_path / "camera.mcap"
    with recording.RecordingWriter(mcap) as writer:
        for i in range(5):
            frame = np.full((4, 6, 3), 10 * i, dtype=np.uint8)
            writer.write("cam/rgb", "Tensor", TENSOR.encode(frame), i * 33_000_000)
            writer.write("cam/depth", "Tensor", TENSOR.encode(np.full((4, 6), 0.5 * i)), i * 33_000_000)
            writer.write("cam/valid", "Tensor", TENSOR.encode(np.eye(4, 6, dtype=bool)), i * 33_000_000)
            writer.write("cam/phase", "Tensor", TENSOR.encode(np.full((2, 2), 1j)), i * 33_000_000)
    report = view(mcap, RerunConfig(path=str(tmp_path / "camera.rrd")))
    assert report.samples == 20 and list(report.problems) == ["cam/phase"]  # Rerun has no complex numbers
    assert "5 samples not shown" in str(report.problems["cam/phase"]) and "send the magnitude" in str(
        report.problems["cam/phase"]
    )
    columns = {}
    for chunk in RrdReader(tmp_path / "camera.rrd").stream():
        if not chunk.is_static:
            columns.setdefault(chunk.entity_path, set()).update(chunk.to_record_batch().schema.names)
    assert "Image:buffer" in columns["/cam/rgb"] and "Tensor:data" in columns["/cam/depth"]
    assert "Image:buffer" in columns["/cam/valid"]  # a mask: a black-and-white picture (Rerun drops bool tensors)
    views = blueprint_views(tmp_path / "camera.rrd")
    assert views["cam/rgb"]["class"] == "2D" and views["cam/depth"]["class"] == "Tensor"
    declared = RerunConfig(
        path=str(tmp_path / "declared.rrd"),
        blueprint={"layout": {"view": "image", "name": "camera", "keys": ["cam/rgb"]}},
    )
    view(mcap, declared)
    assert blueprint_views(declared.path)["camera"]["class"] == "2D"
