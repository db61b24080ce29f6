"""The mujoco operator: lockstep simulation of a robot arm driven by JointState commands."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from conftest import load_text, run
from flowcore import Sample, messages, pipeline, registry
from operators.joint_targets import JointTargets, sinusoid_targets
from operators.mujoco_op import MujocoOperator, MujocoParams
from operators.robots import load

MS = 1_000_000


def drive(params: MujocoParams, commands: list[tuple[int, dict]]) -> tuple[MujocoOperator, list]:
    """Feed (event time ns, JointState) commands straight to the operator; return it and what it emitted."""
    out = []
    op = MujocoOperator(params, emit=lambda port, data, time_ns: out.append((port, time_ns, data)))
    op.setup()
    for time_ns, data in commands:
        op.on_sample("command", Sample("robot/command", "command", time_ns, data, b""))
    return op, out


def test_lockstep_publishes_at_the_rate_in_simulated_time():
    home = load("zeno_arm").home.tolist()
    commands = [(5 * MS + t * 10 * MS, {"position": home}) for t in range(11)]
    _, out = drive(MujocoParams(robot="zeno_arm", rate_hz=50), commands)
    states = [(time_ns, data) for port, time_ns, data in out if port == "state"]
    assert [time_ns for time_ns, _ in states] == [5 * MS + k * 20 * MS for k in range(6)]
    assert states[0][1]["position"].tolist() == home, "starts at rest at the first command's position"
    for port, _, data in out:
        messages.get(MujocoOperator.outputs[port]).decode(messages.encode(data))


def test_joint_names_may_come_in_any_order():
    robot = load("zeno_arm")
    target = robot.home + 0.1
    in_order = [(t * 10 * MS, {"position": target.tolist()}) for t in range(30)]
    reversed_names = [(t, {"name": list(robot.joint_names)[::-1], "position": target[::-1].tolist(), "velocity": []})
                      for t, _ in in_order]
    _, expected = drive(MujocoParams(robot="zeno_arm"), in_order)
    _, actual = drive(MujocoParams(robot="zeno_arm"), reversed_names)
    assert messages.encode([d for _, _, d in actual]) == messages.encode([d for _, _, d in expected])


def test_bad_commands_are_counted():
    robot = load("kuka_lwr4")
    home = robot.home.tolist()
    beyond = (robot.upper + 0.5).tolist()
    commands = [
        (0, {"position": home}),
        (10 * MS, {"position": beyond}),
        (20 * MS, {"position": home, "velocity": [100.0] * 7}),
        (30 * MS, {"position": home[:6]}),
        (40 * MS, {"name": ["a1", "a2", "a3", "a4", "a5", "a6", "elbow"], "position": home}),
        (50 * MS, {"velocity": [0.0] * 7}),
        (60 * MS, {"position": [float("nan")] * 7}),
        (55 * MS, {"position": home}),
    ]
    op, _ = drive(MujocoParams(robot="kuka_lwr4"), commands)
    assert dict(op.counters) == {
        "clipped_position": 1, "clipped_velocity": 1, "refused_malformed": 3, "refused_nan": 1, "late": 1
    }


def test_unknown_robot_and_too_fast_rate_are_refused_with_the_choices():
    with pytest.raises(ValueError, match="'baxter_arm', 'kuka_iiwa14', 'kuka_lwr4' or 'zeno_arm'"):
        MujocoParams(robot="ur5")
    with pytest.raises(ValueError, match=r"rate_hz 2000 is above the robot's step rate \(1000 Hz\)"):
        MujocoParams(robot="zeno_arm", rate_hz=2000)


def robot_pipeline(tmp_path, namespace: str):
    return load_text(tmp_path, f"""
name: robot
namespace: {namespace}
operators:
  - {{name: targets, type: joint_targets, params: {{robot: kuka_lwr4, duration_s: 2}}, outputs: {{out: robot/command}}}}
  - {{name: arm, type: mujoco, params: {{robot: kuka_lwr4, rate_hz: 100}},
      inputs: {{command: robot/command}}, outputs: {{state: robot/state, ee_pose: robot/ee_pose}}}}
  - {{name: states, type: test_collect, inputs: {{a: robot/state}}}}
  - {{name: poses, type: test_collect, inputs: {{a: robot/ee_pose}}}}
""")


def test_pipeline_follows_the_commands_within_1_mm_and_is_deterministic(tmp_path, namespace):
    robot = load("kuka_lwr4")
    runs = []
    for attempt in range(2):
        code, ops, _ = run(robot_pipeline(tmp_path, f"{namespace}{attempt}"))
        assert code == 0
        runs.append(ops)
    poses = runs[0]["poses"].seen
    assert len(poses) == 200  # 0 .. 1.99 s at 100 Hz: the simulation ends at the last command
    times = np.array([t for _, t, _ in poses]) / 1e9
    measured = np.array([[p["position"][axis] for axis in "xyz"] for _, _, p in poses])
    expected = np.array([robot.site_pose(q).translation for q in sinusoid_targets(robot, times)[0]])
    errors = np.linalg.norm(measured - expected, axis=1)[times >= 0.1]
    assert max(errors) < 1e-3
    for sink in ("states", "poses"):
        assert runs[0][sink].seen == runs[1][sink].seen
    assert not runs[0]["arm"].counters


def test_entry_points_name_the_operators():
    assert registry.resolve("mujoco") is MujocoOperator
    assert registry.resolve("joint_targets") is JointTargets


def test_robot_demo_pipeline_is_valid():
    demo = pipeline.load(Path(__file__).parent.parent / "pipelines" / "robot_demo.yaml")
    assert [node.spec.type for node in demo.nodes] == ["joint_targets", "mujoco"]
