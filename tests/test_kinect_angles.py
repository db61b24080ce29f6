"""Space-vector joint angles (Li et al., "An Incremental Learning Framework to Enhance Teaching by Demonstration
Based on Multimodal Sensor Fusion", eqs. 1-3): known poses give known angles."""

from __future__ import annotations

import numpy as np
import pytest

from operators.swivel.human_arm import HumanArm
from operators.teaching.kinect_angles import JOINT_NAMES, space_vector_angles, vector_angle

# A left arm in the Kinect frame (X to the camera's left, Y up, Z away from the camera): the shoulder at the
# origin, the torso point straight below it, the neck towards the body's middle (+X), the subject facing -Z.
TORSO, NECK, SHOULDER = [0.0, -0.3, 0.0], [0.2, 0.0, 0.0], [0.0, 0.0, 0.0]


def angles(elbow, wrist, hand) -> dict[str, float]:
    values = space_vector_angles(TORSO, NECK, SHOULDER, elbow, wrist, hand)
    return dict(zip(JOINT_NAMES, np.degrees(values)))


def test_upper_arm_forward_forearm_down():
    elbow, wrist = [0, 0, -0.3], [0, -0.27, -0.3]
    bent_sideways = angles(elbow, wrist, hand=[0.04, -0.3393, -0.3])
    assert bent_sideways == pytest.approx(
        {"shoulder_pitch": 90.0, "shoulder_yaw": 90.0, "shoulder_roll": 90.0, "elbow_pitch": 90.0, "elbow_roll": 90.0}
    )
    bent_in_the_arm_plane = angles(elbow, wrist, hand=[0, -0.31, -0.23072])
    assert bent_in_the_arm_plane["elbow_roll"] == pytest.approx(0.0, abs=1e-6)


def test_upper_arm_out_at_45_degrees():
    elbow = 0.3 * np.array([-np.sqrt(0.5), 0, -np.sqrt(0.5)])  # horizontal, halfway between forward and out
    across = np.array([np.sqrt(0.5), 0, -np.sqrt(0.5)])  # horizontal, at a right angle to the upper arm
    horizontal = angles(elbow, elbow + 0.27 * across, hand=elbow + 0.27 * across + [0, 0.08, 0])
    assert horizontal["shoulder_pitch"] == pytest.approx(90.0)
    assert horizontal["shoulder_yaw"] == pytest.approx(135.0)
    assert horizontal["shoulder_roll"] == pytest.approx(0.0, abs=1e-6)  # forearm in the plane of the shoulder line
    raised = angles(elbow, elbow + [0, 0.27, 0], hand=elbow + [0.05, 0.33, 0])
    assert raised["shoulder_roll"] == pytest.approx(90.0)  # forearm turned up out of that plane
    assert raised["elbow_pitch"] == pytest.approx(90.0)


@pytest.mark.parametrize("degrees", [20.0, 45.0, 70.0, 130.0])
def test_shoulder_pitch_follows_an_arm_raised_forward(degrees):
    raised = np.radians(degrees)
    along = np.array([0, -np.cos(raised), -np.sin(raised)])  # the upper arm, raised from the trunk line
    bend = np.radians(30.0)
    forearm = np.cos(bend) * along + np.sin(bend) * np.array([1.0, 0, 0])  # bent 30 deg towards the body
    result = angles(0.3 * along, 0.3 * along + 0.27 * forearm, 0.3 * along + 0.27 * forearm + [0, 0.08, 0])
    assert result["shoulder_pitch"] == pytest.approx(degrees)
    assert result["shoulder_yaw"] == pytest.approx(90.0)  # still straight ahead of the shoulder
    assert result["elbow_pitch"] == pytest.approx(30.0)


def test_on_the_arm_model_elbow_pitch_is_elbow_flexion_and_pitch_the_angle_from_the_trunk():
    q = np.random.default_rng(1).uniform(
        np.radians([0, 0, -60, 10, -60, -20, -30]), np.radians([90, 60, 60, 140, 60, 20, 60]), (100, 7)
    )
    pose = HumanArm().forward(q)  # a right arm, z up: the torso point below the shoulder, the neck at +y
    values = space_vector_angles(
        pose.shoulder + [0, 0, -0.3],
        pose.shoulder + [0, 0.2, 0],
        pose.shoulder,
        pose.elbow,
        pose.wrist,
        pose.hand,
        up_axis=2,
    )
    assert np.allclose(values[:, JOINT_NAMES.index("elbow_pitch")], q[:, 3])
    assert np.allclose(np.cos(values[:, JOINT_NAMES.index("shoulder_pitch")]), np.cos(q[:, 0]) * np.cos(q[:, 1]))
    upper_arm_direction = (pose.elbow - pose.shoulder)[:, :2]  # its horizontal part
    expected_yaw = np.arccos(upper_arm_direction[:, 1] / np.linalg.norm(upper_arm_direction, axis=1))
    assert np.allclose(values[:, JOINT_NAMES.index("shoulder_yaw")], expected_yaw)


def test_angles_broadcast_over_frames_and_stay_in_zero_to_pi():
    rng = np.random.default_rng(4)
    frames = [rng.normal(size=(50, 3)) for _ in range(6)]
    together = space_vector_angles(*frames)
    assert together.shape == (50, 5)
    assert np.all((together >= 0) & (together <= np.pi))
    assert np.allclose(together[17], space_vector_angles(*(points[17] for points in frames)))


def test_a_zero_vector_names_the_angle_it_spoils():
    neck_above_the_shoulder = [0.0, 0.1, 0.0]  # the shoulder line has no horizontal part: no yaw
    with pytest.raises(ValueError, match="shoulder_yaw is undefined"):
        space_vector_angles(TORSO, neck_above_the_shoulder, SHOULDER, [0, 0, -0.3], [0, 0.27, -0.3], [0.01, 0.35, -0.3])
    with pytest.raises(ValueError, match="elbow_pitch is undefined"):
        vector_angle([0, 0, 0], [1, 0, 0], "elbow_pitch")
