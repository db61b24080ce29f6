"""Swivel-angle null-space control: the swivel Jacobian, the controller in a closed MuJoCo loop (task-priority
against the paper's eq. 18), the limits, the fade, the hand mapping, and the swivel_control operator."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from flowcore import registry
from flowcore.testing import OperatorHarness
from operators.mujoco_sim import ArmSimulator
from operators.swivel.human_arm import HumanArm, swivel_angle, swivel_angle_gradient
from operators.swivel.swivel_control import DEFAULT_OFFSET, FLANGE_IN_HAND, SwivelController
from operators.swivel.swivel_control_op import SwivelControlOperator, SwivelControlParams

DT = 0.001
MS = 1_000_000
HAND = [0.35, -0.15, 0.05, 0.0, 0.3, 0.0]  # a human hand reaching forward, a little right, below the shoulder
SWIVEL = -0.5  # rad: the elbow a little out to the right of its lowest point
START = np.array([-0.5, -1.8, -0.5, -1.25, 0.0, 0.0, 0.0])  # near that pose, the elbow low and out
SETTLED_STEPS = 100  # 100 ms at 1 kHz
RADIUS, CIRCLE_HZ = 0.05, 0.5  # the end effector's circle (m, Hz), in the vertical plane facing the robot
SWIVEL_AMPLITUDE, SWIVEL_HZ = 0.1, 0.25  # the desired swivel's slow sinusoid about SWIVEL (rad, Hz)


def settled(controller: SwivelController, q, position, rotation, swivel, steps: int = 2000) -> np.ndarray:
    """Joint positions at the target, from integrating the controller's commands (no dynamics)."""
    for _ in range(steps):
        q = controller.step(q, position, rotation, swivel).position
    return q


def numeric_gradient(function, q, step: float = 1e-6) -> np.ndarray:
    """Central differences of ``function`` (scalar or vector valued) over the joints: (..., len(q))."""
    columns = []
    for joint in range(len(q)):
        offset = np.zeros(len(q))
        offset[joint] = step
        columns.append((np.asarray(function(q + offset)) - np.asarray(function(q - offset))) / (2 * step))
    return np.stack(columns, axis=-1)


def robot_swivel(controller: SwivelController, q) -> float:
    poses = controller.robot.site_poses(q)
    return float(swivel_angle(*(poses[site].translation for site in ("shoulder", "elbow", "wrist"))))


def test_the_swivel_jacobian_matches_finite_differences_on_the_robot():
    controller = SwivelController("kuka_lwr4")
    rng = np.random.default_rng(7)
    checked = 0
    while checked < 10:
        q = rng.uniform(0.8 * controller.robot.lower, 0.8 * controller.robot.upper)
        if abs(q[3]) < 0.3:  # a nearly straight arm: the swivel angle is ill-conditioned
            continue
        psi, jacobian = controller.swivel_jacobian(q)
        assert psi == pytest.approx(robot_swivel(controller, q))
        np.testing.assert_allclose(jacobian, numeric_gradient(lambda x: robot_swivel(controller, x), q), atol=1e-6)
        checked += 1


def test_the_swivel_gradient_matches_finite_differences_on_the_human_arm():
    arm = HumanArm()
    rng = np.random.default_rng(8)
    for _ in range(10):
        q = rng.uniform(-1.0, 1.0, 7)
        q[3] = rng.uniform(0.4, 2.0)  # elbow bent
        pose = arm.forward(q)
        d_elbow, d_wrist = swivel_angle_gradient(pose.shoulder, pose.elbow, pose.wrist)
        elbow_jacobian = numeric_gradient(lambda x: arm.forward(x).elbow, q)
        wrist_jacobian = numeric_gradient(lambda x: arm.forward(x).wrist, q)
        np.testing.assert_allclose(
            d_elbow @ elbow_jacobian + d_wrist @ wrist_jacobian, numeric_gradient(arm.swivel, q), atol=1e-6
        )


def circle(t: float, centre: np.ndarray):
    """The ee target at time t (starting at ``centre`` + 0, going round a circle next to it), its velocity, and the
    desired swivel and its rate."""
    angle = 2 * math.pi * CIRCLE_HZ * t
    speed = 2 * math.pi * CIRCLE_HZ * RADIUS
    position = centre + RADIUS * np.array([0.0, math.cos(angle) - 1.0, math.sin(angle)])
    velocity = speed * np.array([0.0, -math.sin(angle), math.cos(angle), 0.0, 0.0, 0.0])
    swivel_angle_ = 2 * math.pi * SWIVEL_HZ * t
    return (
        position,
        velocity,
        SWIVEL + SWIVEL_AMPLITUDE * math.sin(swivel_angle_),
        SWIVEL_AMPLITUDE * 2 * math.pi * SWIVEL_HZ * math.cos(swivel_angle_),
    )


def closed_loop(mode: str, duration_s: float = 2.0, swivel_feed_forward: bool = True) -> dict:
    """The controller driving ArmSimulator (position control, 1 kHz, one step per command ``q + qdot dt`` with
    velocity qdot) round the circle: ee errors (m), measured and desired swivel angles (rad), counts. Without
    ``swivel_feed_forward`` the desired swivel rate is fed as 0, which in ``mode="paper"`` (feed-forward only)
    leaves the end-effector task alone, with no null-space term."""
    controller = SwivelController("kuka_lwr4", mode=mode, dt=DT)
    centre, rotation = controller.target_from_hand(HAND)
    start = settled(SwivelController("kuka_lwr4"), START, centre, rotation, SWIVEL)
    sim = ArmSimulator(controller.robot, initial_position=start)
    assert sim.timestep == DT
    ee_errors, measured, desired = [], [], []
    for index in range(round(duration_s / DT)):
        position, twist, swivel, swivel_rate = circle(index * DT, centre)
        step = controller.step(
            sim.state()[0],
            position,
            rotation,
            swivel,
            twist=twist,
            swivel_rate=swivel_rate if swivel_feed_forward else 0.0,
        )
        ee_errors.append(step.ee_error)
        measured.append(step.swivel)
        desired.append(swivel)
        sim.command(step.position, step.velocity)
        sim.step(1)
    return {
        "ee_error": np.array(ee_errors),
        "swivel": np.array(measured),
        "desired": np.array(desired),
        "counts": controller.counts | sim.counts,
    }


@pytest.fixture(scope="module")
def loops():
    return {
        "task_priority": closed_loop("task_priority"),
        "paper": closed_loop("paper"),
        "no null-space term": closed_loop("paper", swivel_feed_forward=False),
    }


def swivel_errors(loop: dict) -> np.ndarray:
    """|desired - measured| swivel (rad) after the first SETTLED_STEPS."""
    return np.abs(loop["desired"] - loop["swivel"])[SETTLED_STEPS:]


def test_task_priority_tracks_the_circle_and_the_swivel_in_mujoco(loops):
    loop = loops["task_priority"]
    assert loop["ee_error"][SETTLED_STEPS:].max() < 1e-3
    assert np.degrees(swivel_errors(loop).max()) < 0.05
    counts = loop["counts"]
    assert counts["clipped_position"] == counts["clipped_velocity"] == counts["scaled_velocity"] == 0


def held_hand_swivel_gain(mode: str, rate: float = 0.2, duration_s: float = 0.5) -> tuple[float, float]:
    """The end effector held on its target while the desired swivel ramps at ``rate`` (rad/s, fed forward) for
    ``duration_s`` in the closed MuJoCo loop: the swivel's change over the desired change, and the largest ee
    error (m)."""
    controller = SwivelController("kuka_lwr4", mode=mode, dt=DT)
    position, rotation = controller.target_from_hand(HAND)
    sim = ArmSimulator(
        controller.robot, initial_position=settled(SwivelController(), START, position, rotation, SWIVEL)
    )
    start, ee_error = controller.step(sim.state()[0], position, rotation, SWIVEL).swivel, 0.0
    for index in range(round(duration_s / DT)):
        step = controller.step(sim.state()[0], position, rotation, SWIVEL + rate * index * DT, swivel_rate=rate)
        ee_error = max(ee_error, step.ee_error)
        sim.command(step.position, step.velocity)
        sim.step(1)
    end = controller.step(sim.state()[0], position, rotation, SWIVEL).swivel
    return (end - start) / (rate * duration_s), ee_error


@pytest.mark.parametrize("mode, low, high", [("task_priority", 0.95, 1.05), ("paper", 0.7, 1.0)])
def test_with_the_hand_held_still_the_null_space_term_turns_the_swivel_the_way_it_is_asked(mode, low, high):
    """The sign of u_psi (eq. 19) agrees with psi's: the paper's feed-forward term turns the swivel forward, short
    of the rate asked (no feedback), while the end effector stays put."""
    gain, ee_error = held_hand_swivel_gain(mode)
    assert low < gain < high
    assert ee_error < 1e-3


def test_on_the_circle_the_papers_term_adds_the_desired_swivel_change_and_leaves_the_end_effectors_drift(loops):
    """Eq. 18 is feed-forward only: against the end-effector task alone, its term adds most of the desired swivel
    change (its gain, short of 1) and leaves the swivel motion the end-effector task makes by itself, which the
    task-priority form's feedback removes."""
    paper, alone = loops["paper"], loops["no null-space term"]
    added, asked = (paper["swivel"] - alone["swivel"])[SETTLED_STEPS:], (paper["desired"] - SWIVEL)[SETTLED_STEPS:]
    gain = float(added @ asked / (asked @ asked))
    assert 0.7 < gain < 1.0
    assert np.degrees(np.abs(alone["swivel"] - SWIVEL).max()) > 2.0  # the end-effector task turns the swivel
    assert np.degrees(swivel_errors(paper).max()) > 20 * np.degrees(swivel_errors(loops["task_priority"]).max())
    assert paper["ee_error"][SETTLED_STEPS:].max() < 1e-3  # the end-effector task is the same in both modes


def test_commands_stay_within_the_joint_limits():
    controller = SwivelController("kuka_lwr4")
    robot = controller.robot
    q = robot.upper - 0.001  # at the upper limits, the target far away and behind: every limit is pushed
    far = np.array([-1.5, 0.5, 0.2])
    for _ in range(200):
        step = controller.step(q, far, np.eye(3), swivel=0.0)
        assert np.all(step.position >= robot.lower) and np.all(step.position <= robot.upper)
        assert np.all(np.abs(step.velocity) <= robot.velocity_limit * (1 + 1e-12))
        np.testing.assert_allclose(step.position, q + step.velocity * DT)
        q = step.position
    assert controller.counts["scaled_velocity"] > 0 and controller.counts["clipped_position"] > 0


def test_the_swivel_task_fades_out_at_a_straight_arm():
    controller = SwivelController("kuka_lwr4")
    straight = np.zeros(7)  # upright, the elbow on the shoulder-wrist axis: no swivel angle
    ee = controller.robot.site_pose(straight, "ee")
    step = controller.step(straight, ee.translation, ee.rotation, swivel=1.0)
    assert step.fade == 0.0 and math.isnan(step.swivel)
    np.testing.assert_allclose(step.velocity, 0.0, atol=1e-12)
    midway = (controller.fade_start + controller.fade_end) / 2  # an elbow angle inside the fade
    bent = np.array([0.0, 0.0, 0.0, math.pi - midway, 0.0, 0.0, 0.0])
    ee = controller.robot.site_pose(bent, "ee")
    assert 0.0 < controller.step(bent, ee.translation, ee.rotation, swivel=1.0).fade < 1.0


def test_the_hand_mapping():
    controller = SwivelController("kuka_lwr4", scale=2.0, offset=[0.1, 0.0, 0.0])
    position, rotation = controller.target_from_hand([0.3, 0.1, -0.2, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(position, controller.shoulder + [0.7, 0.2, -0.4])
    np.testing.assert_allclose(rotation[:, 2], [1.0, 0.0, 0.0])  # a hand pointing forward: the tool axis too
    np.testing.assert_allclose(rotation, FLANGE_IN_HAND)
    assert SwivelController().offset.tolist() == list(DEFAULT_OFFSET)


@pytest.mark.parametrize(
    "arguments, named",
    [
        ({"mode": "nullspace"}, "mode"),
        ({"swivel_gain": -1.0}, "swivel_gain"),
        ({"dt": 0.0}, "dt"),
        ({"fade_start": 3.0, "fade_end": 2.9}, "fade_start"),
        ({"offset": [0.0, 0.0]}, "offset"),
        ({"robot": "zeno_arm"}, "7-DoF"),
    ],
)
def test_the_controller_refuses_bad_parameters_by_name(arguments, named):
    with pytest.raises(ValueError, match=named):
        SwivelController(**arguments)


@pytest.mark.parametrize(
    "params, named",
    [
        ({"mode": "nullspace"}, "mode"),
        ({"position_gain": -1}, "position_gain"),
        ({"offset": [0.1]}, "offset"),
        ({"fade_start": 3.0, "fade_end": 2.0}, "fade_start"),
        ({"dt_s": 0}, "dt_s"),
        ({"robot": "nobody"}, "robot"),
    ],
)
def test_the_operator_refuses_bad_parameters_by_name(params, named):
    with pytest.raises(ValidationError, match=named):
        SwivelControlParams(**params)


def operator(**params) -> tuple[OperatorHarness, list]:
    op = OperatorHarness(SwivelControlOperator, **params)
    return op, op.emitted


def test_the_operator_answers_each_state_with_a_command_the_robot_swivel_and_the_ee_error():
    op, out = operator()
    names = list(op.operator.controller.robot.joint_names)
    controller = SwivelController()
    position = settled(controller, START, *controller.target_from_hand(HAND), SWIVEL)
    state = {"name": names, "position": position.tolist(), "velocity": [0.0] * 7}
    op.feed("state", state, 0)
    op.feed("hand", {"values": HAND}, 0)
    assert out == []  # the swivel has not come yet: the state is held
    op.feed("swivel", {"value": SWIVEL}, 0)
    reversed_state = {"name": names[::-1], "position": position[::-1].tolist()}
    for time_ns in range(1, 4):
        op.feed("state", reversed_state, time_ns)
    assert [port for port, _, _ in out] == ["command", "robot_swivel", "ee_error"] * 4
    command = out[-3].data
    assert command["name"] == names
    np.testing.assert_allclose(command["position"], position + np.asarray(command["velocity"]) * DT)
    assert out[-2].data["value"] == pytest.approx(SWIVEL, abs=1e-6)
    assert out[-1].data["value"] < 1e-6
    assert dict(op.counters) == {"waited_for_target": 1}


def test_the_operator_refuses_what_does_not_fit_and_counts_it():
    op, out = operator()
    op.feed("hand", {"values": HAND[:5]}, 0)
    op.feed("hand", {"values": [math.nan] + HAND[1:]}, 0, as_is=True)  # what the runtime would refuse: the
    op.feed("swivel", {"value": "up"}, 0, as_is=True)  # operator's own guard
    op.feed("state", {"position": [0.0] * 6}, 0)
    op.feed("state", {"position": list(START)}, 1)
    op.feed("state", {"position": list(START)}, 2)  # replaces the held one
    op.end()
    assert out == []
    assert dict(op.counters) == {"refused_malformed": 3, "refused_nan": 1, "dropped_before_target": 2}


def test_the_operator_is_registered_and_declares_its_ports_in_order():
    assert registry.resolve("swivel_control") is SwivelControlOperator
    assert list(SwivelControlOperator.inputs) == ["hand", "swivel", "state"]


def test_the_swivel_offset_maps_a_human_swivel_to_the_robots_and_back_and_the_tool_roll_turns_about_the_tool_axis():
    controller = SwivelController(swivel_offset=math.pi, tool_roll=math.pi / 2)
    assert controller.robot_swivel(-0.3) == pytest.approx(math.pi - 0.3)
    assert controller.robot_swivel(0.5) == pytest.approx(0.5 - math.pi)  # wrapped into (-pi, pi]
    assert controller.human_swivel(controller.robot_swivel(-0.3)) == pytest.approx(-0.3)
    hand = np.array([0.3, -0.1, -0.1, 0.2, -0.3, 0.4])
    _, plain = SwivelController().target_from_hand(hand)
    _, rolled = controller.target_from_hand(hand)
    np.testing.assert_allclose(rolled[:, 2], plain[:, 2], atol=1e-12)  # the tool axis stays
    np.testing.assert_allclose(rolled[:, 0], plain[:, 1], atol=1e-12)  # x turned a quarter turn onto y
    with pytest.raises(ValueError, match="swivel_offset must be a finite angle"):
        SwivelController(swivel_offset=math.nan)


@pytest.mark.parametrize("hold, ahead", [("velocity", 0.001), ("position", 0.0)])
def test_the_held_hand_target_moves_on_at_the_rate_of_its_last_two_samples_unless_the_hold_is_position(hold, ahead):
    op, out = operator(hold=hold)
    names = list(op.operator.controller.robot.joint_names)
    controller = SwivelController()
    position = settled(controller, START, *controller.target_from_hand(HAND), SWIVEL)
    moved = list(HAND)
    moved[0] += 0.002  # 2 mm forward in 20 ms: 0.1 m/s
    for time_ns, hand in ((0, HAND), (20 * MS, moved)):
        op.feed("hand", {"values": hand}, time_ns)
        op.feed("swivel", {"value": SWIVEL}, time_ns)
    op.feed("state", {"name": names, "position": position.tolist()}, 30 * MS)
    wanted = controller.target_from_hand(moved)[0] + np.array([ahead, 0.0, 0.0])  # 10 ms on at 0.1 m/s
    reached = op.operator.controller.robot.site_pose(position, "ee").translation
    assert out[-1].data["value"] == pytest.approx(np.linalg.norm(wanted - reached), abs=1e-9)
