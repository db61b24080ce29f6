"""The mujoco operator: lockstep and wall-clock simulation of a robot arm driven by JointState commands."""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import load_text, run
from flowcore import Sample, messages, pipeline, registry
from flowcore.runtime import Runtime, stopped_by_signals
from operators.joint_targets import JointTargets, sinusoid_targets
from operators.mujoco_op import MujocoOperator, MujocoParams
from operators.robots import load

MS = 1_000_000


def drive(params: MujocoParams, commands: list[tuple[int, dict]], emit=None) -> tuple[MujocoOperator, list]:
    """Feed (event time ns, JointState) commands straight to the operator; return it and what it emitted.

    ``emit(port, data, time_ns)``, when given, is called before each emitted sample is kept.
    """
    out = []

    def keep(port, data, time_ns):
        if emit is not None:
            emit(port, data, time_ns)
        out.append((port, time_ns, data))

    op = MujocoOperator(params, emit=keep)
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


def robot_pipeline(tmp_path, namespace: str, mode: str = "lockstep", duration_s: float = 2):
    """joint_targets (paced in real time for wallclock) -> mujoco arm; commands, states and poses collected."""
    return load_text(tmp_path, f"""
name: robot
namespace: {namespace}
operators:
  - {{name: targets, type: joint_targets, params: {{robot: kuka_lwr4, duration_s: {duration_s},
      realtime: {str(mode == "wallclock").lower()}}}, outputs: {{out: robot/command}}}}
  - {{name: arm, type: mujoco, params: {{robot: kuka_lwr4, rate_hz: 100, mode: {mode}}},
      inputs: {{command: robot/command}}, outputs: {{state: robot/state, ee_pose: robot/ee_pose}}}}
  - {{name: commands, type: test_collect, inputs: {{a: robot/command}}}}
  - {{name: states, type: test_collect, inputs: {{a: robot/state}}}}
  - {{name: poses, type: test_collect, inputs: {{a: robot/ee_pose}}}}
""")


def tracking_errors(poses: list, start_s: float) -> np.ndarray:
    """Distance (m) of each collected ee_pose from the joint_targets trajectory started at ``start_s`` (event time)."""
    robot = load("kuka_lwr4")
    times = np.array([t for _, t, _ in poses]) / 1e9 - start_s
    measured = np.array([[p["position"][axis] for axis in "xyz"] for _, _, p in poses])
    expected = np.array([robot.site_pose(q).translation for q in sinusoid_targets(robot, times)[0]])
    return np.linalg.norm(measured - expected, axis=1)


def test_pipeline_follows_the_commands_within_1_mm_and_is_deterministic(tmp_path, namespace):
    runs = []
    for attempt in range(2):
        code, ops, _ = run(robot_pipeline(tmp_path, f"{namespace}{attempt}"))
        assert code == 0
        runs.append(ops)
    poses = runs[0]["poses"].seen
    assert len(poses) == 200  # 0 .. 1.99 s at 100 Hz: the simulation ends at the last command
    times = np.array([t for _, t, _ in poses]) / 1e9
    assert max(tracking_errors(poses, 0.0)[times >= 0.1]) < 1e-3
    for sink in ("states", "poses"):
        assert runs[0][sink].seen == runs[1][sink].seen
    assert not runs[0]["arm"].counters


def test_wallclock_follows_realtime_commands_within_a_few_mm_publishing_at_the_rate_in_wall_time(tmp_path, namespace):
    before = time.time_ns()
    code, ops, _ = run(robot_pipeline(tmp_path, namespace, mode="wallclock"))
    after = time.time_ns()
    assert code == 0 and set(ops["arm"].counters) <= {"overrun"}  # a busy machine may wake the stepper late
    commands, poses = ops["commands"].seen, ops["poses"].seen
    first_command, last_command = commands[0][1], commands[-1][1]
    stamps = np.array([t for _, t, _ in ops["states"].seen])
    assert before < first_command <= stamps[0] and stamps[-1] < after, "stamped with the wall clock"
    assert set(np.diff(stamps)) == {10 * MS}
    assert stamps[-1] > last_command - 10 * MS, "simulated until the commands ended"
    errors = tracking_errors(poses, first_command / 1e9)
    times = np.array([t for _, t, _ in poses])
    after_warm_up = errors[(times >= first_command + 100 * MS) & (times <= last_command)]
    # a busy machine can stall the paced source or the stepper for a moment: most poses must still be close
    assert len(after_warm_up) > 150 and np.median(after_warm_up) < 2e-3 and np.percentile(after_warm_up, 90) < 5e-3


def test_wallclock_stops_within_2_s_of_ctrl_c(tmp_path, namespace):
    runtime = Runtime(robot_pipeline(tmp_path, namespace, mode="wallclock", duration_s=30), log=lambda line: None)
    interrupted = []

    def ctrl_c():
        interrupted.append(time.monotonic())
        os.kill(os.getpid(), signal.SIGINT)

    timer = threading.Timer(1.0, ctrl_c)
    with stopped_by_signals(runtime.stop):
        timer.start()
        try:
            code = runtime.run()
        finally:
            timer.cancel()  # a SIGINT outside the block would interrupt pytest itself
    returned = time.monotonic()
    ops = {runner.name: runner.operator for runner in runtime.runners}
    assert code == 0 and not runtime.faults
    assert interrupted and returned - interrupted[0] < 2.0
    assert not ops["arm"]._stepper.is_alive()
    assert len(ops["states"].seen) > 30, "it ran until then"


def test_wallclock_counts_a_late_batch_as_an_overrun_and_catches_up():
    home = load("zeno_arm").home.tolist()
    blocked = threading.Event()

    def publish_slowly_once(port, data, time_ns):
        if not blocked.is_set() and threading.current_thread() is not threading.main_thread():
            blocked.set()
            time.sleep(0.05)  # a publisher blocked for 50 ms

    started = time.monotonic()
    op, out = drive(MujocoParams(robot="zeno_arm", rate_hz=100, mode="wallclock"), [(0, {"position": home})],
                    emit=publish_slowly_once)
    time.sleep(0.3)
    op.on_end()
    ran_s = time.monotonic() - started
    assert not op._stepper.is_alive(), "on_end joins the stepping thread"
    published = len(out)
    time.sleep(0.05)
    assert len(out) == published, "nothing is published after on_end"
    assert op.counters["overrun"] >= 1
    stamps = [time_ns for port, time_ns, _ in out if port == "state"]
    assert set(np.diff(stamps)) == {10 * MS}, "caught up: no simulated instant skipped"
    assert abs(len(stamps) - ran_s * 100) <= 3


def test_wallclock_stepping_thread_failure_is_raised_on_the_operator_thread():
    def fail_off_the_main_thread(port, data, time_ns):
        if threading.current_thread() is not threading.main_thread():
            raise ConnectionError("publisher gone")

    home = load("zeno_arm").home.tolist()
    op, _ = drive(MujocoParams(robot="zeno_arm", mode="wallclock"), [(0, {"position": home})],
                  emit=fail_off_the_main_thread)
    op._stepper.join(1.0)
    with pytest.raises(RuntimeError, match="wallclock stepping thread failed: ConnectionError"):
        op.on_end()


def test_entry_points_name_the_operators():
    assert registry.resolve("mujoco") is MujocoOperator
    assert registry.resolve("joint_targets") is JointTargets


def test_robot_demo_pipeline_is_valid():
    demo = pipeline.load(Path(__file__).parent.parent / "pipelines" / "robot_demo.yaml")
    assert [node.spec.type for node in demo.nodes] == ["joint_targets", "mujoco"]
