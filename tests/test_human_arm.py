"""The 7-DoF human arm: forward and inverse kinematics, the swivel angle's definition, and bad input."""

from __future__ import annotations

import numpy as np
import pytest

from operators.swivel.human_arm import (
    DOWN,
    FOREARM,
    HAND,
    UPPER_ARM,
    HumanArm,
    elbow_position,
    euler_from_rotation,
    quaternion_from_rotation,
    rotation_from_euler,
    rotation_x,
    rotation_z,
    swivel_angle,
    swivel_angle_gradient,
    swivel_direction,
)

# Joint ranges inside the inverse's principal branch (abduction and wrist deviation within +-90 deg, elbow bent).
LOW = np.radians([-30, -60, -80, 10, -80, -60, -60])
HIGH = np.radians([120, 60, 80, 140, 80, 60, 60])


@pytest.fixture
def configurations():
    return np.random.default_rng(7).uniform(LOW, HIGH, (500, 7))


def test_zero_configuration_hangs_straight_down():
    pose = HumanArm().forward(np.zeros(7))
    assert np.allclose(pose.elbow, [0, 0, -UPPER_ARM])
    assert np.allclose(pose.wrist, [0, 0, -UPPER_ARM - FOREARM])
    assert np.allclose(pose.hand, [0, 0, -UPPER_ARM - FOREARM - HAND])
    assert np.allclose(pose.hand_rotation[:, 0], [0, 0, -1])  # fingers down
    assert np.allclose(pose.hand_rotation[:, 1], [1, 0, 0])  # thumb forward, palm against the thigh


def test_joint_axes_move_the_arm_as_documented():
    arm = HumanArm()
    forward = arm.forward(np.radians([90, 0, 0, 0, 0, 0, 0]))
    assert np.allclose(forward.elbow, [UPPER_ARM, 0, 0])  # flexion raises the arm forward
    assert np.allclose(arm.forward(np.radians([0, 90, 0, 0, 0, 0, 0])).elbow, [0, -UPPER_ARM, 0])  # abduction: out
    bent = arm.forward(np.radians([0, 0, 0, 90, 0, 0, 0]))
    assert np.allclose(bent.wrist, [FOREARM, 0, -UPPER_ARM])  # the elbow bends the forearm forward
    turned_out = arm.forward(np.radians([0, 0, 90, 90, 0, 0, 0]))
    assert np.allclose(turned_out.wrist, [0, -FOREARM, -UPPER_ARM])  # external rotation turns it outward
    assert np.allclose(forward.hand_rotation, rotation_x(np.pi / 2))  # arm forward, thumb up: theta_x = 90 deg
    flexed = arm.forward(np.radians([0, 0, 0, 0, 0, 0, 90]))
    assert np.allclose(flexed.hand - flexed.wrist, [0, HAND, 0])  # wrist flexion: towards the palm (+y)


def test_forward_keeps_segment_lengths(configurations):
    pose = HumanArm().forward(configurations)
    assert np.allclose(np.linalg.norm(pose.elbow - pose.shoulder, axis=1), UPPER_ARM)
    assert np.allclose(np.linalg.norm(pose.wrist - pose.elbow, axis=1), FOREARM)
    assert np.allclose(np.linalg.norm(pose.hand - pose.wrist, axis=1), HAND)
    assert np.allclose(pose.hand_rotation @ np.swapaxes(pose.hand_rotation, 1, 2), np.eye(3))


def test_inverse_of_forward_returns_the_configuration(configurations):
    arm = HumanArm()
    pose = arm.forward(configurations)
    assert np.abs(arm.inverse(pose.hand, pose.hand_rotation, arm.swivel(configurations)) - configurations).max() < 1e-9


def test_forward_of_inverse_reaches_hand_pose_and_swivel():
    arm = HumanArm(upper_arm=0.33, forearm=0.25, hand=0.09)
    rng = np.random.default_rng(3)
    rotations = rotation_from_euler(*rng.uniform(-1.2, 1.2, (3, 400)))
    wrists = rng.normal(size=(400, 3))
    wrists *= rng.uniform(0.15, 0.55, (400, 1)) / np.linalg.norm(wrists, axis=1, keepdims=True)
    hands = wrists + arm.hand * rotations[:, :, 0]
    psi = rng.uniform(-3.0, 3.0, 400)
    reached = arm.forward(arm.inverse(hands, rotations, psi))
    assert np.abs(reached.hand - hands).max() < 1e-12
    assert np.abs(reached.hand_rotation - rotations).max() < 1e-12
    assert np.abs(arm.swivel(arm.inverse(hands, rotations, psi)) - psi).max() < 1e-9


def test_swivel_is_zero_with_the_elbow_lowest_and_right_handed_about_the_shoulder_wrist_axis():
    shoulder, wrist = np.zeros(3), np.array([0.45, 0.0, 0.0])
    lowest = np.array([0.2, 0.0, -0.15])
    assert swivel_angle(shoulder, lowest, wrist) == pytest.approx(0.0)
    for degrees in (30.0, 90.0, -120.0, 179.0):
        # Rotating the elbow about n = +x by +angle: right-handed, so towards +y (the subject's left) first.
        turned = rotation_x(np.radians(degrees)) @ lowest
        assert np.degrees(swivel_angle(shoulder, turned, wrist)) == pytest.approx(degrees)
    assert np.degrees(swivel_angle(shoulder, [0.2, -0.15, 0.0], wrist)) == pytest.approx(-90.0)  # out to the right


def test_swivel_does_not_depend_on_where_the_shoulder_is_or_how_the_axis_turns_about_gravity(configurations):
    pose = HumanArm().forward(configurations)
    psi = swivel_angle(pose.shoulder, pose.elbow, pose.wrist)
    offset = np.array([0.3, -1.0, 2.0])
    assert np.allclose(swivel_angle(pose.shoulder + offset, pose.elbow + offset, pose.wrist + offset), psi)
    spin = rotation_z(0.8)  # a rotation about the reference (gravity) keeps every swivel angle
    assert np.allclose(swivel_angle(pose.shoulder @ spin.T, pose.elbow @ spin.T, pose.wrist @ spin.T), psi)
    flipped = swivel_angle(pose.shoulder, pose.elbow, pose.wrist, reference=-DOWN)
    assert np.allclose(np.cos(flipped - psi), -1.0)  # the opposite reference vector shifts it by pi


def test_elbow_position_inverts_swivel_angle():
    rng = np.random.default_rng(5)
    wrists = rng.uniform([0.1, -0.4, -0.5], [0.5, 0.2, 0.2], (300, 3))
    wrists = wrists[np.linalg.norm(wrists, axis=1) < 0.55]
    psi = rng.uniform(-3.1, 3.1, len(wrists))
    elbows = elbow_position(np.zeros(3), wrists, psi, UPPER_ARM, FOREARM)
    assert np.allclose(np.linalg.norm(elbows, axis=1), UPPER_ARM)
    assert np.allclose(np.linalg.norm(wrists - elbows, axis=1), FOREARM)
    assert np.allclose(swivel_angle(np.zeros(3), elbows, wrists), psi)


def test_swivel_gradient_matches_finite_differences(configurations):
    pose = HumanArm().forward(configurations[:50])
    d_elbow, d_wrist = swivel_angle_gradient(pose.shoulder, pose.elbow, pose.wrist)
    step = 1e-6
    for axis in range(3):
        nudge = np.eye(3)[axis] * step
        numeric_elbow = (
            swivel_angle(pose.shoulder, pose.elbow + nudge, pose.wrist)
            - swivel_angle(pose.shoulder, pose.elbow - nudge, pose.wrist)
        ) / (2 * step)
        numeric_wrist = (
            swivel_angle(pose.shoulder, pose.elbow, pose.wrist + nudge)
            - swivel_angle(pose.shoulder, pose.elbow, pose.wrist - nudge)
        ) / (2 * step)
        assert np.allclose(d_elbow[:, axis], numeric_elbow, atol=1e-5)
        assert np.allclose(d_wrist[:, axis], numeric_wrist, atol=1e-5)


def test_the_swivel_direction_is_where_the_elbow_goes_as_psi_grows_and_eq_19_as_printed_is_its_opposite(configurations):
    pose = HumanArm().forward(configurations[:50])
    direction = swivel_direction(pose.shoulder, pose.elbow, pose.wrist)
    assert np.allclose(np.linalg.norm(direction, axis=-1), 1.0)
    step = 1e-6
    rate = (
        swivel_angle(pose.shoulder, pose.elbow + step * direction, pose.wrist)
        - swivel_angle(pose.shoulder, pose.elbow - step * direction, pose.wrist)
    ) / (2 * step)
    upper_arm, forearm = pose.elbow - pose.shoulder, pose.wrist - pose.elbow
    axis = (pose.wrist - pose.shoulder) / np.linalg.norm(pose.wrist - pose.shoulder, axis=-1, keepdims=True)
    radius = np.linalg.norm(upper_arm - np.sum(upper_arm * axis, axis=-1, keepdims=True) * axis, axis=-1)
    assert np.allclose(rate, 1.0 / radius, rtol=1e-5)  # psi grows at 1 / radius per metre along it
    printed = np.cross(upper_arm, forearm)  # eq. 19's SE x EW
    assert np.allclose(printed / np.linalg.norm(printed, axis=-1, keepdims=True), -direction)


def test_euler_and_quaternion_helpers():
    angles = np.random.default_rng(2).uniform([-3, -1.5, -3], [3, 1.5, 3], (200, 3))
    rotations = rotation_from_euler(*angles.T)
    assert np.allclose(euler_from_rotation(rotations), angles)
    for rotation in rotations:
        x, y, z, w = quaternion_from_rotation(rotation)
        assert w >= 0 and np.hypot(np.hypot(x, y), np.hypot(z, w)) == pytest.approx(1.0)
        expected = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
        assert np.allclose(expected, rotation)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: HumanArm(upper_arm=0.0), "upper_arm must be a length > 0 m"),
        (lambda: HumanArm(hand=-0.1), "hand must be a length > 0 m"),
        (lambda: HumanArm(reference=[0, 0, 0]), "reference must be a nonzero 3-vector"),
        (lambda: HumanArm().forward(np.zeros(6)), "q must hold 7 joint angles"),
        (lambda: HumanArm().forward([0, 0, 0, np.nan, 0, 0, 0]), "q must be finite"),
        (
            lambda: HumanArm().inverse([0.9, 0, 0], np.eye(3), 0.0),
            "wrist out of reach: shoulder-wrist distance 0.8200 m",
        ),
        (lambda: HumanArm().inverse([0.5, 0, 0], np.eye(2), 0.0), "hand_rotation (..., 3, 3)"),
        (
            lambda: HumanArm().inverse([0, 0, -0.3], rotation_from_euler(0, np.pi / 2, 0), 0.0),
            "reference vector is along the shoulder-wrist axis",
        ),
        (lambda: swivel_angle([0, 0, 0], [0.2, 0, 0], [0.5, 0, 0]), "elbow is on the shoulder-wrist axis"),
        (lambda: swivel_angle([0, 0, 0], [0.2, 0, 0], [0, 0, 0]), "the wrist is at the shoulder"),
        (lambda: swivel_direction([0, 0, 0], [0.2, 0, 0], [0.5, 0, 0]), "elbow is on the shoulder-wrist axis"),
        (lambda: swivel_direction([0, 0, 0], [0.2, 0, 0], [0, 0, 0]), "the wrist or the elbow is at the shoulder"),
    ],
)
def test_bad_input_says_what_is_wrong(make, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)").replace(".", r"\.")):
        make()
