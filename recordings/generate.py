"""Generate the demo recordings: ``python -m recordings.generate [--out DIR] [NAME ...]`` (from the repository root).

Seeded and deterministic: no wall clock, no random state but ``numpy.random.default_rng([SEED, n])`` for the n-th
recording, message times counted from the fixed :data:`EPOCH_NS`, numbers rounded to :data:`DECIMALS` places,
chunks cut by size only. The same seed gives the same bytes (with the same numpy, mcap and zstandard versions).
recordings/README.md documents every channel; the models behind them are here, one function per recording.
"""

from __future__ import annotations

import argparse
import functools
import math
from pathlib import Path
from typing import Callable, NamedTuple

import numpy as np

from flowcore import files, messages
from flowcore.errors import RecordingError
from flowcore.recording import RecordingWriter
from operators.physio.subject import SimulatedSubject, SmoothNoise
from operators.swivel.human_arm import (
    EULER_NAMES,
    JOINT_NAMES,
    HumanArm,
    elbow_position,
    quaternion_from_rotation,
    rotation_from_euler,
)
from operators.teaching.kinect_angles import JOINT_NAMES as KINECT_ANGLES
from operators.teaching.kinect_angles import SKELETON_POINTS, space_vector_angles

SEED = 2024
EPOCH_NS = 1_704_067_200_000_000_000
"""2024-01-01T00:00:00Z: time zero of every recording."""
DECIMALS = 6
"""Every number is rounded to 1e-6 (m, rad, rad/s, s): far below the noise, and it lets zstd compress."""
HERE = Path(__file__).resolve().parent


def _rounded(values) -> list:
    return np.round(np.asarray(values, dtype=float), DECIMALS).tolist()


def _smoothstep(x):
    """Minimum-jerk profile 10x^3 - 15x^4 + 6x^5 on [0, 1]: zero velocity and acceleration at both ends."""
    x = np.clip(x, 0.0, 1.0)
    return x**3 * (10.0 - 15.0 * x + 6.0 * x**2)


class Recording:
    """The messages of one recording, written in time order (stable for equal times) by :meth:`write`."""

    def __init__(self, name: str, description: str):
        self.name, self.description = name, description
        self._items: list[tuple[int, int, str, str, dict]] = []

    def add(self, key: str, type_name: str, data: dict, time_s: float) -> None:
        """Queue ``data`` (a ``type_name`` payload) on ``key`` at ``time_s`` seconds after :data:`EPOCH_NS`."""
        self._items.append((EPOCH_NS + int(round(time_s * 1e9)), len(self._items), key, type_name, data))

    def write(self, path: Path) -> None:
        self._items.sort(key=lambda item: item[:2])
        metadata = {
            "generator": {
                "command": "python -m recordings.generate",
                "recording": self.name,
                "seed": str(SEED),
                "epoch": "2024-01-01T00:00:00Z",
                # In the committed files' bytes: rewording a description means regenerating them.
                "description": self.description,
            }
        }
        # flush_interval_s=inf: chunks end by size only, never by how long the generation takes.
        with RecordingWriter(path, metadata=metadata, flush_interval_s=math.inf) as writer:
            for time_ns, _, key, type_name, data in self._items:
                writer.write(key, type_name, messages.encode(messages.get(type_name).check(data)), time_ns)


# -------------------------------------------------------------------------------------------- teaching (Li et al.)

DEMONSTRATIONS = 18
KINECT_HZ, MYO_HZ = 30.0, 50.0
KINECT_NOISE_M = np.array([0.006, 0.006, 0.012])
"""Per-axis standard deviation of the Kinect points (X, Y, Z=depth): 1.5 cm RMS in 3-D, depth the worst."""
KINECT_JITTER_S, MYO_JITTER_S = 0.002, 0.0005
DROPOUTS = 6
MYO_NOISE = 0.05
"""White noise of the Myo joint velocities (rad/s); a slowly drifting bias comes on top (see :func:`teaching`)."""

# The wiping path as right-arm joint angles (deg, HumanArm order), mirrored onto the demonstrator's left arm:
# rest, raised forward, moved out to the left; there and back along the same path (the "Results" of Li et al.,
# "An Incremental Learning Framework to Enhance Teaching by Demonstration Based on Multimodal Sensor Fusion").
_WIPE_REST = np.radians([10.0, 10.0, 0.0, 20.0, 0.0, 0.0, 35.0])
_WIPE_UP = np.radians([75.0, 15.0, 10.0, 50.0, -30.0, 5.0, 35.0])
_WIPE_SIDE = np.radians([60.0, 55.0, -10.0, 45.0, -50.0, 10.0, 30.0])
# Body frame (origin at the torso point, x forward, y left, z up) in the Kinect camera frame (X to the
# camera's left = the subject's right, Y up, Z from the camera to the subject, who faces it 2.3 m away).
_BODY_TO_KINECT = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]])
_TORSO_IN_KINECT = np.array([0.05, 0.05, 2.3])
_NECK_IN_BODY = np.array([-0.01, 0.0, 0.30])
_LEFT_SHOULDER_IN_BODY = np.array([0.0, 0.18, 0.25])
_MIRROR_TO_LEFT = np.array([1.0, -1.0, 1.0])


class _Demonstration(NamedTuple):
    start: float  # s
    duration: float  # s
    warp: float  # speed profile ds/dtau = 1 + warp cos(2 pi tau): fast at both ends for warp > 0
    up: np.ndarray  # this repetition's raised and sideways waypoints (rad)
    side: np.ndarray


def _demonstrations(rng) -> list[_Demonstration]:
    demonstrations, start = [], 1.5
    for _ in range(DEMONSTRATIONS):
        duration, warp = rng.uniform(3.0, 6.0), rng.uniform(-0.5, 0.5)
        up, side = (waypoint + np.radians(rng.uniform(-4.0, 4.0, 7)) for waypoint in (_WIPE_UP, _WIPE_SIDE))
        demonstrations.append(_Demonstration(start, duration, warp, up, side))
        start += duration + rng.uniform(1.0, 2.0)
    return demonstrations


def _wiping_joints(demonstrations: list[_Demonstration], times) -> np.ndarray:
    """Right-arm joint angles (N, 7) at ``times``: at rest between demonstrations, along the path during them."""
    joints = np.tile(_WIPE_REST, (len(times), 1))
    for demo in demonstrations:
        inside = (times > demo.start) & (times < demo.start + demo.duration)
        tau = (times[inside] - demo.start) / demo.duration
        s = tau + demo.warp * np.sin(2 * np.pi * tau) / (2 * np.pi)
        sigma = 1.0 - np.abs(2.0 * s - 1.0)  # 0 -> 1 -> 0: out and back along the same path
        first = _smoothstep(2.0 * sigma)[:, None]
        second = _smoothstep(2.0 * sigma - 1.0)[:, None]
        joints[inside] = _WIPE_REST + (demo.up - _WIPE_REST) * first + (demo.side - demo.up) * second
    return joints


def _skeleton(arm: HumanArm, joints: np.ndarray) -> np.ndarray:
    """Kinect points (N, 6, 3) in :data:`SKELETON_POINTS` order for right-arm joint angles (N, 7), mirrored left."""
    pose = arm.forward(joints)
    landmarks = np.stack([pose.shoulder, pose.elbow, pose.wrist, pose.hand], axis=1)
    trunk = np.broadcast_to([np.zeros(3), _NECK_IN_BODY], (len(joints), 2, 3))
    body = np.concatenate([trunk, _LEFT_SHOULDER_IN_BODY + _MIRROR_TO_LEFT * landmarks], axis=1)
    return body @ _BODY_TO_KINECT.T + _TORSO_IN_KINECT


def _angles(points: np.ndarray) -> np.ndarray:
    return space_vector_angles(*np.moveaxis(points, 1, 0))


def _true_velocities(arm: HumanArm, demonstrations: list[_Demonstration], times, step: float = 1e-4) -> np.ndarray:
    """Time derivatives (N, 5) of the noise-free space-vector angles, by central differences over ``step`` s."""
    after, before = (_angles(_skeleton(arm, _wiping_joints(demonstrations, times + h))) for h in (step, -step))
    return (after - before) / (2 * step)


def teaching(rng) -> Recording:
    """A demonstrator wipes 18 times; Kinect skeleton and angles at 30 Hz, Myo velocities at 50 Hz: the task of
    Li et al., "An Incremental Learning Framework to Enhance Teaching by Demonstration Based on Multimodal Sensor
    Fusion"."""
    recording = Recording("teaching", "paper 002: wiping demonstrations, Kinect skeleton and angles, Myo velocities")
    arm = HumanArm()
    demonstrations = _demonstrations(rng)
    end = demonstrations[-1].start + demonstrations[-1].duration + 1.0
    names = list(KINECT_ANGLES)

    frames = np.arange(int(end * KINECT_HZ))
    frame_times = frames / KINECT_HZ + np.clip(rng.normal(0.0, KINECT_JITTER_S, len(frames)), -0.006, 0.006)
    truth_points = _skeleton(arm, _wiping_joints(demonstrations, frame_times))
    truth, truth_velocity = _angles(truth_points), _true_velocities(arm, demonstrations, frame_times)
    measured = truth_points + rng.normal(0.0, 1.0, truth_points.shape) * KINECT_NOISE_M
    dropped = np.zeros(len(frames), dtype=bool)
    for part in np.array_split(frames[30:-30], DROPOUTS):
        first = rng.integers(part[0], part[-1] - 10)
        dropped[first : first + rng.integers(2, 9)] = True
    rows = zip(frame_times, _rounded(measured), _rounded(_angles(measured)), _rounded(truth), _rounded(truth_velocity))
    for (t, points, angles, true, true_velocity), lost in zip(rows, dropped):
        recording.add(
            "teaching/truth/joint_angles", "JointState", {"name": names, "position": true, "velocity": true_velocity}, t
        )
        if not lost:
            recording.add(
                "teaching/kinect/skeleton",
                "Points3D",
                {"name": list(SKELETON_POINTS), "points": points, "frame_id": "kinect"},
                t,
            )
            recording.add("teaching/kinect/joint_angles", "JointState", {"name": names, "position": angles}, t)

    count = int(end * MYO_HZ)
    myo_times = 0.007 + np.arange(count) / MYO_HZ + np.clip(rng.normal(0.0, MYO_JITTER_S, count), -0.002, 0.002)
    periods = rng.uniform(60.0, 180.0, len(names))
    bias = rng.uniform(-0.03, 0.03, len(names)) + rng.uniform(0.01, 0.03, len(names)) * np.sin(
        2 * np.pi * myo_times[:, None] / periods + rng.uniform(0, 2 * np.pi, len(names))
    )
    myo = _true_velocities(arm, demonstrations, myo_times) + bias + rng.normal(0.0, MYO_NOISE, bias.shape)
    for t, velocities in zip(myo_times, _rounded(myo)):
        recording.add("teaching/myo/joint_velocity", "JointState", {"name": names, "velocity": velocities}, t)

    for index, demo in enumerate(demonstrations):
        data = {"index": index, "duration_s": round(demo.duration, DECIMALS), "warp": round(demo.warp, DECIMALS)}
        for kind, t in (("demonstration_start", demo.start), ("demonstration_end", demo.start + demo.duration)):
            recording.add("teaching/events", "Event", {"kind": kind, "data": data}, t)
    return recording


# ---------------------------------------------------------------------------------------------- swivel (Su et al.)

SWIVEL_HZ = 30.0
ARM_POINTS = ("shoulder", "elbow", "wrist", "hand")


class _Trajectory(NamedTuple):
    samples: int
    task: str  # "reaching", "tracking" or "mixed"
    drift_to: str | None = None  # the subject after the drift
    drift_sample: int | None = None


SWIVEL_TRAJECTORIES = {
    "train": _Trajectory(2000, "mixed"),
    "test1": _Trajectory(1500, "reaching"),
    "test2": _Trajectory(1500, "tracking"),
    "test3": _Trajectory(1500, "reaching", "B", 750),
    "test4": _Trajectory(1500, "tracking", "C", 1000),
}
RELAXED_ROLL = 0.7
"""theta_x (rad) of a relaxed reaching hand: between palm down (0) and thumb up (pi/2)."""
SWIVEL_VARIABILITY = 0.03
"""Standard deviation (rad) of the smooth within-subject variation added to the swivel model."""


def human_swivel(pose) -> np.ndarray:
    """Subject A's swivel angle (rad) for 6-D hand poses (..., 6) in the shoulder frame: the elbow lifts outward
    (psi more negative) as the hand rises and crosses to the left, and follows the forearm's roll."""
    x, y, z, theta_x, theta_y, theta_z = np.moveaxis(np.asarray(pose, dtype=float), -1, 0)
    return (
        -0.35
        - 0.45 * np.tanh(3.5 * (z + 0.10))
        - 0.40 * np.tanh(3.0 * (y + 0.10))
        - 0.25 * np.sin(1.5 * (theta_x - RELAXED_ROLL))
        + 0.30 * (x - 0.35) * theta_z
    )


SUBJECT_TERMS: dict[str, Callable] = {
    "A": lambda pose: np.zeros(len(pose)),
    # B keeps the elbow low, nearer psi = 0: 0.35 rad, and half the rise with the hand's height.
    "B": lambda pose: 0.35 + 0.225 * np.tanh(3.5 * (pose[:, 2] + 0.10)),
    # C holds the elbow out and couples it to the forearm roll the other way.
    "C": lambda pose: -0.30 + 0.50 * np.sin(1.5 * (pose[:, 3] - RELAXED_ROLL)),
}
"""What each subject adds to :func:`human_swivel`, for hand poses (N, 6)."""


def _relaxed_orientation(arm: HumanArm, positions) -> np.ndarray:
    """Euler angles (..., 3) of a hand in line with subject A's forearm (neutral wrist, no roll) at ``positions``
    (..., 3): a few fixed-point steps of hand direction -> wrist -> swivel angle -> elbow -> forearm direction."""
    positions = np.asarray(positions, dtype=float)
    direction = positions / np.linalg.norm(positions, axis=-1, keepdims=True)
    for _ in range(4):
        pitch, yaw = -np.arcsin(direction[..., 2]), np.arctan2(direction[..., 1], direction[..., 0])
        euler = np.stack([np.zeros_like(pitch), pitch, yaw], axis=-1)
        wrist = positions - arm.hand * direction
        psi = human_swivel(np.concatenate([positions, euler], axis=-1))
        elbow = elbow_position(np.zeros(3), wrist, psi, arm.upper_arm, arm.forearm)
        direction = (wrist - elbow) / np.linalg.norm(wrist - elbow, axis=-1, keepdims=True)
    return euler


def _reach_target(rng, arm: HumanArm) -> np.ndarray:
    """A 6-D hand pose in front of the body, the wrist well inside the arm's reach."""
    while True:
        position = rng.uniform([0.20, -0.40, -0.40], [0.50, 0.15, 0.15])
        if not 0.28 < np.linalg.norm(position) < 0.56:  # within reach before its orientation is worked out
            continue
        euler = _relaxed_orientation(arm, position) + rng.uniform(-0.3, 0.3, 3)
        euler[0] = RELAXED_ROLL + rng.uniform(-0.6, 0.6)
        wrist = position - arm.hand * rotation_from_euler(*euler)[:, 0]
        if 0.25 < np.linalg.norm(wrist) < 0.52:
            return np.concatenate([position, euler])


def _move(start, end, seconds: float) -> np.ndarray:
    steps = round(seconds * SWIVEL_HZ)
    return start + (end - start) * _smoothstep(np.arange(1, steps + 1) / steps)[:, None]


def _sweep(rng, arm: HumanArm) -> np.ndarray:
    """A tracking task: the hand follows a Lissajous curve in front of the body, easing into and out of it."""
    seconds = rng.uniform(8.0, 12.0)
    t = np.arange(int(seconds * SWIVEL_HZ)) / SWIVEL_HZ
    speed = np.minimum(_smoothstep(t / 1.0), _smoothstep((seconds - t) / 1.0))
    tau = np.cumsum(speed) / SWIVEL_HZ
    frequencies, phases = rng.uniform(0.12, 0.30, 3), rng.uniform(0, 2 * np.pi, 3)
    centre, amplitude = np.array([0.35, -0.12, -0.12]), np.array([0.08, 0.15, 0.12])
    positions = centre + amplitude * np.sin(2 * np.pi * np.outer(tau, frequencies) + phases)
    roll_frequency, roll_phase = rng.uniform(0.1, 0.3), rng.uniform(0, 2 * np.pi)
    orientation = _relaxed_orientation(arm, positions)
    orientation[:, 0] = RELAXED_ROLL + 0.5 * np.sin(2 * np.pi * roll_frequency * tau + roll_phase)
    return np.hstack([positions, orientation])


def _hand_poses(rng, arm: HumanArm, task: str, samples: int) -> np.ndarray:
    """6-D hand poses (samples, 6) at :data:`SWIVEL_HZ`: reaches (minimum jerk, then a hold), sweeps, or three
    reaches and a sweep in turn ("mixed")."""
    pieces = [_reach_target(rng, arm)[None, :]]
    while sum(len(piece) for piece in pieces) < samples:
        if task == "reaching" or (task == "mixed" and len(pieces) % 8 != 7):
            target = _reach_target(rng, arm)
            hold = np.tile(target, (int(rng.uniform(0.2, 0.6) * SWIVEL_HZ), 1))
            pieces += [_move(pieces[-1][-1], target, rng.uniform(0.8, 1.6)), hold]
        else:
            sweep = _sweep(rng, arm)
            pieces += [_move(pieces[-1][-1], sweep[0], 1.0), sweep]
    return np.vstack(pieces)[:samples]


def swivel(rng) -> Recording:
    """The human-arm model reaches and tracks; hand pose, swivel angle, arm points; train + 4 tests: the data of
    Su et al., "An Incremental Learning Framework for Human-like Redundancy Optimization of Anthropomorphic
    Manipulators"."""
    recording = Recording("swivel", "paper 000: 7-DoF human arm, 6-D hand pose -> elbow swivel angle, subject drift")
    arm = HumanArm()
    start = 0.0
    for name, trajectory in SWIVEL_TRAJECTORIES.items():
        key = f"swivel/{name}/"
        poses = _hand_poses(rng, arm, trajectory.task, trajectory.samples)
        times = start + np.arange(trajectory.samples) / SWIVEL_HZ
        subject_term = SUBJECT_TERMS["A"](poses)
        start_data = {"trajectory": name, "task": trajectory.task, "samples": trajectory.samples, "subject": "A"}
        recording.add(key + "events", "Event", {"kind": "trajectory_start", "data": start_data}, times[0])
        if trajectory.drift_sample is not None:
            drift, subject = trajectory.drift_sample, trajectory.drift_to
            subject_term[drift:] = SUBJECT_TERMS[subject](poses[drift:])
            change = {
                "kind": "subject_change",
                "text": f"subject A -> {subject}",
                "data": {"sample": drift, "from": "A", "to": subject},
            }
            recording.add(key + "events", "Event", change, times[drift])
        psi = human_swivel(poses) + subject_term + SmoothNoise(rng, (0.05, 0.5))(times, SWIVEL_VARIABILITY)
        rotations = rotation_from_euler(*poses[:, 3:].T)
        joints = arm.inverse(poses[:, :3], rotations, psi)
        landmarks = arm.forward(joints)
        points = np.stack([landmarks.shoulder, landmarks.elbow, landmarks.wrist, landmarks.hand], axis=1)
        quaternions = np.array([quaternion_from_rotation(rotation) for rotation in rotations])
        rows = zip(times, _rounded(poses), _rounded(quaternions), _rounded(psi), _rounded(points), _rounded(joints))
        for t, pose, quaternion, angle, arm_points, joint_angles in rows:
            hand = {"position": dict(zip("xyz", pose[:3])), "orientation": dict(zip("xyzw", quaternion))}
            recording.add(key + "hand_pose", "Vector", {"values": pose, "name": list(EULER_NAMES)}, t)
            recording.add(key + "hand", "Pose", {**hand, "frame_id": "shoulder"}, t)
            recording.add(key + "swivel_angle", "Scalar", {"value": angle}, t)
            points_data = {"name": list(ARM_POINTS), "points": arm_points, "frame_id": "shoulder"}
            recording.add(key + "arm", "Points3D", points_data, t)
            recording.add(key + "joints", "JointState", {"name": list(JOINT_NAMES), "position": joint_angles}, t)
        start = times[-1] + 1.0
    return recording


# ------------------------------------------------------------------------------------ physio (Ashary et al.; MIRA)

PHYSIO_JOINTS = ("shoulder_alpha", "shoulder_beta", "elbow_theta", "elbow_gamma")
SUBJECTS, TRAIN_SUBJECTS = 15, 10
CYCLES, CYCLE_SAMPLES = 3, 60
NORMAL_PERIOD_S = 2.0
SPEEDS = {"slow": 0.7, "normal": 1.0, "fast": 1.3}
RANGES = {"low": 0.9, "normal": 1.0, "high": 1.2}
"""Speed and range factors of the variations (Ashary et al., "Adaptive Motion Imitation for Robot Assisted
Physiotherapy Using DTW and RNN", Fig. 10-11: 0.7x and 1.3x speed, 0.9x and 1.2x range)."""
DEVIATIONS = {
    "slower speed": (0.7, 1.0),
    "faster speed": (1.3, 1.0),
    "lower range": (1.0, 0.9),
    "higher range": (1.0, 1.2),
    "higher range + faster speed": (1.3, 1.2),
    "higher range + slower speed": (0.7, 1.2),
}
"""The test subjects' deliberate deviations from the robot, which moves at normal speed and range: the subject's
speed and range factors (MIRA Table 2's task variations; Ashary et al. Table 3 and Fig. 12 add the last)."""
DEVIATION_CYCLES = 5
"""Robot cycles a deviation trial lasts: a subject at 0.7x speed completes 3.5 of its own."""


class _Task(NamedTuple):
    ranges: tuple  # peak-to-peak per joint (rad) at normal range: the papers' Table 1 weights
    centres: tuple  # rad
    lags: tuple  # phase of each joint behind the cycle (cycles)
    harmonic: tuple  # (relative amplitude, phase) of the second harmonic


PHYSIO_TASKS = {
    # Ashary et al., "Adaptive Motion Imitation for Robot Assisted Physiotherapy Using DTW and RNN", Table 1:
    # the elbow's gamma dominates.
    "hammer": _Task(
        (0.073008, 0.055848, 0.100867, 0.770278), (0.35, 0.20, 0.10, 1.00), (0.05, 0.15, 0.10, 0.0), (0.35, 0.8)
    ),
    # "MIRA: Multi-Joint Imitation with Recurrent Adaptation for Robot-Assisted Rehabilitation", Table 1: alpha,
    # beta and theta.
    "diagonal_lift": _Task(
        (0.685548, 0.592682, 0.741227, 0.042458), (0.70, 0.45, 0.55, 0.25), (0.0, 0.02, 0.08, 0.25), (0.15, 0.3)
    ),
}


def _shape(task: _Task, phase) -> np.ndarray:
    amplitude, harmonic_phase = task.harmonic
    return np.cos(2 * np.pi * phase) + amplitude * np.cos(4 * np.pi * phase + harmonic_phase)


@functools.cache
def _middle_and_half(task: _Task) -> tuple[float, float]:
    """Middle and half the peak-to-peak of :func:`_shape` over a cycle."""
    fine = _shape(task, np.linspace(0.0, 1.0, 3601))
    return (fine.max() + fine.min()) / 2, (fine.max() - fine.min()) / 2


def _waveform(task: _Task, phase, range_factor: float) -> np.ndarray:
    """Joint angles (N, 4) of the robot's motion at cycle phases ``phase`` (N,): each joint swings about its
    centre over ``range_factor`` times its Table 1 range."""
    middle, half = _middle_and_half(task)
    swing = (_shape(task, np.asarray(phase)[:, None] - np.asarray(task.lags)) - middle) / half
    return np.asarray(task.centres) + range_factor * np.asarray(task.ranges) / 2 * swing


def _imitation(subject: SimulatedSubject, task: _Task, times, phase, speed: float, range_factor: float) -> np.ndarray:
    """``subject``'s imitation of ``task``'s motion at ``range_factor``, followed at ``phase`` (cycles) and ``speed``
    over ``times``."""
    return subject.imitate(
        functools.partial(_waveform, task, range_factor=range_factor),
        times,
        phase,
        speed,
        range_factor,
        task.centres,
        task.ranges,
    )


def _add_trial(recording: Recording, key: str, start: float, times, reference, imitated, truth: dict) -> float:
    """Queue one trial on ``key``'s streams from ``start`` (s): its events with ``truth``, the robot's and the
    subject's joint angles at ``start + times``; returns when the next trial starts (a 1 s gap)."""
    recording.add(key + "events", "Event", {"kind": "trial_start", "data": truth}, start)
    for t, robot, human in zip(start + times, _rounded(reference), _rounded(imitated)):
        recording.add(key + "reference", "JointState", {"name": list(PHYSIO_JOINTS), "position": robot}, t)
        recording.add(key + "subject", "JointState", {"name": list(PHYSIO_JOINTS), "position": human}, t)
    recording.add(key + "events", "Event", {"kind": "trial_end", "data": truth}, start + times[-1])
    return start + times[-1] + 1.0


def physio(rng) -> Recording:
    """The robot demonstrates two motions, 15 subjects imitate each in 9 speed x range variations, then the 5 test
    subjects deviate from the robot's normal motion on purpose in 6 ways: the tasks of Ashary et al., "Adaptive
    Motion Imitation for Robot Assisted Physiotherapy Using DTW and RNN" (hammer) and of "MIRA: Multi-Joint
    Imitation with Recurrent Adaptation for Robot-Assisted Rehabilitation" (diagonal lift). The deviation trials
    come after all the others, so the others' draws are those of a recording without them."""
    recording = Recording(
        "physio",
        "papers 001/003: 4-DoF robot reference, 15 imitating subjects, 9 variations "
        "each; 5 test subjects deviating from the robot in 6 ways",
    )
    subjects = [SimulatedSubject.draw(rng, len(PHYSIO_JOINTS)) for _ in range(SUBJECTS)]
    samples = np.arange(CYCLES * CYCLE_SAMPLES)
    phase = samples / CYCLE_SAMPLES
    start = 0.0
    for task_name, task in PHYSIO_TASKS.items():
        key = f"physio/{task_name}/"
        for number, subject in enumerate(subjects, start=1):
            for (speed_name, speed), (range_name, range_factor) in (
                (s, r) for s in SPEEDS.items() for r in RANGES.items()
            ):
                period = NORMAL_PERIOD_S / speed
                times = samples * period / CYCLE_SAMPLES
                reference = _waveform(task, phase, range_factor)
                imitated = _imitation(subject, task, times, phase, speed, range_factor)
                truth = {
                    "task": task_name,
                    "subject": number,
                    "split": "train" if number <= TRAIN_SUBJECTS else "test",
                    "speed": speed_name,
                    "range": range_name,
                    "speed_factor": speed,
                    "range_factor": range_factor,
                    "period_s": round(period, DECIMALS),
                    "cycles": CYCLES,
                    "cycle_samples": CYCLE_SAMPLES,
                    "lag_cycles": round(subject.lag, DECIMALS),
                    "gain": round(subject.gain, DECIMALS),
                    "skill": round(subject.skill, DECIMALS),
                }
                start = _add_trial(recording, key, start, times, reference, imitated, truth)
    samples = np.arange(DEVIATION_CYCLES * CYCLE_SAMPLES)
    phase, times = samples / CYCLE_SAMPLES, samples * NORMAL_PERIOD_S / CYCLE_SAMPLES
    for task_name, task in PHYSIO_TASKS.items():
        key = f"physio/{task_name}/deviation/"
        reference = _waveform(task, phase, 1.0)
        for number, subject in enumerate(subjects[TRAIN_SUBJECTS:], start=TRAIN_SUBJECTS + 1):
            for variation, (speed, range_factor) in DEVIATIONS.items():
                # the subject moves as if following a robot at its own speed and range: its phase runs ``speed``
                # times the robot's
                imitated = _imitation(subject, task, times, speed * phase, speed, range_factor)
                truth = {
                    "task": task_name,
                    "subject": number,
                    "split": "test",
                    "variation": variation,
                    "speed": "normal",
                    "range": "normal",
                    "speed_factor": 1.0,
                    "range_factor": 1.0,
                    "period_s": NORMAL_PERIOD_S,
                    "cycles": DEVIATION_CYCLES,
                    "cycle_samples": CYCLE_SAMPLES,
                    "subject_speed_factor": speed,
                    "subject_range_factor": range_factor,
                    "subject_period_s": round(NORMAL_PERIOD_S / speed, DECIMALS),
                    "lag_cycles": round(subject.lag, DECIMALS),
                    "gain": round(subject.gain, DECIMALS),
                    "skill": round(subject.skill, DECIMALS),
                }
                start = _add_trial(recording, key, start, times, reference, imitated, truth)
    return recording


# ---------------------------------------------------------------------------------------------------- command line

GENERATORS: dict[str, Callable[[np.random.Generator], Recording]] = {
    "teaching": teaching,
    "swivel": swivel,
    "physio": physio,
}


def generate(out: Path, names=tuple(GENERATORS)) -> list[Path]:
    """Write the named recordings to ``out``/NAME.mcap; returns their paths."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for index, (name, make) in enumerate(GENERATORS.items()):
        if name in names:
            paths.append(out / f"{name}.mcap")
            make(np.random.default_rng([SEED, index])).write(paths[-1])
    return paths


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=HERE, help="folder for the .mcap files (default: recordings/)")
    parser.add_argument(
        "names", nargs="*", default=list(GENERATORS), help=f"which recordings: {', '.join(GENERATORS)} (default: all)"
    )
    args = parser.parse_args(argv)
    unknown = sorted(set(args.names) - set(GENERATORS))
    if unknown:
        parser.error(f"unknown recording {', '.join(unknown)}; known: {', '.join(GENERATORS)}")
    try:  # every target checked before the first is written (a YAML named teaching.mcap, --out naming a file)
        for name in args.names:
            target = files.check(args.out / f"{name}.mcap", files.MCAP, what="--out")
            if (partial := files.partial_of(target)).exists():
                raise files.WriteRefused(
                    f"--out {target}: {partial} is left by a generation that was cut short; remove it, then generate "
                    f"again"
                )
        paths = generate(args.out, args.names)
    except (files.WriteRefused, RecordingError) as error:
        parser.error(str(error))
    except OSError as error:
        parser.error(f"--out {args.out}: cannot write the recordings there: {error.strerror}")
    for path in paths:
        print(f"{path}  {path.stat().st_size / 1e6:.2f} MB")


if __name__ == "__main__":
    main()
