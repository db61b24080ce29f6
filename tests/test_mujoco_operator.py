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
from operators.joint_targets import JointTargetsOperator, sinusoid_targets
from operators.mujoco_op import MujocoOperator, MujocoParams
from operators.mujoco_sim import ArmSimulator
from operators.robots import Robot, load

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


def state_times(out: list) -> list[int]:
    return [time_ns for port, time_ns, _ in out if port == "state"]


def test_lockstep_answers_each_command_one_period_later_and_publishes_every_period_between():
    home = load("zeno_arm").home.tolist()
    at_the_rate = [(5 * MS + k * 20 * MS, {"position": home}) for k in range(3)]  # 5, 25, 45
    moved = (np.array(home) + 0.05).tolist()
    commands = at_the_rate + [(105 * MS, {"position": moved})]  # 60 ms after the one before
    _, out = drive(MujocoParams(robot="zeno_arm", rate_hz=50), commands)
    # the start (5), each command's answer 20 ms after it (25, 45, 65), and every 20 ms between 65 and 105
    assert state_times(out) == [5 * MS, 25 * MS, 45 * MS, 65 * MS, 85 * MS, 105 * MS, 125 * MS]
    positions = [data["position"] for port, _, data in out if port == "state"]
    assert positions[0].tolist() == home, "starts at rest at the first command's position"
    assert np.abs(positions[5] - home).max() < 1e-6, "the state at 105 is the one before the command at 105"
    assert np.abs(positions[6] - home).min() > 0.01, "its answer has moved toward it"
    assert [port for port, _, _ in out[:2]] == ["state", "ee_pose"]
    assert state_times(out) == [time_ns for port, time_ns, _ in out if port == "ee_pose"]
    for port, _, data in out:
        messages.get(MujocoOperator.outputs[port]).decode(messages.encode(data))


def test_lockstep_commands_closer_than_a_period_are_late_and_answered_a_period_after_them():
    home = load("zeno_arm").home.tolist()
    commands = [(5 * MS + k * 10 * MS, {"position": home}) for k in range(4)]  # 100 Hz, twice the rate
    op, out = drive(MujocoParams(robot="zeno_arm", rate_hz=50), commands)
    assert state_times(out) == [5 * MS, 25 * MS, 35 * MS, 45 * MS, 55 * MS]
    assert op.counters["late"] == 3
    op.on_sample("command", Sample("robot/command", "command", 0, {"position": home}, b""))  # long past
    assert op.counters["late"] == 4 and state_times(out)[-1] == 55 * MS, "its answer's time has passed: none"


def test_joint_names_may_come_in_any_order():
    robot = load("zeno_arm")
    target = robot.home + 0.1
    in_order = [(t * 10 * MS, {"position": target.tolist()}) for t in range(30)]
    reversed_names = [
        (t, {"name": list(robot.joint_names)[::-1], "position": target[::-1].tolist(), "velocity": []})
        for t, _ in in_order
    ]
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
        "clipped_position": 1,
        "clipped_velocity": 1,
        "refused_malformed": 3,
        "refused_nan": 1,
        "late": 1,
    }


def test_unknown_robot_and_too_fast_rate_are_refused_with_the_choices():
    with pytest.raises(ValueError, match="'baxter_arm', 'kuka_iiwa14', 'kuka_lwr4' or 'zeno_arm'"):
        MujocoParams(robot="ur5")
    with pytest.raises(ValueError, match=r"rate_hz 2000 is above the robot's step rate \(1000 Hz\)"):
        MujocoParams(robot="zeno_arm", rate_hz=2000)


def answer_each_state(op: MujocoOperator, out: list, effort_of, rounds: int, data=None) -> None:
    """A controller closing the loop in lockstep: each state answered by ``{"effort": effort_of(state)}`` (or by
    ``data(state)``) stamped with the state's event time, ``rounds`` times."""
    for _ in range(rounds):
        time_ns, state = next((t, d) for port, t, d in reversed(out) if port == "state")
        command = data(state) if data is not None else {"effort": effort_of(state).tolist()}
        op.on_sample("command", Sample("robot/command", "command", time_ns, command, b""))


@pytest.mark.parametrize("name", ["kuka_lwr4", "zeno_arm"])
def test_effort_control_adds_no_gravity_compensation_a_zero_torque_arm_falls(name):
    robot = load(name)
    op, out = drive(MujocoParams(robot=name, rate_hz=1000, control="effort", initial_state=True), [])
    answer_each_state(op, out, lambda state: np.zeros(robot.nq), rounds=1)
    _, _, state = out[-2]
    # one step from rest under gravity alone: qd = -dt M(q)^-1 g(q), with Pinocchio's M and g
    falling = -0.001 * np.linalg.solve(robot.mass_matrix(robot.home), robot.gravity(robot.home))
    np.testing.assert_allclose(state["velocity"], falling, rtol=1e-9, atol=1e-15)
    assert np.abs(falling).max() > 1e-3 and state["effort"].tolist() == [0.0] * robot.nq
    answer_each_state(op, out, lambda state: np.zeros(robot.nq), rounds=199)
    assert np.abs(out[-2][2]["position"] - robot.home).max() > 0.05, "nothing holds it up"


def test_effort_control_drops_body_gravity_compensation_that_is_not_routed_through_the_actuators(tmp_path):
    robot = load("kuka_lwr4")
    path = tmp_path / "kuka_lwr4_passive_gravcomp.xml"
    path.write_text(robot.mjcf_path.read_text().replace('actuatorgravcomp="true"', 'actuatorgravcomp="false"'))
    sim = ArmSimulator(Robot(path), control="effort")
    assert not sim.model.jnt_actgravcomp.any(), "the compensation would be a passive force"
    sim.step(1)
    falling = -sim.timestep * np.linalg.solve(robot.mass_matrix(robot.home), robot.gravity(robot.home))
    np.testing.assert_allclose(sim.state()[1], falling, rtol=1e-9, atol=1e-15)


def test_effort_control_holds_the_arm_still_with_pinocchio_gravity_in_a_closed_loop():
    robot = load("kuka_lwr4")
    op, out = drive(MujocoParams(robot="kuka_lwr4", control="effort", initial_state=True), [])
    answer_each_state(op, out, lambda state: robot.gravity(state["position"]), rounds=100)
    states = [(time_ns, data) for port, time_ns, data in out if port == "state"]
    assert [time_ns for time_ns, _ in states] == [k * 10 * MS for k in range(101)], "one state a period"
    assert max(np.abs(data["position"] - robot.home).max() for _, data in states) < 1e-9
    assert np.abs(states[-1][1]["velocity"]).max() < 1e-9
    np.testing.assert_allclose(states[-1][1]["effort"], robot.gravity(states[-2][1]["position"]))
    assert not op.counters


def test_effort_control_follows_a_pd_controller_to_a_target():
    robot = load("zeno_arm")
    target = robot.home + 0.2

    def pd(state):
        return 20.0 * (target - state["position"]) - 1.0 * state["velocity"] + robot.gravity(state["position"])

    op, out = drive(MujocoParams(robot="zeno_arm", rate_hz=1000, control="effort", initial_state=True), [])
    answer_each_state(op, out, pd, rounds=3000)
    assert np.abs(out[-2][2]["position"] - target).max() < 1e-3
    assert out[-2][1] == 3000 * MS


def test_effort_commands_clipped_refused_and_malformed_are_counted_and_the_loop_goes_on():
    robot = load("kuka_lwr4")
    gravity = robot.gravity(robot.home)
    beyond = gravity.copy()
    beyond[0] = 2 * robot.effort_limit[0]
    names = list(robot.joint_names)
    commands = [
        {"effort": beyond.tolist()},
        {"effort": [float("nan")] * 7},  # refused: the clipped torque stays in force
        {"position": robot.home.tolist()},  # no effort: malformed
        {"effort": gravity.tolist()[:6]},
        {"name": names[::-1], "effort": gravity[::-1].tolist(), "position": [], "velocity": []},
    ]
    op, out = drive(MujocoParams(robot="kuka_lwr4", control="effort", initial_state=True), [])
    answer_each_state(op, out, None, rounds=len(commands), data=lambda state: commands.pop(0))
    efforts = [data["effort"].tolist() for port, _, data in out if port == "state"]
    clipped = gravity.copy()
    clipped[0] = robot.effort_limit[0]
    assert efforts == [[0.0] * 7] + [clipped.tolist()] * 4 + [gravity.tolist()]
    assert state_times(out) == [k * 10 * MS for k in range(6)], "every command is answered, a bad one too"
    assert dict(op.counters) == {"clipped_effort": 1, "refused_nan": 1, "refused_malformed": 2}


def test_effort_control_starts_at_the_first_commands_position_or_at_initial_position():
    robot = load("zeno_arm")
    effort = robot.gravity(robot.home).tolist()
    start = (robot.home + 0.1).tolist()
    _, out = drive(MujocoParams(robot="zeno_arm", control="effort"), [(7 * MS, {"position": start, "effort": effort})])
    assert out[0][1] == 7 * MS and out[0][2]["position"].tolist() == start
    _, out = drive(MujocoParams(robot="zeno_arm", control="effort", initial_position=start), [(0, {"effort": effort})])
    assert out[0][2]["position"].tolist() == start


def test_the_simulator_refuses_the_other_controls_command():
    with pytest.raises(
        ValueError,
        match=r"command_effort\(effort\) needs control='effort'; this simulator has "
        r"control='position'",
    ):
        ArmSimulator("zeno_arm").command_effort(np.zeros(4))
    with pytest.raises(ValueError, match=r"command\(position, velocity\) needs control='position'"):
        ArmSimulator("zeno_arm", control="effort").command(np.zeros(4))
    with pytest.raises(ValueError, match="control must be 'position' or 'effort', got 'torque'"):
        ArmSimulator("zeno_arm", control="torque")


def test_initial_state_is_published_in_setup_at_start_time_s_and_the_first_command_advances_from_it():
    robot = load("zeno_arm")
    start = (robot.home - 0.1).tolist()
    params = MujocoParams(robot="zeno_arm", rate_hz=50, initial_state=True, initial_position=start, start_time_s=2.0)
    op, out = drive(params, [])
    assert [(port, time_ns) for port, time_ns, _ in out] == [("state", 2000 * MS), ("ee_pose", 2000 * MS)]
    assert out[0][2]["position"].tolist() == start and out[0][2]["velocity"].tolist() == [0.0] * 4
    np.testing.assert_allclose(
        [out[1][2]["position"][axis] for axis in "xyz"], robot.site_pose(np.array(start)).translation, atol=1e-12
    )
    target = (robot.home + 0.1).tolist()
    for time_ns in (2050 * MS, 2030 * MS):  # 50 ms after the start; then one already passed
        op.on_sample("command", Sample("robot/command", "command", time_ns, {"position": target}, b""))
    assert state_times(out) == [2000 * MS, 2020 * MS, 2040 * MS, 2070 * MS]
    assert out[2][2]["position"].tolist() == start, "held at initial_position until the first command"
    assert dict(op.counters) == {"late": 1}
    _, out = drive(MujocoParams(robot="zeno_arm", initial_state=True), [])
    assert out[0][1] == 0 and out[0][2]["position"].tolist() == robot.home.tolist(), "home by default"


def test_a_command_decades_after_the_initial_state_moves_the_clock_instead_of_simulating_the_gap():
    """A recording stamped in epoch time, after an initial state at 0 s: the arm does not step through 54 years."""
    epoch = 1_704_067_200 * 1_000_000_000
    op, out = drive(MujocoParams(robot="zeno_arm", rate_hz=50, initial_state=True, max_gap_s=10), [])
    target = {"position": load("zeno_arm").home.tolist()}
    for time_ns in (5000 * MS, epoch, epoch + 20 * MS):  # 5 s later: stepped; decades: a jump
        op.on_sample("command", Sample("robot/command", "command", time_ns, target, b""))
    times = state_times(out)
    assert times[:2] == [0, 20 * MS] and times[-3:] == [5020 * MS, epoch + 20 * MS, epoch + 40 * MS]
    assert len(times) == 5000 // 20 + 1 + 3 and dict(op.counters) == {"jumped": 1}


def test_wallclock_initial_state_is_stamped_now_and_the_stepping_thread_starts_in_setup():
    robot = load("zeno_arm")
    published_enough = threading.Event()
    stamps = []

    def count_states(port, data, time_ns):
        if port == "state":
            stamps.append(time_ns)
            if len(stamps) == 10:
                published_enough.set()

    before = time.time_ns()
    op, out = drive(
        MujocoParams(robot="zeno_arm", mode="wallclock", control="effort", initial_state=True), [], emit=count_states
    )
    after = time.time_ns()
    assert before <= stamps[0] <= after and op._stepper.is_alive()
    gravity = robot.gravity(robot.home).tolist()
    op.on_sample("command", Sample("robot/command", "command", 0, {"effort": gravity}, b""))  # applied at arrival
    assert published_enough.wait(5.0), "the stepping thread publishes without a command"
    op.on_end()
    assert set(np.diff(stamps)) == {10 * MS}
    assert out[-1][0] == "ee_pose" and out[-2][2]["effort"].tolist() == gravity


def test_bad_start_parameters_are_refused_naming_the_parameter():
    with pytest.raises(
        ValueError,
        match=r"initial_position has 3 values; zeno_arm needs 4, one per joint in its "
        r"order \(shoulder_alpha, ",
    ):
        MujocoParams(robot="zeno_arm", initial_state=True, initial_position=[0.0, 0.0, 0.0])
    with pytest.raises(
        ValueError,
        match=r"initial_position is outside zeno_arm's joint limits \(rad\): "
        r"\w+ = 3 is not within \[-",
    ):
        MujocoParams(robot="zeno_arm", initial_state=True, initial_position=[0.0, 0.0, 0.0, 3.0])
    with pytest.raises(ValueError, match=r"initial_position.3\n  Input should be a finite number"):
        MujocoParams(robot="zeno_arm", initial_state=True, initial_position=[0.0, 0.0, 0.0, float("nan")])
    with pytest.raises(
        ValueError, match="initial_position is where the arm starts before any command: it needs initial_state: true"
    ):
        MujocoParams(robot="zeno_arm", initial_position=[0.0, 0.0, 0.0, 0.0])
    with pytest.raises(
        ValueError,
        match="start_time_s is the event time of the initial state in lockstep mode: it "
        "needs initial_state: true and mode: lockstep",
    ):
        MujocoParams(robot="zeno_arm", start_time_s=1.0)
    with pytest.raises(ValueError, match="start_time_s is the event time"):
        MujocoParams(robot="zeno_arm", mode="wallclock", initial_state=True, start_time_s=1.0)
    with pytest.raises(ValueError, match=r"start_time_s\n  Input should be greater than or equal to 0"):
        MujocoParams(robot="zeno_arm", initial_state=True, start_time_s=-1.0)
    with pytest.raises(ValueError, match=r"control\n  Input should be 'position' or 'effort'"):
        MujocoParams(robot="zeno_arm", control="torque")
    assert MujocoParams(robot="zeno_arm", control="effort", initial_position=[0.0] * 4).initial_position == [0.0] * 4


def robot_pipeline(tmp_path, namespace: str, mode: str = "lockstep", duration_s: float = 2):
    """joint_targets (paced in real time for wallclock) -> mujoco arm; commands, states and poses collected."""
    return load_text(
        tmp_path,
        f"""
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
""",
    )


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
    assert len(poses) == 201  # 0 .. 2.00 s at 100 Hz: the simulation ends a period after the last command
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
    assert code == 128 + signal.SIGINT and not runtime.faults  # 130: a run Ctrl-C cut short
    assert interrupted and returned - interrupted[0] < 2.0
    assert not ops["arm"]._stepper.is_alive()
    assert len(ops["states"].seen) > 30, "it ran until then"


def test_wallclock_counts_a_late_batch_as_an_overrun_and_catches_up():
    home = load("zeno_arm").home.tolist()
    blocked, ran = threading.Event(), threading.Event()
    states = []

    def publish_slowly_once(port, data, time_ns):
        if not blocked.is_set() and threading.current_thread() is not threading.main_thread():
            blocked.set()
            time.sleep(0.05)  # a publisher blocked for 50 ms
        states.append(port == "state")
        if sum(states) == 30:
            ran.set()

    started = time.monotonic()
    op, out = drive(
        MujocoParams(robot="zeno_arm", rate_hz=100, mode="wallclock"),
        [(0, {"position": home})],
        emit=publish_slowly_once,
    )
    assert ran.wait(5.0)
    op.on_end()
    ran_s = time.monotonic() - started
    assert not op._stepper.is_alive(), "on_end joins the stepping thread: nothing publishes after it"
    assert op.counters["overrun"] >= 1
    stamps = [time_ns for port, time_ns, _ in out if port == "state"]
    assert set(np.diff(stamps)) == {10 * MS}, "caught up: no simulated instant skipped"
    assert abs(len(stamps) - ran_s * 100) <= 3


def test_wallclock_stepping_thread_failure_is_raised_on_the_operator_thread():
    def fail_off_the_main_thread(port, data, time_ns):
        if threading.current_thread() is not threading.main_thread():
            raise ConnectionError("publisher gone")

    home = load("zeno_arm").home.tolist()
    op, _ = drive(
        MujocoParams(robot="zeno_arm", mode="wallclock"), [(0, {"position": home})], emit=fail_off_the_main_thread
    )
    op._stepper.join(1.0)
    with pytest.raises(RuntimeError, match="wallclock stepping thread failed: ConnectionError"):
        op.on_end()


def test_entry_points_name_the_operators():
    assert registry.resolve("mujoco") is MujocoOperator
    assert registry.resolve("joint_targets") is JointTargetsOperator


def test_robot_demo_pipeline_is_valid():
    demo = pipeline.load(Path(__file__).parent.parent / "pipelines" / "robot_demo.yaml")
    assert [node.spec.type for node in demo.nodes] == ["joint_targets", "mujoco"]
