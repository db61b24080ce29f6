"""Rerun views: real MCAP recordings converted to real .rrd files, read back with Rerun's own RrdReader."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import psutil
import pyarrow as pa
import pytest
import rerun as rr
from PIL import Image
from pydantic import ValidationError
from rerun.chunk import RrdReader
from test_cli import flow

import flowcore
from conftest import load_text, unavailable
from flowcore import cli, files, messages
from flowcore.recording import RecordingError, RecordingWriter, read
from flowcore.runtime import Runtime
from flowcore.viewer import BlueprintError, Mapper, RerunConfig, RerunError, RerunSink, RobotError, ScreenshotError
from flowcore.viewer.convert import view
from flowcore.viewer.robot import GROUP, catalog
from flowcore.viewer.screenshot import INSTALL_HINT, rerun_executable, screenshot, vulkan_drivers
from operators import robots
from tests.test_recording import write_ros2_bag

ROOT = Path(__file__).resolve().parents[1]
LWR4 = str(ROOT / "operators/robots/kuka_lwr4.xml")
T0 = 1_704_067_200_000_000_000
N = 200
DT = 10_000_000  # 100 Hz
JOINTS = [f"a{i}" for i in range(1, 8)]
SKELETON = ["torso", "neck", "shoulder", "elbow", "wrist", "hand"]


def joint_positions(index: int) -> np.ndarray:
    return 0.5 * np.sin(0.05 * index + np.arange(7))


def write_lab(path: Path) -> Path:
    """A recording with every message type: a commanded and a measured 7-joint arm, its hand pose, a skeleton,
    a cost, a feature vector, an IMU and events."""
    with RecordingWriter(path) as recording:
        for i in range(N):
            t = T0 + i * DT
            q = joint_positions(i)

            def write(key, type_name, data):
                recording.write(key, type_name, messages.encode(messages.get(type_name).check(data)), t)

            write("lab/arm/command", "JointState", {"name": JOINTS, "position": q})
            write(
                "lab/arm/state",
                "JointState",
                {"name": JOINTS, "position": q + 0.01, "velocity": q * 2, "effort": q * 3},
            )
            write(
                "lab/arm/ee",
                "Pose",
                {
                    "position": {"x": 0.001 * i, "y": 0.0, "z": 1.0},
                    "orientation": {"x": 0.0, "y": 0.0, "z": 0.6, "w": 0.8},
                },
            )
            skeleton = [[0.6 + 0.001 * i, 0.1 * j, 1.2 - 0.1 * j] for j in range(6)]
            write("lab/human/skeleton", "Points3D", {"name": SKELETON, "points": skeleton})
            write("lab/cost", "Scalar", {"value": float(i) ** 0.5})
            write("lab/features", "Vector", {"values": [i, -i, 2 * i]})
            write(
                "lab/imu",
                "Imu",
                {
                    "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
                    "angular_velocity": {"x": 0.1, "y": 0.2, "z": 0.3 * i},
                },
            )
            if i % 50 == 0:
                write("lab/events", "Event", {"kind": "phase", "text": "started", "data": {"index": i}})
    return path


def _columns(batch: pa.RecordBatch) -> dict[str, list]:
    return {
        field.name: (column.cast(pa.int64()) if pa.types.is_timestamp(field.type) else column).to_pylist()
        for field, column in zip(batch.schema, batch.columns)
        if not field.name.startswith("rerun.controls")
    }


def read_rrd(path) -> tuple[dict[str, dict[str, list]], dict[str, dict[str, list]]]:
    """(temporal, static) columns per entity path of the recording in ``path``, temporal rows in sequence order."""
    temporal: dict[str, dict[str, list]] = {}
    static: dict[str, dict[str, list]] = {}
    for chunk in RrdReader(path).stream():
        target = static if chunk.is_static else temporal
        for name, values in _columns(chunk.to_record_batch()).items():
            target.setdefault(chunk.entity_path, {}).setdefault(name, []).extend(values)
    for columns in temporal.values():
        order = np.argsort(columns["sequence"], kind="stable")
        for name in columns:
            columns[name] = [columns[name][i] for i in order]
    return temporal, static


def last_blueprint(path) -> dict[str, dict[str, list]]:
    """Columns per entity path of the blueprint sent last to ``path``.

    A live sink sends its blueprint again as new series appear, each time as a store of its own under a random
    recording id, and ``RrdReader.blueprints()`` lists the stores by that id, not in the order they were sent; the
    order is the rows' ``log_time`` (the wall clock when each was sent), so the store with the latest one wins.
    """
    reader = RrdReader(path)
    sent = []
    for store in reader.blueprints():
        entities: dict[str, dict[str, list]] = {}
        for chunk in reader.stream(store=store):
            for name, values in _columns(chunk.to_record_batch()).items():
                entities.setdefault(chunk.entity_path, {}).setdefault(name, []).extend(values)
        sent.append((max(max(columns.get("log_time", [0])) for columns in entities.values()), entities))
    return max(sent, key=lambda latest_entities: latest_entities[0])[1]


def blueprint_views(path) -> dict[str, dict]:
    """View name -> {class, query, legend: {entity: name}} from the last blueprint sent to ``path``."""
    entities = last_blueprint(path)
    views = {}
    for entity, columns in entities.items():
        if "ViewBlueprint:display_name" in columns:
            legend = {}
            for other, values in entities.items():
                if other.startswith(entity + "/ViewContents/overrides/") and "SeriesLines:names" in values:
                    target = "/" + other.split("/overrides/")[1].rsplit("/visualizers", 1)[0]
                    legend[target] = next(name for name in values["SeriesLines:names"] if name)[0]
            views[columns["ViewBlueprint:display_name"][0][0]] = {
                "class": columns["ViewBlueprint:class_identifier"][0][0],
                "query": entities[entity + "/ViewContents"]["ViewContents:query"][0],
                "legend": legend,
                "y_range": entities.get(entity + "/ScalarAxis", {}).get("ScalarAxis:range"),
            }
    views["time panel"] = {name: value for columns in (entities["/time_panel"],) for name, value in columns.items()}
    return views


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    folder = tmp_path_factory.mktemp("lab")
    mcap = write_lab(folder / "lab.mcap")
    progress = []
    report = view(mcap, RerunConfig(robots={"lab/arm/state": LWR4}), progress=lambda *done: progress.append(done))
    temporal, static = read_rrd(report.rrd)
    return {"mcap": mcap, "report": report, "progress": progress, "temporal": temporal, "static": static}


def test_every_type_maps_to_its_entities_on_both_timelines(lab):
    report, temporal = lab["report"], lab["temporal"]
    assert report.rrd == lab["mcap"].with_suffix(".rrd") and report.samples == 7 * N + 4 and not report.problems
    state = temporal["/lab/arm/state/position/a3"]
    assert state["time"] == [T0 + i * DT for i in range(N)] and state["sequence"] == list(range(N))
    assert np.allclose([row[0] for row in state["Scalars:scalars"]], [joint_positions(i)[2] + 0.01 for i in range(N)])
    for field in ("position", "velocity", "effort"):
        assert all(len(temporal[f"/lab/arm/state/{field}/{joint}"]["sequence"]) == N for joint in JOINTS)
    assert [row[0] for row in temporal["/lab/cost"]["Scalars:scalars"]][:3] == [0.0, 1.0, 2.0**0.5]
    assert [row[0] for row in temporal["/lab/features/2"]["Scalars:scalars"]][-1] == 2 * (N - 1)
    assert temporal["/lab/imu/angular_velocity/z"]["Scalars:scalars"][10] == [pytest.approx(3.0)]
    assert temporal["/lab/imu/orientation"]["Transform3D:quaternion"][0] == [[0.0, 0.0, 0.0, 1.0]]
    assert temporal["/lab/events"]["TextLog:text"] == [[f'phase: started {{"index":{i}}}'] for i in (0, 50, 100, 150)]
    assert temporal["/lab/events"]["sequence"] == [0, 1, 2, 3]


def test_pose_is_a_transform_with_axes(lab):
    pose = lab["temporal"]["/lab/arm/ee"]
    assert len(pose["sequence"]) == N
    assert np.allclose(pose["Transform3D:translation"][5], [[0.005, 0.0, 1.0]])
    assert np.allclose(pose["Transform3D:quaternion"][5], [[0.0, 0.0, 0.6, 0.8]])
    assert lab["static"]["/lab/arm/ee"]["TransformAxes3D:axis_length"] == [[pytest.approx(0.1)]]


def test_skeleton_points_with_bones_as_line_strips(lab):
    temporal = lab["temporal"]
    points = temporal["/lab/human/skeleton/points"]["Points3D:positions"]
    assert len(points) == N and np.allclose(points[7], [[0.607, 0.1 * j, 1.2 - 0.1 * j] for j in range(6)])
    labels = temporal["/lab/human/skeleton/points"]["Points3D:labels"]
    assert len(labels) == N and all(row == SKELETON for row in labels)  # each row its own: names may change
    strips = temporal["/lab/human/skeleton/bones"]["LineStrips3D:strips"]
    assert len(strips) == N and len(strips[0]) == 5  # torso-neck-shoulder-elbow-wrist-hand
    assert np.allclose(strips[7][2], [[0.607, 0.2, 1.0], [0.607, 0.3, 0.9]])  # shoulder -> elbow


def test_a_skeleton_whose_tracked_joints_change_is_drawn_as_each_sample_says(tmp_path):
    """A joint lost, then others: each row has its own labels, and a row with no bone clears the bones."""
    mapper = Mapper()
    samples = [
        {
            "name": ["torso", "shoulder", "elbow", "wrist"],
            "points": [[0, 0, 0.4], [0, 0, 0], [0, 0, -0.3], [0, 0, -0.57]],
        },
        {"name": ["shoulder", "elbow", "wrist"], "points": [[0, 0, 0], [0, 0, -0.3], [0, 0, -0.57]]},
        {"name": ["torso", "wrist"], "points": [[1, 0, 0.4], [1, 0, -0.57]]},
    ]
    mapper.add_many("human/skeleton", "Points3D", [messages.encode(sample) for sample in samples], [0, 1, 2])
    stream = rr.RecordingStream("skeleton")
    stream.save(tmp_path / "skeleton.rrd")
    mapper.send(stream)
    stream.flush()
    stream.disconnect()
    temporal, static = read_rrd(tmp_path / "skeleton.rrd")
    assert temporal["/human/skeleton/points"]["Points3D:labels"] == [sample["name"] for sample in samples]
    assert "/human/skeleton/points" not in static
    assert [len(row) for row in temporal["/human/skeleton/bones"]["LineStrips3D:strips"]] == [2, 2, 0]


def test_robot_bodies_follow_mujoco_fk_and_agree_with_pinocchio(lab):
    temporal, static = lab["temporal"], lab["static"]
    robot = robots.load("kuka_lwr4")
    link7 = temporal["/lab/arm/state/robot/link7"]
    for i in (0, 77, N - 1):
        pin.forwardKinematics(robot.model, robot.data, joint_positions(i) + 0.01)
        placement = pin.updateFramePlacement(robot.model, robot.data, robot.model.getFrameId("link7"))
        assert np.allclose(link7["Transform3D:translation"][i], [placement.translation], atol=1e-6)
        quaternion = pin.Quaternion(placement.rotation).coeffs()  # x, y, z, w
        assert np.allclose(np.abs(np.dot(link7["Transform3D:quaternion"][i][0], quaternion)), 1.0, atol=1e-6)
    capsule = static["/lab/arm/state/robot/link1"]  # fromto="0 0 0 0 0 0.2005": Rerun's capsule starts at its base
    (length,), (radius,) = capsule["Capsules3D:lengths"][0], capsule["Capsules3D:radii"][0]
    assert length == pytest.approx(0.2005) and radius == pytest.approx(0.06)
    base, rotation = capsule["Capsules3D:translations"][0][0], capsule["Capsules3D:quaternions"][0][0]
    tip = base + pin.Quaternion(np.array(rotation)).toRotationMatrix() @ [0.0, 0.0, length]  # Quaternion(x, y, z, w)
    assert sorted([base[2], tip[2]]) == [pytest.approx(0.0, abs=1e-7), pytest.approx(0.2005)]
    assert "Capsules3D:lengths" in static["/lab/arm/state/robot/world"]  # the fixed base


def test_default_blueprint_scene_beside_grouped_plots(lab):
    views = blueprint_views(lab["report"].rrd)
    assert views["scene"]["class"] == "3D"
    assert sorted(views["scene"]["query"]) == [
        "/lab/arm/ee/**",
        "/lab/arm/state/robot/**",
        "/lab/human/skeleton/**",
        "/lab/imu/orientation/**",
    ]
    shared = views["position/a1"]  # command and measurement of the same joint in one plot, lines named by key
    assert shared["query"] == ["/lab/arm/command/position/a1", "/lab/arm/state/position/a1"]
    assert shared["legend"] == {
        "/lab/arm/command/position/a1": "lab/arm/command",
        "/lab/arm/state/position/a1": "lab/arm/state",
    }
    assert views["lab/arm/state velocity"]["query"] == [f"/lab/arm/state/velocity/{joint}" for joint in JOINTS]
    assert views["events"]["class"] == "TextLog" and views["events"]["query"] == ["/lab/events"]
    assert views["time panel"]["TimePanelBlueprint:timeline"] == [["time"]]


def test_progress_reaches_the_total(lab):
    progress = lab["progress"]
    assert progress[-1] == (7 * N + 4, 7 * N + 4)
    assert [done for done, _ in progress] == sorted(done for done, _ in progress)


def test_declared_blueprint_from_yaml_keys(tmp_path, lab):
    config = RerunConfig.model_validate(
        {
            "blueprint": {
                "timeline": "sequence",
                "layout": {
                    "container": "horizontal",
                    "shares": [2, 1],
                    "items": [
                        {"view": "3d", "name": "human", "keys": ["lab/human/*"]},
                        {
                            "container": "vertical",
                            "items": [
                                {"view": "plot", "name": "a4", "keys": ["lab/arm/*"], "series": "position/a4"},
                                {
                                    "view": "plot",
                                    "name": "commanded",
                                    "keys": ["lab/arm/command"],
                                    "series": "position",
                                },
                                {
                                    "view": "plot",
                                    "name": "typo",
                                    "keys": ["lab/cost"],
                                    "series": "value",
                                    "y_range": [0, 0.01],
                                },
                                {"view": "log", "keys": ["lab/events"]},
                            ],
                        },
                    ],
                },
            },
            "path": str(tmp_path / "declared.rrd"),
        }
    )
    report = view(lab["mcap"], config)
    assert report.notes == [
        "rerun.blueprint: plot view typo: no series 'value' under its keys, so it is empty; their series: cost"
    ]
    views = blueprint_views(tmp_path / "declared.rrd")
    assert set(views) == {"human", "a4", "commanded", "typo", "lab/events", "time panel"}
    assert views["commanded"]["query"] == [f"/lab/arm/command/position/a{i}" for i in range(1, 8)]  # a field's all
    assert views["human"]["query"] == ["/lab/human/skeleton/**"]
    assert views["a4"]["legend"] == {
        "/lab/arm/command/position/a4": "lab/arm/command",
        "/lab/arm/state/position/a4": "lab/arm/state",
    }
    assert views["time panel"]["TimePanelBlueprint:timeline"] == [["sequence"]]
    assert views["typo"]["y_range"] == [[[0, 0.01]]] and views["a4"]["y_range"] is None


def test_keys_select_what_is_shown(lab, tmp_path):
    report = view(lab["mcap"], RerunConfig(path=str(tmp_path / "cost.rrd"), keys=["lab/cost", "lab/human/**"]))
    assert report.keys == ["lab/cost", "lab/human/skeleton"] and report.samples == 2 * N
    temporal, _ = read_rrd(report.rrd)
    assert sorted(temporal) == ["/lab/cost", "/lab/human/skeleton/bones", "/lab/human/skeleton/points"]


def test_empty_joint_lists_mean_not_measured_as_in_ros():
    mapper = Mapper(RerunConfig(robots={"arm/state": "kuka_lwr4"}))
    joints = [f"a{i}" for i in range(1, 8)]
    payloads = [
        messages.encode(
            {"name": joints, "position": [0.1 * index] * 7, "effort": [], "velocity": [0.5] * 7 if index == 2 else []}
        )
        for index in range(3)
    ]
    mapper.add_many("arm/state", "JointState", payloads, [0, 1, 2])  # one block; the third has velocities too
    mapper.add("arm/cmd", "JointState", b'{"name": [], "position": [0.1, 0.2]}', time_ns=1)
    assert not mapper.problems
    entities = [series.entity for series in mapper.layout().series]
    assert entities[:2] == ["/arm/cmd/position/0", "/arm/cmd/position/1"]
    assert [e for e in entities if e.startswith("/arm/state/")] == (
        [f"/arm/state/position/{joint}" for joint in joints] + [f"/arm/state/velocity/{joint}" for joint in joints]
    )
    assert mapper.layout().scene == ("/arm/state/robot",)


@pytest.mark.parametrize(
    "robot_key, message",
    [
        ("arm/stat", "rerun.robots: key 'arm/stat' is not one of the keys shown; its JointState keys: arm/state"),
        ("arm/pose", "rerun.robots: key 'arm/pose' carries Pose; a robot is drawn from a JointState key"),
    ],
)
def test_a_robot_bound_to_a_key_it_cannot_be_drawn_from_is_refused_before_any_sample(tmp_path, robot_key, message):
    config = RerunConfig(path=str(tmp_path / "x.rrd"), robots={robot_key: "kuka_lwr4"})
    with pytest.raises(RobotError, match=re.escape(message)):
        RerunSink(config, {"arm/state": "JointState", "arm/pose": "Pose"})


def test_flow_view_of_a_recording_of_some_keys_draws_the_default_layout_when_the_run_showed_more(
    tmp_path, namespace, capsys
):
    """The run showed a key live that it did not record: its declared layout does not fit the recording."""
    pipe = load_text(
        tmp_path,
        f"""
name: subset
namespace: {namespace}
record: {{path: '{tmp_path / "subset.mcap"}', keys: [recorded]}}
rerun:
  blueprint: {{layout: {{container: horizontal, items: [{{view: plot, keys: [recorded]}}, {{view: plot, keys: [live]}}]}}}}
operators:
  - {{name: a, type: generator, params: {{message: Scalar, count: 5}}, outputs: {{out: recorded}}}}
  - {{name: b, type: generator, params: {{message: Scalar, count: 5}}, outputs: {{out: live}}}}
""",
    )
    assert Runtime(pipe, log=lambda line: None).run() == 0
    assert cli.main(["view", str(tmp_path / "subset.mcap"), "-o", str(tmp_path / "view.rrd")]) == 0
    assert "the layout of the pipeline that recorded it shows keys it did not record; the default layout" in (
        capsys.readouterr().err
    )
    temporal, _ = read_rrd(tmp_path / "view.rrd")
    assert f"/{namespace}/recorded" in temporal and f"/{namespace}/live" not in temporal


@pytest.mark.parametrize(
    "attached, why",
    [
        ("rerun: " + "[" * 200 + "]" * 200, "pipeline.yaml:1: nested deeper than 100 levels"),
        ("rerun: {keys: [a/**]}\nrerun: {keys: [b/**]}", "pipeline.yaml:2: duplicate key 'rerun' (first at line 1)"),
        ("rerun: {axis_length: -1}", "rerun.axis_length: Input should be greater than 0"),
        ("rerun: [lab/**]", "its rerun: is not a mapping"),
    ],
)
def test_flow_view_of_a_recording_whose_attached_pipeline_is_unusable_draws_the_default_views(
    tmp_path, capsys, attached, why
):
    with RecordingWriter(tmp_path / "odd.mcap", attachments={"pipeline.yaml": attached.encode()}) as writer:
        writer.write("arm/cost", "Scalar", b'{"value":1}', 1)
    assert cli.main(["view", str(tmp_path / "odd.mcap"), "-o", str(tmp_path / "odd.rrd")]) == 0
    said = capsys.readouterr().err
    assert f"{tmp_path / 'odd.mcap'}: the pipeline attached to it has no usable rerun: section ({why}" in said
    assert said.count("\n") == 1 and "the default views instead" in said
    assert "/arm/cost" in read_rrd(tmp_path / "odd.rrd")[0]


def test_declared_blueprint_naming_no_key_is_refused(lab, tmp_path):
    config = RerunConfig(path=str(tmp_path / "x.rrd"), blueprint={"layout": {"view": "plot", "keys": ["lab/nope/**"]}})
    with pytest.raises(BlueprintError, match=r"plot view: keys \['lab/nope/\*\*'\] match none of the keys \(lab/arm"):
        view(lab["mcap"], config)
    assert not (tmp_path / "x.rrd").exists()


def test_the_live_sink_sends_often_to_a_viewer_and_seldom_to_a_file():
    assert RerunConfig().flush_every_s == 0.5
    assert RerunConfig(mode="serve").flush_every_s == RerunConfig(mode="connect").flush_every_s == 0.05
    assert RerunConfig(mode="serve", flush_interval_s=0.2).flush_every_s == 0.2
    assert RerunConfig(flush_interval_s=0.01).flush_every_s == 0.01


@pytest.mark.parametrize(
    "section, message",
    [
        ({"mode": "spawn", "path": "x.rrd"}, "path is for mode save; mode spawn writes no file"),
        ({"url": "rerun+http://h:9876/relay"}, "url is for mode connect"),
        ({"robots": {"arm/*": "kuka_lwr4"}}, "robot key 'arm/\\*' has a wildcard"),
        ({"keys": ["a//b"]}, "'a//b' is not a valid Zenoh key expression"),
        ({"flush_interval_s": 0}, "greater than 0"),
        ({"blueprint": {"layout": {"name": "x"}}}, "a layout item needs `view:` or `container:`"),
        ({"blueprint": {"layout": {"view": "3d", "keys": ["a"], "series": "position/a1"}}}, "series is for plot views"),
        ({"blueprint": {"layout": {"view": "log", "keys": ["a"], "y_range": [0, 1]}}}, "y_range is for plot views"),
        (
            {"blueprint": {"layout": {"view": "plot", "keys": ["a"], "y_range": [1, 0]}}},
            "low < high, not \\[1.0, 0.0\\]",
        ),
        (
            {
                "blueprint": {
                    "layout": {"container": "grid", "items": [{"view": "log", "keys": ["a"]}], "shares": [1, 2]}
                }
            },
            "shares has 2 values for 1 items",
        ),
        ({"blueprint": {"up": "-z"}}, "'\\+z', '\\+y' or 'auto'"),
        ({"blueprint": {"play_state": "following"}}, "a Rerun blueprint has no play state .*Remove it"),
    ],
)
def test_bad_rerun_section_is_refused_with_the_fix(section, message):
    with pytest.raises(ValidationError, match=message):
        RerunConfig.model_validate(section)


def test_destination_namespace_and_key_helpers():
    config = RerunConfig(robots={"arm/state": "kuka_lwr4"}, blueprint={"layout": {"view": "3d", "keys": ["arm/*"]}})
    assert config.with_destination("save", "out/x.rrd").path == "out/x.rrd"
    assert config.with_destination("serve").mode == "serve"
    with pytest.raises(ValueError, match="rerun serve takes no path or URL"):
        config.with_destination("serve", "x.rrd")
    placed = config.in_namespace("demo")
    assert placed.keys == ["demo/**"] and placed.robots == {"demo/arm/state": "kuka_lwr4"}
    assert placed.blueprint.views()[0].keys == ["demo/arm/*"]
    assert placed.shows("demo/arm/state") and not placed.shows("other/arm/state")


def test_samples_that_cannot_be_shown_are_counted_with_the_reason():
    mapper = Mapper(RerunConfig(robots={"arm": LWR4}))
    mapper.add("arm", "JointState", b'{"name": ["x"], "position": [1.0]}', 5)
    mapper.add("arm", "JointState", b'{"position": [1.0, 2.0]}', 6)
    mapper.add("arm", "Pose", b"{}", 7)
    mapper.add("legs", "JointState", b'{"name": ["k"], "position": [1.0, 2.0]}', 8)
    mapper.add(
        "hand", "Pose", b'{"position": {"x": 0, "y": 0, "z": 0}, "orientation": {"x": 0, "y": 0, "z": 0, "w": 0}}', 9
    )
    mapper.add("skeleton", "Points3D", b'{"name": ["a", "b"], "points": [[0, 0, 0]]}', 10)
    mapper.add("cost", "Scalar", b'{"value": 1}', 11)
    mapper.add("cost", "Vector", b'{"values": [1]}', 12)
    problems = {key: str(problem) for key, problem in mapper.problems.items()}
    assert problems == {
        "arm": "arm: 3 samples not shown; the first, at 5 ns: robot kuka_lwr4 has no joint 'x'; its joints: a1, a2, "
        "a3, a4, a5, a6, a7",
        "legs": "legs: 1 sample not shown; the first, at 8 ns: position has 2 values for 1 names",
        "hand": "hand: 1 sample not shown; the first, at 9 ns: orientation is the zero quaternion; give a unit "
        "quaternion (x, y, z, w)",
        "skeleton": "skeleton: 1 sample not shown; the first, at 10 ns: 1 points for 2 names",
        "cost": "cost: 1 sample not shown; the first, at 12 ns: the key carries Scalar; a Vector sample cannot join it",
    }
    mapper.add("odd", "Imu", b'{"angular_velocity": {"x": 1, "y": 2}}', 13)
    assert "not a valid Imu: angular_velocity.z: Field required" in str(mapper.problems["odd"])
    assert [one.entity for one in mapper.layout().series] == ["/cost"]


def test_a_joint_the_robot_lacks_is_plotted_and_left_out_of_its_drawing(tmp_path):
    """A gripper joint beside the arm's: the arm is drawn from the joints it has, every joint is plotted."""
    mapper = Mapper(RerunConfig(robots={"robot/state": LWR4}))
    joints = [f"a{i}" for i in range(1, 8)] + ["gripper"]
    mapper.add_many(
        "robot/state",
        "JointState",
        [messages.encode({"name": joints, "position": [0.1 * i] * 8}) for i in range(3)],
        [0, 1, 2],
    )
    stream = rr.RecordingStream("gripper")
    stream.save(tmp_path / "gripper.rrd")
    mapper.send(stream)
    stream.disconnect()
    temporal, _ = read_rrd(tmp_path / "gripper.rrd")
    assert not mapper.problems and mapper.notes == [
        "robot/state: robot kuka_lwr4 has no joint 'gripper': drawn without it, plotted with it"
    ]
    assert len(temporal["/robot/state/position/gripper"]["sequence"]) == 3
    assert len(temporal["/robot/state/robot/link7"]["Transform3D:translation"]) == 3


def test_a_block_with_a_bad_or_differently_shaped_sample_keeps_the_others(tmp_path):
    mapper = Mapper()
    payloads = [
        b'{"name": ["a"], "position": [0.0]}',
        b'{"name": ["a"], "position": [1.0], "velocity": [9.0]}',
        b'{"name": ["a"], "position": "two"}',
        b'{"name": ["a"], "position": [3.0]}',
    ]
    mapper.add_many("arm", "JointState", payloads, [10, 11, 12, 13])
    stream = rr.RecordingStream("block")
    stream.save(tmp_path / "block.rrd")
    mapper.send(stream)
    stream.disconnect()
    temporal, _ = read_rrd(tmp_path / "block.rrd")
    assert temporal["/arm/position/a"]["sequence"] == [0, 1, 3] and temporal["/arm/velocity/a"]["sequence"] == [1]
    assert [row[0] for row in temporal["/arm/position/a"]["Scalars:scalars"]] == [0.0, 1.0, 3.0]
    assert mapper.problems["arm"].count == 1 and mapper.problems["arm"].first_time_ns == 12


def test_unnamed_joints_and_types_without_a_view():
    mapper = Mapper(RerunConfig(robots={"arm": LWR4}))
    mapper.add("arm", "JointState", b'{"position": [1, 2, 3]}', 1)
    assert "3 positions without names for robot kuka_lwr4, which has 7 joints" in str(mapper.problems["arm"])
    messages.register("Odometry4Test", dict)
    mapper.add("odometry", "Odometry4Test", b"{}", 2)
    assert "no Rerun view for message type 'Odometry4Test'; views exist for JointState, Pose" in str(
        mapper.problems["odometry"]
    )
    plain = Mapper()
    plain.add("legs", "JointState", b'{"position": [1, 2]}', 3)
    assert [one.entity for one in plain.layout().series] == ["/legs/position/0", "/legs/position/1"]


def test_robot_bindings_are_checked_before_any_sample(tmp_path):
    with pytest.raises(
        RobotError,
        match="rerun.robots: key 'arm': unknown robot 'kuka'; known robots: .*or give the "
        r"path of an MJCF file \(.xml\)",
    ):
        Mapper(RerunConfig(robots={"arm": "kuka"}))
    with pytest.raises(RobotError, match="robot MJCF file 'nowhere/arm.xml' does not exist"):
        Mapper(RerunConfig(robots={"arm": "nowhere/arm.xml"}))
    broken = tmp_path / "broken.xml"
    broken.write_text("<mujoco><worldbody><body>")
    with pytest.raises(RobotError, match="broken.xml: MuJoCo cannot load it"):
        Mapper(RerunConfig(robots={"arm": str(broken)}))


def test_robot_names_come_from_flowcore_robots_entry_points(tmp_path, monkeypatch):
    """A package registers a catalog in the entry-point group; flowcore finds its robots by name."""
    (tmp_path / "lab_robots.py").write_text(f"def catalog():\n    return {{'lab_arm': {LWR4!r}}}\n")
    info = tmp_path / "lab_robots-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: lab-robots\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(f"[{GROUP}]\nlab = lab_robots:catalog\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert catalog()["lab_arm"] == Path(LWR4)
    mapper = Mapper(RerunConfig(robots={"arm": "lab_arm"}))
    assert mapper.robots["arm"].name == "kuka_lwr4"


def test_live_sink_fed_from_threads_writes_the_same_views(tmp_path):
    path = tmp_path / "live.rrd"
    sink = RerunSink(
        RerunConfig(path=str(path), robots={"arm/state": LWR4}, flush_interval_s=0.01),
        {"arm/state": "JointState", "arm/cost": "Scalar"},
        name="live",
    )

    def feed(key, type_name, make):
        for i in range(500):
            sink.feed(key, type_name, messages.encode(make(i)), T0 + i * DT)

    threads = [
        threading.Thread(
            target=feed, args=("arm/state", "JointState", lambda i: {"name": JOINTS, "position": joint_positions(i)})
        ),
        threading.Thread(target=feed, args=("arm/cost", "Scalar", lambda i: {"value": i})),
    ]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    sink.close()
    assert sink.fed == 1000 and sink.problems == {}
    temporal, static = read_rrd(path)
    assert [row[0] for row in temporal["/arm/cost"]["Scalars:scalars"]] == list(range(500))
    assert temporal["/arm/state/position/a7"]["sequence"] == list(range(500))
    assert len(temporal["/arm/state/robot/link7"]["Transform3D:translation"]) == 500
    assert "Capsules3D:radii" in static["/arm/state/robot/link3"]
    views = blueprint_views(path)
    assert views["scene"]["query"] == ["/arm/state/robot/**"] and "arm/cost" in views


def wait_for(condition, seconds: float) -> None:
    deadline = time.monotonic() + seconds
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.1)


def listening(port: int) -> bool:
    try:
        socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
        return True
    except OSError:
        return False


def rows_arrived(path: Path, entity: str) -> bool:
    try:
        return entity in read_rrd(path)[0]
    except (OSError, RuntimeError, ValueError):  # not there yet, or cut in the middle of a message
        return False


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # the receiving viewer is stopped, not closed
def test_sink_connects_to_a_running_viewer(tmp_path):
    """`rerun --save FILE` is a viewer that writes what it receives: connect mode, without a display."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    received = tmp_path / "received.rrd"
    viewer = subprocess.Popen(
        [rerun_executable(), "--port", str(port), "--save", str(received)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        wait_for(lambda: listening(port), 20)
        sink = RerunSink(RerunConfig(mode="connect", url=f"rerun+http://127.0.0.1:{port}/relay"), {"a": "Scalar"})
        for i in range(100):
            sink.feed("a", "Scalar", b'{"value": %d}' % i, T0 + i)
        sink.close()
        wait_for(lambda: rows_arrived(received, "/a"), 10)
    finally:
        os.killpg(viewer.pid, signal.SIGTERM)
        viewer.wait(10)
    assert [row[0] for row in read_rrd(received)[0]["/a"]["Scalars:scalars"]] == list(range(100))


def test_serve_listens_on_loopback_only():
    """Mode serve's gRPC server is for a viewer on this machine (Rerun binds it to 127.0.0.1): another address of
    the machine refuses the connection."""
    sink = RerunSink(RerunConfig(mode="serve"), {"a": "Scalar"})
    try:
        assert re.fullmatch(r"rerun\+http://127\.0\.0\.1:\d+/relay", sink.url), sink.url
        port = int(sink.url.rsplit(":", 1)[1].split("/")[0])
        assert listening(port)
        others = [
            address.address
            for addresses in psutil.net_if_addrs().values()
            for address in addresses
            if address.family == socket.AF_INET and not address.address.startswith("127.")
        ]
        if not others:
            unavailable("this machine has no address but loopback to try the server on")
        with pytest.raises(OSError):
            socket.create_connection((others[0], port), timeout=2.0).close()
    finally:
        sink.close()


def test_sink_refuses_destinations_it_cannot_reach(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(
        RerunError, match="rerun spawn needs a display and neither DISPLAY nor WAYLAND_DISPLAY is set; use save PATH"
    ):
        RerunSink(RerunConfig(mode="spawn"))
    with pytest.raises(RerunError, match="mode save needs a path"):
        RerunSink(RerunConfig())
    with socket.socket() as unused:  # a port nothing listens on
        unused.bind(("127.0.0.1", 0))
        url = f"rerun+http://127.0.0.1:{unused.getsockname()[1]}/relay"
    with pytest.raises(RerunError, match=f"rerun connect: no viewer listens at {re.escape(url)} .*start one there"):
        RerunSink(RerunConfig(mode="connect", url=url))
    with pytest.raises(RerunError, match="'http://x' is not a viewer URL like rerun\\+http://127.0.0.1:9876/relay"):
        RerunSink(RerunConfig(mode="connect", url="http://x"))
    with pytest.raises(BlueprintError, match="log view: keys"):
        RerunSink(RerunConfig(mode="serve", blueprint={"layout": {"view": "log", "keys": ["x"]}}), {"y": "Event"})


def test_ros2_bag_converts_through_the_same_mapping(tmp_path):
    report = view(write_ros2_bag(tmp_path / "bag.mcap"))
    temporal, _ = read_rrd(report.rrd)
    assert temporal["/joint_states/velocity/elbow"]["Scalars:scalars"] == [[2.0]]
    assert temporal["/imu/angular_velocity/y"]["time"] == [2000]
    assert np.allclose(temporal["/tf/hand"]["Transform3D:translation"], [[[0.5, 0.0, 0.25]]])


def test_cut_recording_converts_its_intact_part(tmp_path):
    whole = tmp_path / "whole.mcap"
    with RecordingWriter(whole, flush_interval_s=0.0) as recording:  # a chunk per sample, as a kill -9 leaves them
        for i in range(300):
            recording.write("lab/cost", "Scalar", messages.encode({"value": i}), T0 + i * DT)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole.read_bytes()[: whole.stat().st_size // 2])
    report = view(cut)
    assert 50 < report.samples < 300 and report.cut.startswith("at byte ")
    temporal, _ = read_rrd(report.rrd)
    assert [row[0] for row in temporal["/lab/cost"]["Scalars:scalars"]] == list(range(report.samples))


def test_view_refuses_a_file_that_is_not_a_recording(tmp_path):
    text = tmp_path / "notes.mcap"
    text.write_text("not mcap")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        view(text)


DEMOS = [ROOT / "recordings" / f"{name}.mcap" for name in ("teaching", "swivel", "physio")]  # committed: never absent


def test_demo_recordings_convert_sample_for_sample(tmp_path):
    from flowcore.recording import channels, read

    for mcap in DEMOS:
        report = view(mcap, RerunConfig(path=str(tmp_path / f"{mcap.stem}.rrd")))
        counts = {channel.key: channel.count for channel in channels(mcap)}
        assert report.samples == sum(counts.values()) and not report.problems and not report.skipped
        temporal, _ = read_rrd(report.rrd)
        first = {}
        for message in read(mcap):
            first.setdefault(message.key, messages.get(message.type_name).decode(message.payload))
            if len(first) == len(counts):
                break
        for key, data in first.items():
            if "value" in data:
                assert temporal[f"/{key}"]["Scalars:scalars"][0] == [data["value"]]
                assert len(temporal[f"/{key}"]["sequence"]) == counts[key]
            if "position" in data and "name" in data and isinstance(data["position"], list):
                column = temporal[f"/{key}/position/{data['name'][-1]}"]
                assert column["Scalars:scalars"][0] == [data["position"][-1]] and len(column["sequence"]) == counts[key]
            if "points" in data:
                assert len(temporal[f"/{key}/points"]["Points3D:positions"]) == counts[key]


def _headless_viewers(window_size: str) -> set[int]:
    return {
        process.pid
        for process in psutil.process_iter(["cmdline"])
        if {"--headless", window_size} <= set(process.info["cmdline"] or [])
    }


def test_screenshot_shows_the_robot_and_the_plots(lab, tmp_path):
    if not vulkan_drivers():
        unavailable(f"no Vulkan driver for the headless viewer; {INSTALL_HINT}")
    png = screenshot(lab["report"].rrd, tmp_path / "lab.png", width=1601)  # a size no other viewer here has
    assert not _headless_viewers("1601x900"), "a viewer process outlived its screenshot"
    pixels = np.asarray(Image.open(png).convert("RGB")).reshape(-1, 3).astype(int)
    assert len(pixels) >= 1600 * 900
    colours, counts = np.unique(pixels @ [1 << 16, 1 << 8, 1], return_counts=True)
    assert len(colours) > 200 and counts.max() < 0.9 * len(pixels)  # not one flat background
    red, green, blue = pixels.T
    orange = (red > 180) & (green > 50) & (green < 170) & (blue < 60)  # the arm's capsules (rgba 1 0.45 0)
    assert orange.sum() > 2000


def test_screenshot_shows_the_end_of_the_recording(tmp_path):
    """The viewer plays a recording from its start (a blueprint has no play state): the picture is of the end all
    the same. A camera key is black for its first 20 pictures, a minute apart, then white for its last."""
    if not vulkan_drivers():
        unavailable(f"no Vulkan driver for the headless viewer; {INSTALL_HINT}")
    with RecordingWriter(tmp_path / "camera.mcap") as recording:
        for index in range(21):
            picture = np.full((48, 64), 255 if index == 20 else 0, dtype=np.uint8)
            recording.write("camera", "Tensor", messages.get("Tensor").encode(picture), T0 + index * 60 * 10**9)
    png = screenshot(view(tmp_path / "camera.mcap").rrd, tmp_path / "camera.png", width=800, height=600)
    grey = np.asarray(Image.open(png).convert("L"))
    assert (grey > 240).mean() > 0.3, (grey > 240).mean()  # the white picture fills much of the window
    assert files.png_software(png) == f"flowcore {flowcore.__version__}"  # replaced by a later screenshot


def test_screenshot_without_vulkan_says_what_to_install(lab, tmp_path, monkeypatch):
    monkeypatch.setenv("VK_DRIVER_FILES", str(tmp_path / "missing_icd.json"))
    with pytest.raises(ScreenshotError, match="no Vulkan driver .*apt-get install mesa-vulkan-drivers"):
        screenshot(lab["report"].rrd, tmp_path / "x.png")
    with pytest.raises(ScreenshotError, match="no such .rrd file"):
        screenshot(tmp_path / "missing.rrd", tmp_path / "x.png")


def test_the_rrd_a_run_writes_live_renders_headless(tmp_path):
    """The .rrd that `flow run` writes as it goes (its views' process) is pictured by `flow view X.rrd
    --screenshot`, as the one `flow view` converts is: the robot is drawn."""
    if not vulkan_drivers():
        unavailable(f"no Vulkan driver for the headless viewer; {INSTALL_HINT}")
    run = flow("run", "pipelines/swivel_demo.yaml", "--record", str(tmp_path / "demo.mcap"), "--quiet", timeout=120)
    assert run.returncode == 0, run.stderr
    assert cli.main(["view", str(tmp_path / "demo.rrd"), "--screenshot", str(tmp_path / "demo.png")]) == 0
    red, green, blue = np.asarray(Image.open(tmp_path / "demo.png").convert("RGB")).reshape(-1, 3).astype(int).T
    assert ((red > 180) & (green > 50) & (green < 170) & (blue < 60)).sum() > 2000  # the arm's orange capsules


@pytest.mark.timeout(600)  # the whole flagship: about 40 s on two free cores, minutes on a busy machine
def test_the_readme_picture_is_captioned_with_the_flagships_own_drift_times(tmp_path):
    """The README's picture is of its first command's run (docs/rerun.md says how it is taken): its caption names
    the times the drift test fired in that run, as the viewer's time axis shows them (minutes:seconds)."""
    caption = re.search(r"!\[(.*?)\]\(docs/images/swivel_imitation\.png\)", (ROOT / "README.md").read_text())[1]
    out = tmp_path / "flagship.mcap"
    run = flow("run", "pipelines/swivel_imitation.yaml", "--record", str(out), "--quiet", timeout=600)
    assert run.returncode == 0, run.stderr
    fired = [
        time.strftime("%M:%S", time.gmtime(message.time_ns // 10**9))
        for message in read(out, keys=["swivel_imitation/drift"])
        if b'"kind":"drift"' in message.payload
    ]
    assert fired and re.search(r"drift detected at ([\d:, and]+)", caption)[1].replace(" and", ",").split(", ") == fired
