"""A 7-DoF human arm (spherical shoulder, revolute elbow, spherical wrist) and its elbow swivel angle.

Plain numpy, no runtime: the demo-recording generator moves it, and swivel operators can share its swivel
definition (:func:`swivel_angle`, :func:`elbow_position`, :func:`swivel_angle_gradient`) on human and robot arms.

Frames and conventions (one place, used by everything below):

- Base frame: origin at the shoulder of a **right** arm, x forward, y to the subject's left, z up (m).
- Zero configuration: the arm hangs straight down (-z), the palm against the thigh, the thumb forward; every
  joint frame is then parallel to the base frame.
- Joint axes at zero, in order (rad, right-handed about the axis):
  ``shoulder_flexion`` -y (raises the arm forward), ``shoulder_abduction`` -x (raises it to the side),
  ``shoulder_rotation`` -z (about the upper arm, shoulder to elbow; positive turns a bent forearm outward:
  external rotation), ``elbow_flexion`` -y (bends the forearm forward), ``forearm_rotation`` -z (about the
  forearm, elbow to wrist; positive supinates, negative pronates), ``wrist_deviation`` -y (positive towards the
  thumb: radial), ``wrist_flexion`` +x (positive towards the palm). Shoulder and wrist are Y-X-Z and Z-Y-X Euler
  chains: :meth:`HumanArm.inverse` returns the solution with abduction and wrist deviation in [-90, 90] degrees;
  those chains are singular at +-90 (upper arm horizontal to the side, wrist bent a right angle).
- Hand frame: x points out of the hand (wrist to fingertips), z out of the back of the hand, y = z cross x (the
  thumb side of this right hand). At zero the palm faces the thigh and the thumb points forward. A hand pointing
  forward with the palm down has the identity rotation; turning its thumb up (a handshake) is theta_x = +90 deg.
- Hand Euler angles (the paper's 6-D pose ``[x, y, z, theta_x, theta_y, theta_z]``): fixed-axis X-Y-Z,
  ``R = Rz(theta_z) Ry(theta_y) Rx(theta_x)``; singular when the hand points straight up or down.

Swivel angle (Su, Qi, Hu, Karimi, Ferrigno, De Momi, "An Incremental Learning Framework for Human-like
Redundancy Optimization of Anthropomorphic Manipulators", Fig. 1-2). This is the one definition of psi and of its
sign; the swivel controller, the recordings and the motion-capture import all use it:

- Axis: the elbow moves on a circle about the shoulder-wrist axis ``n = (W - S) / |W - S|``, pointing from the
  shoulder S to the wrist W.
- Zero: the reference plane holds ``n`` and a fixed reference vector (default :data:`DOWN`, gravity); psi = 0
  puts the elbow where that vector points, the lowest point of its circle.
- Sign: psi is the angle from the reference plane to the arm plane (S, E, W), right-handed about ``n``: with the
  right thumb along ``n`` (shoulder to wrist), psi grows as the fingers curl. The elbow then moves along
  ``n x (E - S)`` (:func:`swivel_direction`). For a right arm reaching forward, negative psi lifts the elbow
  outward (to the right).
- Undefined: where the elbow is on the axis (a straight arm) or the reference vector is along it (the
  shoulder-wrist axis vertical, with gravity as the reference).

The paper fixes no sign. Its elbow direction ``u_psi = SE x EW / |SE x EW|`` (eq. 19) is ``-n x (E - S)`` up to
its length, the direction in which psi as defined here shrinks: a controller that uses it with this psi must turn
it round (:func:`swivel_direction` does). The paper leaves the reference vector to its reference [13]; gravity is
used here because it makes psi = 0 the relaxed, hanging elbow whatever the hand does.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

UPPER_ARM = 0.30
"""Shoulder-elbow length (m) of a typical adult."""
FOREARM = 0.27
"""Elbow-wrist length (m) of a typical adult."""
HAND = 0.08
"""Wrist to the hand point (m): the centre of the palm, where a tracked 'hand' joint sits."""
DOWN = np.array([0.0, 0.0, -1.0])
"""Default swivel reference vector: gravity in the base frame."""

JOINT_NAMES = (
    "shoulder_flexion",
    "shoulder_abduction",
    "shoulder_rotation",
    "elbow_flexion",
    "forearm_rotation",
    "wrist_deviation",
    "wrist_flexion",
)
EULER_NAMES = ("x", "y", "z", "theta_x", "theta_y", "theta_z")

# Hand frame at zero configuration: fingers (x) down, thumb (y) forward, back of the hand (z) outward (-y).
_HAND_AT_ZERO = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])
_TINY = 1e-9


def _about(axis: int, angle) -> np.ndarray:
    """Rotation matrices (..., 3, 3) by ``angle`` (rad, any shape) about base axis ``axis`` (0, 1, 2 = x, y, z)."""
    angle = np.asarray(angle, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    rotation = np.zeros(angle.shape + (3, 3))
    i, j = (axis + 1) % 3, (axis + 2) % 3
    rotation[..., axis, axis] = 1.0
    rotation[..., i, i], rotation[..., i, j], rotation[..., j, i], rotation[..., j, j] = c, -s, s, c
    return rotation


def rotation_x(angle) -> np.ndarray:
    return _about(0, angle)


def rotation_y(angle) -> np.ndarray:
    return _about(1, angle)


def rotation_z(angle) -> np.ndarray:
    return _about(2, angle)


def rotation_from_euler(theta_x, theta_y, theta_z) -> np.ndarray:
    """``Rz(theta_z) Ry(theta_y) Rx(theta_x)``: the hand orientation of a 6-D pose (see the module docstring)."""
    return rotation_z(theta_z) @ rotation_y(theta_y) @ rotation_x(theta_x)


def euler_from_rotation(rotation) -> np.ndarray:
    """``[theta_x, theta_y, theta_z]`` (..., 3) with ``rotation == rotation_from_euler(*angles)`` and theta_y in
    [-pi/2, pi/2], for rotations (..., 3, 3).

    >>> angles = euler_from_rotation(rotation_from_euler(0.3, -0.2, 1.0))
    >>> np.round(angles, 6).tolist()
    [0.3, -0.2, 1.0]
    """
    r = np.asarray(rotation, dtype=float)
    theta_y = np.arcsin(np.clip(-r[..., 2, 0], -1.0, 1.0))
    return np.stack([np.arctan2(r[..., 2, 1], r[..., 2, 2]), theta_y, np.arctan2(r[..., 1, 0], r[..., 0, 0])], axis=-1)


def quaternion_from_rotation(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion ``[x, y, z, w]`` (w >= 0) of a rotation matrix, the order of a Pose message.

    >>> np.round(quaternion_from_rotation(rotation_z(np.pi / 2)), 6).tolist()
    [0.0, 0.0, 0.707107, 0.707107]
    """
    m = rotation
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    # Shepperd's method: divide by the largest of the four candidates, never by a small number.
    candidates = np.array([trace, m[0, 0], m[1, 1], m[2, 2]])
    k = int(np.argmax(candidates))
    if k == 0:
        w = np.sqrt(1.0 + trace) / 2.0
        q = np.array([(m[2, 1] - m[1, 2]) / (4 * w), (m[0, 2] - m[2, 0]) / (4 * w), (m[1, 0] - m[0, 1]) / (4 * w), w])
    else:
        i, j, n = k - 1, k % 3, (k + 1) % 3
        q = np.empty(4)
        q[i] = np.sqrt(1.0 + 2.0 * m[i, i] - trace) / 2.0
        q[j] = (m[j, i] + m[i, j]) / (4 * q[i])
        q[n] = (m[n, i] + m[i, n]) / (4 * q[i])
        q[3] = (m[n, j] - m[j, n]) / (4 * q[i])
    return q if q[3] >= 0 else -q


def swivel_angle(shoulder, elbow, wrist, reference=DOWN) -> np.ndarray:
    """Elbow swivel angle psi (rad, in (-pi, pi]) of shoulder, elbow and wrist positions.

    Fig. 1-2 of Su et al., "An Incremental Learning Framework for Human-like Redundancy Optimization of
    Anthropomorphic Manipulators". The angle from the plane (``n``, ``reference``) to the arm plane (S, E, W),
    right-handed about the shoulder-wrist axis ``n``; any leading axes broadcast (arrays of shape (..., 3)).
    Raises ValueError where it is undefined: a straight arm (elbow on the axis) or a reference vector along the
    axis.

    >>> float(swivel_angle([0, 0, 0], [0.1, 0, -0.3], [0.5, 0, 0]))  # elbow straight below the axis
    0.0
    >>> round(float(np.degrees(swivel_angle([0, 0, 0], [0.1, -0.3, 0], [0.5, 0, 0]))), 6)  # elbow out to the right
    -90.0
    """
    n, x, y = _swivel_frame(shoulder, elbow, wrist, reference)
    return np.arctan2(y, x)


def swivel_direction(shoulder, elbow, wrist) -> np.ndarray:
    """The unit vector (..., 3) along which the elbow moves when its swivel angle grows: the elbow circle's tangent
    ``n x (E - S) / |n x (E - S)|``, ``n`` the shoulder-wrist axis (the sign in the module docstring).

    This is eq. 19's ``u_psi`` of Su et al., "An Incremental Learning Framework for Human-like Redundancy
    Optimization of Anthropomorphic Manipulators", with its sign made to agree with :func:`swivel_angle`: the
    paper prints ``SE x EW``, which is minus this vector. It does not depend on the reference vector. Raises
    ValueError where the elbow is on the axis (a straight arm) or the wrist at the shoulder.

    >>> (swivel_direction([0, 0, 0], [0.1, 0, -0.3], [0.5, 0, 0]) + 0.0).tolist()  # the elbow below: psi grows leftward
    [0.0, 1.0, 0.0]
    """
    shoulder, elbow, wrist = (np.asarray(v, dtype=float) for v in (shoulder, elbow, wrist))
    axis, upper_arm = wrist - shoulder, elbow - shoulder
    tangent = _cross(axis, upper_arm)
    length = np.linalg.norm(tangent, axis=-1, keepdims=True)
    scale = np.linalg.norm(axis, axis=-1, keepdims=True) * np.linalg.norm(upper_arm, axis=-1, keepdims=True)
    if np.any(scale < _TINY):
        raise ValueError("swivel direction undefined: the wrist or the elbow is at the shoulder")
    if np.any(length < _TINY * scale):
        raise ValueError("swivel direction undefined: the elbow is on the shoulder-wrist axis (straight arm)")
    return tangent / length


def swivel_angle_gradient(shoulder, elbow, wrist, reference=DOWN) -> tuple[np.ndarray, np.ndarray]:
    """``(dpsi/d_elbow, dpsi/d_wrist)`` (rad/m, each (..., 3)) of :func:`swivel_angle`.

    With an arm's position Jacobians they give the swivel Jacobian ``J_psi = dpsi/dE J_E + dpsi/dW J_W`` that a
    task-priority swivel controller needs (Su et al., "An Incremental Learning Framework for Human-like
    Redundancy Optimization of Anthropomorphic Manipulators", eq. 18). ``dpsi/dE`` is the elbow-circle tangent
    (:func:`swivel_direction`) divided by the circle radius; the shoulder gradient is ``-(dpsi/dE + dpsi/dW)``.

    >>> d_elbow, d_wrist = swivel_angle_gradient([0, 0, 0], [0.1, 0, -0.3], [0.5, 0, 0])
    >>> (np.round(d_elbow, 6) + 0.0).tolist()  # moving the elbow left (+y) turns psi positive, 1 / (0.3 m) per m
    [0.0, 3.333333, 0.0]
    """
    shoulder, elbow, wrist, reference = (np.asarray(v, dtype=float) for v in (shoulder, elbow, wrist, reference))
    n, x, y = _swivel_frame(shoulder, elbow, wrist, reference)
    e = elbow - shoulder
    axis_length = np.linalg.norm(wrist - shoulder, axis=-1, keepdims=True)
    r_dot_n = np.sum(reference * n, axis=-1, keepdims=True)
    e_dot_n = np.sum(e * n, axis=-1, keepdims=True)
    x, y = x[..., None], y[..., None]
    # psi = atan2(Y, X) with Y = n.(r x e), X = r.e - (r.n)(e.n); e = E - S, n = (W - S) / |W - S|.
    dy_de, dx_de = _cross(n, reference), reference - r_dot_n * n
    dy_dn, dx_dn = _cross(reference, e), -r_dot_n * e - e_dot_n * reference
    squared = x**2 + y**2
    d_elbow = (x * dy_de - y * dx_de) / squared
    d_n = (x * dy_dn - y * dx_dn) / squared
    d_wrist = (d_n - np.sum(d_n * n, axis=-1, keepdims=True) * n) / axis_length  # dn/dW = (I - n n^T) / |W - S|
    return d_elbow, d_wrist


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` over the last axis: ``np.cross``'s result, with Pinocchio's skew matrix for two single vectors, for
    which ``np.cross``'s generality is most of its cost (a controller calls this at every step)."""
    if a.ndim == 1 and b.ndim == 1:
        import pinocchio as pin  # imported where it computes: naming a swivel operator's parameters needs none

        return pin.skew(a) @ b
    return np.cross(a, b)


def _swivel_frame(shoulder, elbow, wrist, reference):
    """The axis ``n`` and the elbow's coordinates along the reference direction and ``n x reference``
    (both scaled by the length of the reference's projection, which leaves their angle unchanged)."""
    shoulder, elbow, wrist, reference = (np.asarray(v, dtype=float) for v in (shoulder, elbow, wrist, reference))
    axis = wrist - shoulder
    axis_length = np.linalg.norm(axis, axis=-1, keepdims=True)
    if np.any(axis_length < _TINY):
        raise ValueError("swivel angle undefined: the wrist is at the shoulder")
    n = axis / axis_length
    e = elbow - shoulder
    r_dot_n = np.sum(reference * n, axis=-1)
    e_dot_n = np.sum(e * n, axis=-1)
    x = np.sum(reference * e, axis=-1) - r_dot_n * e_dot_n
    y = np.sum(n * _cross(reference, e), axis=-1)
    if np.any(np.linalg.norm(reference, axis=-1) ** 2 - r_dot_n**2 < _TINY):
        raise ValueError("swivel angle undefined: the reference vector is along the shoulder-wrist axis (or zero)")
    if np.any(np.sum(e * e, axis=-1) - e_dot_n**2 < _TINY):
        raise ValueError("swivel angle undefined: the elbow is on the shoulder-wrist axis (straight arm)")
    return n, x, y


def elbow_position(shoulder, wrist, swivel, upper_arm: float, forearm: float, reference=DOWN) -> np.ndarray:
    """The elbow position (m) with swivel angle ``swivel`` for a shoulder and wrist ``upper_arm + forearm`` apart
    at most: the point of the elbow circle at that angle (the inverse of :func:`swivel_angle`). Broadcasts over
    leading axes: positions (..., 3), swivel (...).

    >>> np.round(elbow_position([0, 0, 0], [0, 0, -0.5], 0.0, 0.3, 0.3, reference=[1, 0, 0]), 6).tolist()
    [0.165831, 0.0, -0.25]
    """
    shoulder, wrist, reference = (np.asarray(v, dtype=float) for v in (shoulder, wrist, reference))
    swivel = np.asarray(swivel, dtype=float)[..., None]
    axis = wrist - shoulder
    distance = np.linalg.norm(axis, axis=-1, keepdims=True)
    reachable = (abs(upper_arm - forearm) < distance) & (distance < upper_arm + forearm)
    if not np.all(reachable):
        worst = float(distance[~reachable].flat[0])
        raise ValueError(
            f"wrist out of reach: shoulder-wrist distance {worst:.4f} m must lie strictly between "
            f"|upper_arm - forearm| = {abs(upper_arm - forearm):.4f} and "
            f"upper_arm + forearm = {upper_arm + forearm:.4f} m"
        )
    n = axis / distance
    u = reference - np.sum(reference * n, axis=-1, keepdims=True) * n
    u_length = np.linalg.norm(u, axis=-1, keepdims=True)
    if np.any(u_length < _TINY):
        raise ValueError("swivel angle undefined: the reference vector is along the shoulder-wrist axis (or zero)")
    u = u / u_length
    v = _cross(n, u)
    cos_shoulder = (upper_arm**2 + distance**2 - forearm**2) / (2 * upper_arm * distance)
    along, radius = upper_arm * cos_shoulder, upper_arm * np.sqrt(1.0 - cos_shoulder**2)
    return shoulder + along * n + radius * (np.cos(swivel) * u + np.sin(swivel) * v)


class ArmPose(NamedTuple):
    """Positions (m, (..., 3)) of the arm's landmarks and the hand orientation ((..., 3, 3)), in the base frame."""

    shoulder: np.ndarray
    elbow: np.ndarray
    wrist: np.ndarray
    hand: np.ndarray
    hand_rotation: np.ndarray

    def euler_pose(self) -> np.ndarray:
        """The paper's 6-D hand pose ``[x, y, z, theta_x, theta_y, theta_z]`` (m, rad)."""
        return np.concatenate([self.hand, euler_from_rotation(self.hand_rotation)], axis=-1)


class HumanArm:
    """Kinematic 7-DoF human arm: forward kinematics, elbow swivel angle, and the inverse for a hand pose + swivel.

    A spherical shoulder (three joints), a revolute elbow and a spherical wrist, the human upper-limb chain of
    Su et al., "An Incremental Learning Framework for Human-like Redundancy Optimization of Anthropomorphic
    Manipulators" (Fig. 3, link lengths ``d_j``). Frames, joint axes and the swivel convention are in the module
    docstring. The inverse is closed-form: the wrist follows from the hand pose, the elbow from the swivel angle
    (:func:`elbow_position`), the seven joints from the three segment directions. Every method broadcasts over
    leading axes, so a whole trajectory (N, 7) goes through in one call.

    Parameters
    ----------
    upper_arm, forearm, hand
        Segment lengths (m): shoulder-elbow, elbow-wrist, wrist-hand point. Defaults: an adult, 0.30, 0.27, 0.08.
    reference
        Swivel reference vector in the base frame; default :data:`DOWN` (gravity).

    Examples
    --------
    >>> arm = HumanArm()
    >>> q = np.radians([40.0, 20.0, 10.0, 70.0, -30.0, 10.0, 20.0])  # reaching forward, forearm pronated
    >>> pose = arm.forward(q)
    >>> np.round(pose.hand, 3).tolist()
    [0.495, -0.168, -0.088]
    >>> psi = arm.swivel(q)
    >>> round(float(np.degrees(psi)), 2)
    -8.67
    >>> np.allclose(arm.inverse(pose.hand, pose.hand_rotation, psi), q)
    True

    References
    ----------
    H. Su, W. Qi, Y. Hu, H. R. Karimi, G. Ferrigno, E. De Momi, "An Incremental Learning Framework for Human-like
    Redundancy Optimization of Anthropomorphic Manipulators", IEEE: Sec. II-A, Fig. 1-3 (swivel angle, 7-DoF chain).
    """

    def __init__(self, upper_arm: float = UPPER_ARM, forearm: float = FOREARM, hand: float = HAND, reference=DOWN):
        for name, length in (("upper_arm", upper_arm), ("forearm", forearm), ("hand", hand)):
            if not length > 0:
                raise ValueError(f"HumanArm: {name} must be a length > 0 m, got {length!r}")
        reference = np.asarray(reference, dtype=float)
        if reference.shape != (3,) or not np.linalg.norm(reference) > _TINY:
            raise ValueError(f"HumanArm: reference must be a nonzero 3-vector, got {reference.tolist()!r}")
        self.upper_arm, self.forearm, self.hand = float(upper_arm), float(forearm), float(hand)
        self.reference = reference / np.linalg.norm(reference)

    def forward(self, q) -> ArmPose:
        """Shoulder, elbow, wrist, hand positions and hand rotation for joint angles ``q`` ((..., 7), rad)."""
        q = _joint_angles(q)
        upper = rotation_y(-q[..., 0]) @ rotation_x(-q[..., 1]) @ rotation_z(-q[..., 2])
        lower = upper @ rotation_y(-q[..., 3])
        hand = lower @ rotation_z(-q[..., 4]) @ rotation_y(-q[..., 5]) @ rotation_x(q[..., 6]) @ _HAND_AT_ZERO
        shoulder = np.zeros(q.shape[:-1] + (3,))
        elbow = shoulder - self.upper_arm * upper[..., :, 2]
        wrist = elbow - self.forearm * lower[..., :, 2]
        return ArmPose(shoulder, elbow, wrist, wrist + self.hand * hand[..., :, 0], hand)

    def swivel(self, q) -> np.ndarray:
        """Swivel angle (rad, shape (...)) of configurations ``q`` (..., 7)."""
        pose = self.forward(q)
        return swivel_angle(pose.shoulder, pose.elbow, pose.wrist, self.reference)

    def inverse(self, hand_position, hand_rotation, swivel) -> np.ndarray:
        """Joint angles ((..., 7), rad) that put the hand at ``hand_position`` ((..., 3), m) with ``hand_rotation``
        ((..., 3, 3)) and the elbow at swivel angle ``swivel`` ((...), rad). ValueError when the wrist is out of
        reach or the arm would be straight (where the swivel angle does not exist)."""
        hand_position = np.asarray(hand_position, dtype=float)
        hand_rotation = np.asarray(hand_rotation, dtype=float)
        if hand_position.shape[-1:] != (3,) or hand_rotation.shape[-2:] != (3, 3):
            raise ValueError(
                f"HumanArm.inverse: hand_position must be (..., 3) and hand_rotation (..., 3, 3), "
                f"got {hand_position.shape} and {hand_rotation.shape}"
            )
        shoulder = np.zeros(3)
        wrist = hand_position - self.hand * hand_rotation[..., :, 0]
        elbow = elbow_position(shoulder, wrist, swivel, self.upper_arm, self.forearm, self.reference)
        along_upper = (elbow - shoulder) / self.upper_arm
        along_lower = (wrist - elbow) / self.forearm
        flexion = np.arccos(np.clip(np.sum(along_upper * along_lower, axis=-1), -1.0, 1.0))
        # Elbow flexion bends the forearm towards the upper arm's x axis: lower = sin(f) x_upper + cos(f) upper.
        x_upper = (along_lower - np.cos(flexion)[..., None] * along_upper) / np.sin(flexion)[..., None]
        z_upper = -along_upper
        upper = np.stack([x_upper, _cross(z_upper, x_upper), z_upper], axis=-1)
        # upper = Ry(a) Rx(b) Rz(c) with (a, b, c) = -(q1, q2, q3)
        b = np.arcsin(np.clip(-upper[..., 1, 2], -1.0, 1.0))
        a, c = np.arctan2(upper[..., 0, 2], upper[..., 2, 2]), np.arctan2(upper[..., 1, 0], upper[..., 1, 1])
        lower = upper @ rotation_y(-flexion)
        # lower^T hand (hand at zero)^T = Rz(-q5) Ry(-q6) Rx(q7): the hand's Euler chain again.
        wrist = euler_from_rotation(np.swapaxes(lower, -1, -2) @ hand_rotation @ _HAND_AT_ZERO.T)
        return np.stack([-a, -b, -c, flexion, -wrist[..., 2], -wrist[..., 1], wrist[..., 0]], axis=-1)


def _joint_angles(q) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (7,):
        raise ValueError(f"HumanArm: q must hold 7 joint angles (rad) in the order {JOINT_NAMES}, got shape {q.shape}")
    if not np.all(np.isfinite(q)):
        raise ValueError(f"HumanArm: q must be finite, got {q.tolist()}")
    return q
