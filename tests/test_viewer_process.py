"""The live Rerun views in their own process: fed losslessly from the pipeline's session, finished however the
run ends."""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time
import warnings
from pathlib import Path

import pytest
from test_cli import flow, flow_process
from test_interop import free_endpoint, plain_session
from test_rerun import read_rrd

from conftest import wait_for
from flowcore import pipeline, tap
from flowcore.files import partial_of
from flowcore.runtime import Runtime
from flowcore.viewer import RerunError


def showing(path: Path, rrd: Path, *flags: str) -> subprocess.Popen:
    """`flow run path *flags --rerun save rrd` started (its stderr piped), once it says its views are showing."""
    run = flow_process("run", str(path), *flags, "--rerun", "save", str(rrd), stdout=None)
    for line in run.stderr:
        if "showing" in line:
            break
    return run


def generator_pipeline(tmp_path: Path, namespace: str, count: int, realtime: bool, zenoh: str = "") -> Path:
    """A sine generator: as fast as it goes, or at 200 Hz of wall-clock time."""
    path = tmp_path / "shown.yaml"
    path.write_text(f"""
name: shown
namespace: {namespace}
{zenoh}
operators:
  - {{name: wave, type: generator, params: {{message: Scalar, count: {count}, rate_hz: 200, realtime: {str(realtime).lower()}}}, outputs: {{out: wave}}}}
""")
    return path


def saved_rows(rrd: Path, entity: str) -> int:
    """How many rows of ``entity`` the views have saved to ``rrd`` so far (every 0.5 s; written to ``RRD.partial``
    until complete): none while the file is not there or its last save is still being written."""
    try:
        with warnings.catch_warnings():  # a file still being written has no footer yet: Rerun says so
            warnings.simplefilter("ignore")
            return len(read_rrd(partial_of(rrd))[0].get(entity, {}).get("sequence", []))
    except (OSError, ValueError):
        return 0


def children_of(pid: int) -> list[int]:
    tasks = Path(f"/proc/{pid}/task")
    return [int(child) for task in tasks.iterdir() for child in (task / "children").read_text().split()]


def test_views_of_a_pipeline_with_its_own_zenoh_endpoints_get_every_sample(tmp_path, namespace):
    path = generator_pipeline(tmp_path, namespace, 500, False, "zenoh: {listen: {endpoints: ['tcp/127.0.0.1:0']}}")
    rrd = tmp_path / "shown.rrd"
    runtime = Runtime(pipeline.load(path), log=lambda line: None, rerun=("save", str(rrd)))
    viewer = runtime.taps[-1]
    assert runtime.run() == 0
    assert viewer._child.poll() is not None, "the views' process outlived the run"
    temporal, _ = read_rrd(rrd)
    assert temporal[f"/{namespace}/wave"]["sequence"] == list(range(500))
    assert "500 samples on 1 key shown" in runtime.summary()


def test_frames_written_by_the_operator_and_by_the_forwarder_keep_every_sample_in_order(
    tmp_path, namespace, monkeypatch
):
    monkeypatch.setattr(tap, "FRAME_SAMPLES", 7)  # the operator writes a frame every 7 samples...
    monkeypatch.setattr(tap, "FORWARD_EVERY_S", 0.001)  # ...and the forwarder what is left, every millisecond
    path = generator_pipeline(tmp_path, namespace, 3000, False)
    rrd = tmp_path / "frames.rrd"
    assert Runtime(pipeline.load(path), log=lambda line: None, rerun=("save", str(rrd))).run() == 0
    assert read_rrd(rrd)[0][f"/{namespace}/wave"]["sequence"] == list(range(3000))


def test_a_stopped_run_leaves_complete_views_and_no_process(tmp_path, namespace):
    path = generator_pipeline(tmp_path, namespace, 100_000, True)
    rrd = tmp_path / "stopped.rrd"
    runtime = Runtime(pipeline.load(path), log=lambda line: None, rerun=("save", str(rrd)))
    viewer = runtime.taps[-1]
    threading.Timer(1.0, runtime.stop).start()
    started = time.monotonic()
    assert runtime.run() == 0
    assert time.monotonic() - started < 5, "stopping waited on the views"
    assert viewer._child.poll() is not None
    rows = read_rrd(rrd)[0][f"/{namespace}/wave"]["sequence"]
    assert 50 < len(rows) < 1000 and rows == list(range(len(rows)))


def test_views_finish_their_file_when_the_pipeline_is_killed(tmp_path, namespace):
    path = generator_pipeline(tmp_path, namespace, 100_000, True)
    rrd = tmp_path / "killed.rrd"
    run = showing(path, rrd)
    assert wait_for(lambda: saved_rows(rrd, f"/{namespace}/wave") > 50, 20)  # they have shown a while
    (child,) = children_of(run.pid)
    os.kill(run.pid, signal.SIGKILL)
    run.wait()
    deadline = time.monotonic() + 10
    while Path(f"/proc/{child}").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not Path(f"/proc/{child}").exists(), "the views' process outlived its pipeline"
    rows = read_rrd(rrd)[0][f"/{namespace}/wave"]["sequence"]
    assert len(rows) > 50 and rows == list(range(len(rows)))


def test_views_that_cannot_start_say_why_before_any_operator(tmp_path, namespace, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    path = generator_pipeline(tmp_path, namespace, 10, False)
    with pytest.raises(RerunError, match="rerun spawn needs a display"):
        Runtime(pipeline.load(path), log=lambda line: None, rerun=("spawn", None))


def test_views_show_the_keys_of_a_group_in_another_process(tmp_path, namespace, router):
    path = tmp_path / "split.yaml"
    path.write_text(f"""
name: split
namespace: {namespace}
operators:
  - {{name: wave, type: generator, group: sensors, params: {{message: Scalar, count: 300}}, outputs: {{out: wave}}}}
  - {{name: triple, type: map, params: {{message: Scalar, gain: 3}}, inputs: {{in: wave}}, outputs: {{out: tripled}}}}
""")
    rrd = tmp_path / "split.rrd"
    main = showing(path, rrd, "--group", "main", "--connect", router)
    sensors = flow("run", str(path), "--group", "sensors", "--connect", router, timeout=60)
    assert sensors.returncode == 0, sensors.stderr
    assert main.wait(60) == 0
    temporal, _ = read_rrd(rrd)
    assert temporal[f"/{namespace}/wave"]["sequence"] == list(range(300)), "the other group's samples are missing"
    assert len(temporal[f"/{namespace}/tripled"]["sequence"]) == 300


def test_views_show_a_plain_zenoh_clients_samples_stamped_by_zenoh(tmp_path, namespace):
    path, endpoint = tmp_path / "outside.yaml", free_endpoint()
    path.write_text(f"""
name: outside
namespace: {namespace}
zenoh: {{listen: {{endpoints: ['{endpoint}']}}}}
external: {{cmd: Scalar, other: Scalar}}
operators:
  - {{name: show, type: print, inputs: {{in: other}}}}
""")
    rrd = tmp_path / "outside.rrd"
    runtime = Runtime(pipeline.load(path), log=lambda line: None, rerun=("save", str(rrd)))
    run = threading.Thread(target=runtime.run)
    run.start()
    outside = plain_session(endpoint)  # the pipeline's own listener: no other run's process in between
    publisher = outside.declare_publisher(f"{namespace}/cmd")
    assert wait_for(lambda: publisher.matching_status.matching, 30)  # the views' subscription, cmd's only one
    before = time.time_ns()
    for value in range(5):  # an attachment that is not flowcore's header is no header
        publisher.put(b'{"value": %d}' % value, attachment=b"theirs" if value % 2 else None)
    assert wait_for(lambda: saved_rows(rrd, f"/{namespace}/cmd") == 5, 10)  # the views have them all
    runtime.stop()
    run.join(5)
    outside.close()
    temporal, _ = read_rrd(rrd)
    shown = temporal[f"/{namespace}/cmd"]
    assert shown["sequence"] == list(range(5))
    assert all(before - 10**9 < t < time.time_ns() for t in shown["time"]), (
        "a plain sample's event time is its Zenoh timestamp, or when it came"
    )


def test_a_views_process_that_dies_does_not_stall_the_pipeline(tmp_path, namespace):
    path = generator_pipeline(tmp_path, namespace, 600, True)
    runtime = Runtime(pipeline.load(path), log=lambda line: None, rerun=("save", str(tmp_path / "died.rrd")))
    viewer = runtime.taps[-1]
    threading.Timer(0.5, viewer._child.kill).start()
    started = time.monotonic()
    assert runtime.run() == 1
    assert time.monotonic() - started < 10, "the pipeline waited on its dead views"
    assert runtime.runners[0].stats.emitted == 600
    assert "the views' process exited with code -9" in viewer.failure
