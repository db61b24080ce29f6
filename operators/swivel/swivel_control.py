"""Human-like elbow control of a 7-DoF arm: the end-effector pose as the task, the elbow swivel angle in its null
space. The plain controller (:class:`SwivelController`), knowing nothing of flowcore; the ``swivel_control``
operator around it is :mod:`operators.swivel.swivel_control_op`."""

from __future__ import annotations

import math
from typing import Literal, NamedTuple, get_args

import numpy as np

from operators import robots
from operators.swivel.human_arm import (
    EULER_NAMES,
    rotation_from_euler,
    swivel_angle,
    swivel_angle_gradient,
    swivel_direction,
)

# Pinocchio is imported by the methods that compute with it, not with this module: checking a pipeline's
# parameters needs none of it.

Mode = Literal["task_priority", "paper"]
MODES = get_args(Mode)

DEFAULT_SCALE = 1.0
"""Human hand position -> robot end-effector position: no scaling (see :class:`SwivelController`)."""
DEFAULT_OFFSET = (0.25, 0.0, 0.10)
"""Added to the scaled hand position (m, world axes, from the robot's shoulder site): 25 cm forward, 10 cm up."""
DEFAULT_FADE_START = math.radians(160.0)
"""Elbow angle (rad, pi = straight arm) from which the swivel task fades out."""
DEFAULT_FADE_END = math.radians(175.0)
"""Elbow angle (rad) at and beyond which the swivel task is off."""

FLANGE_IN_HAND = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
"""The flange axes in the hand frame (columns): flange x along the thumb (hand y), flange y out of the back of the
hand (hand z), flange z, the tool direction, along the fingers (hand x)."""


class SwivelStep(NamedTuple):
    """What one control step gives: the joint command, and what the controller measured on the robot."""

    position: np.ndarray
    """Next joint position command, ``q + velocity dt`` (rad)."""
    velocity: np.ndarray
    """Joint velocities (rad/s), within the joint velocity limits."""
    swivel: float
    """The robot's own swivel angle at the measured q (rad; NaN where undefined: a straight arm)."""
    ee_error: float
    """End-effector position error ``|p_d - p|`` at the measured q (m)."""
    fade: float
    """Weight of the swivel task, 1 (on) to 0 (off, a nearly straight arm)."""


class SwivelController:
    """Joint velocities that put a 7-DoF arm's end effector at a target pose with its elbow at a desired swivel
    angle: velocity-level redundancy resolution, one call of :meth:`step` per measured state.

    The end-effector pose is the primary task, the elbow swivel angle psi the secondary, resolved in the primary's
    null space; psi is measured on the robot as on the human (:func:`operators.swivel.human_arm.swivel_angle` of the
    robot's ``shoulder``, ``elbow`` and ``wrist`` sites, gravity as the reference), so a swivel angle predicted from
    a human's hand pose is the robot's set-point as it is.

    **Primary task** (both modes): damped least squares on the 6-D end-effector error,

        v = v_d + [k_p (p_d - p); k_o log(R_d R^T)],   J^# = J^T (J J^T + lambda^2 I)^-1,   qdot_1 = J^# v

    with J the ee site Jacobian (world-aligned, linear rows first) and v_d an optional feed-forward twist.

    **Secondary task**, ``mode="task_priority"`` (the default): the swivel Jacobian
    ``J_psi = dpsi/dE J_E + dpsi/dW J_W + dpsi/dS J_S`` (E, W, S the elbow, wrist and shoulder site position
    Jacobians; :func:`operators.swivel.human_arm.swivel_angle_gradient`; the shoulder term is zero on an arm whose shoulder
    site sits on its first axis) and the task-priority solution

        N = I - J^# J,   Jt = J_psi N,   qdot = qdot_1 + f Jt^T (psidot_d + k_psi wrap(psi_d - psi) - J_psi qdot_1)
                                                     / (Jt Jt^T + mu^2)

    which moves the elbow along its circle at the desired rate while the end effector stays where the primary task
    puts it; the feedback ``k_psi (psi_d - psi)`` removes what the feed-forward ``psidot_d`` leaves.

    ``mode="paper"``: eqs. 18-20 of the paper, ``qdot = J^# v + f N J_E^+ psidot_d u_psi`` with ``J_E`` the
    elbow position Jacobian and ``u_psi`` eq. 19's elbow direction, its sign made to agree with psi's
    (:func:`operators.swivel.human_arm.swivel_direction`: the paper fixes no sign for psi, and its ``SE x EW`` points
    where this psi shrinks, which drives the swivel backwards). It is fed the desired swivel rate alone, as eq. 20
    is: feed-forward only, no feedback on the swivel error (``swivel_gain`` is not used). The primary task is the
    same as above, so the two modes differ only in the null-space term. Kept to compare with (see References).

    **Fade** f (both modes). Near a straight arm the elbow circle shrinks to a point: psi is undefined there and its
    gradient grows as one over the circle's radius. With the elbow angle beta (the angle at the elbow between the
    upper arm and the forearm, pi = straight) the swivel task has weight f = 1 up to ``fade_start``, 0 from
    ``fade_end``, and the smooth step ``3 s^2 - 2 s^3`` of ``s = (fade_end - beta) / (fade_end - fade_start)``
    between, so the null-space motion dies out before it can blow up; the end-effector task goes on.

    **Limits.** The joint velocities are scaled down together, all by the same factor, so that none exceeds its
    velocity limit (which keeps the direction of the motion, and so the task it resolves; counted
    ``scaled_velocity``); then each joint whose next position ``q + qdot dt`` would leave the position limits is
    stopped at the limit (counted ``clipped_position``: at a limit the tasks give way).

    **Hand mapping** (:meth:`target_from_hand`). A human 6-D hand pose ``[x, y, z, theta_x, theta_y, theta_z]`` (m,
    rad; origin at the human's right shoulder, x forward, y left, z up, ``R = Rz Ry Rx``: the paper's pose, as
    :mod:`operators.swivel.human_arm` defines it) becomes the end-effector target

        p_d = S + offset + scale [x, y, z],   R_d = R_hand FLANGE_IN_HAND

    with S the robot's shoulder site at its home configuration (the robot's world axes are the human's: x forward,
    z up) and :data:`FLANGE_IN_HAND` putting the flange's tool axis along the fingers. The defaults, ``scale`` 1 and
    ``offset`` (0.25, 0, 0.10) m, keep a human's reach (hand 0.26-0.56 m from the shoulder) inside a KUKA LWR4+'s:
    its wrist stays between the distance its elbow limit allows and the straight arm, with its elbow bent short of
    the fade, and its end effector above its base. Positions, not every swivel: with the hand well below the
    shoulder, a human's low elbow asks an upright LWR4+ for an upper arm beyond its A2 limit (120 degrees from
    upright), and there the position limits give way (above).

    Parameters
    ----------
    robot
        A robot name (see :func:`operators.robots.names`) or a loaded :class:`operators.robots.Robot`: 7 joints and
        the sites ``shoulder``, ``elbow``, ``wrist``, ``ee``.
    mode
        ``"task_priority"`` or ``"paper"`` (above).
    position_gain, orientation_gain
        k_p and k_o (1/s): the end-effector error's decay rate.
    swivel_gain
        k_psi (1/s): the swivel error's decay rate (``task_priority`` only).
    damping
        lambda of the end-effector damped least squares (in J's units, m/rad and rad/rad): larger is more robust
        near singularities and less accurate.
    swivel_damping
        mu of the swivel task's damped inverse (rad/rad).
    fade_start, fade_end
        Elbow angles (rad, 0 < fade_start < fade_end <= pi) of the fade (above).
    dt
        Control period (s): the next position command is ``q + qdot dt``, and the position limits hold for it.
    scale, offset
        The hand mapping (above): a factor > 0, and 3 numbers (m).

    Examples
    --------
    >>> controller = SwivelController("kuka_lwr4")
    >>> q = np.array([-0.5, -1.8, -0.5, -1.25, 0.0, 0.0, 0.0])  # reaching forward, the elbow low and out
    >>> position, rotation = controller.target_from_hand([0.35, -0.15, 0.05, 0.0, 0.3, 0.0])
    >>> step = controller.step(q, position, rotation, swivel=-0.5)
    >>> step.velocity.shape, bool(np.all(np.abs(step.velocity) <= controller.robot.velocity_limit))
    ((7,), True)
    >>> for _ in range(2000):  # integrate the commands: the controller as inverse kinematics
    ...     step = controller.step(step.position, position, rotation, swivel=-0.5)
    >>> bool(step.ee_error < 1e-9), round(step.swivel, 6)
    (True, -0.5)

    References
    ----------
    H. Su, W. Qi, Y. Hu, H. R. Karimi, G. Ferrigno, E. De Momi, "An Incremental Learning Framework for Human-like
    Redundancy Optimization of Anthropomorphic Manipulators", IEEE: Sec. II-E, eqs. 17-20 (velocity-level control
    of a KUKA LWR4+ with the swivel angle in the null space of the end-effector task), Fig. 1-2 (swivel angle).

    Why ``mode="paper"`` falls short. Its term turns the swivel at a rate proportional to ``psidot_d``, not equal
    to it: ``J_E^+ u_psi psidot_d`` is the least-norm joint motion that moves the elbow along its circle at
    ``psidot_d`` taken as a speed (m/s, not rad/s), and it moves the wrist and the hand as well; N takes most of it
    out again, and what is left turns psi at a gain that depends on the pose, near 1 but not 1. With no feedback
    (eq. 20) nothing corrects that gain, nor the swivel motion that the end-effector task makes by itself
    (``J_psi J^# v``: the least-norm joint motion does not hold psi), so the swivel drifts as the end effector
    moves. The task-priority form above, with the exact swivel Jacobian and feedback on psi, has neither fault.
    """

    def __init__(
        self,
        robot: str | robots.Robot = "kuka_lwr4",
        mode: Mode = "task_priority",
        position_gain: float = 100.0,
        orientation_gain: float = 50.0,
        swivel_gain: float = 50.0,
        damping: float = 0.01,
        swivel_damping: float = 0.01,
        fade_start: float = DEFAULT_FADE_START,
        fade_end: float = DEFAULT_FADE_END,
        dt: float = 0.001,
        scale: float = DEFAULT_SCALE,
        offset=DEFAULT_OFFSET,
        swivel_offset: float = 0.0,
        tool_roll: float = 0.0,
    ):
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        for name, value, unit in (
            ("position_gain", position_gain, "1/s"),
            ("orientation_gain", orientation_gain, "1/s"),
            ("swivel_gain", swivel_gain, "1/s"),
            ("damping", damping, "J's units"),
            ("swivel_damping", swivel_damping, "rad/rad"),
        ):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a number >= 0 ({unit}), got {value!r}")
        for name, value, unit in (("dt", dt, "s"), ("scale", scale, "a factor")):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a number > 0 ({unit}), got {value!r}")
        if not 0 < fade_start < fade_end <= math.pi:
            raise ValueError(
                f"fade_start and fade_end must be elbow angles with 0 < fade_start < fade_end <= pi "
                f"(rad), got {fade_start!r} and {fade_end!r}"
            )
        offset = np.asarray(offset, dtype=float)
        if offset.shape != (3,) or not np.all(np.isfinite(offset)):
            raise ValueError(f"offset must be 3 finite numbers (m), got {offset.tolist()!r}")
        self.robot = robots.load(robot) if isinstance(robot, str) else robot
        if self.robot.nq != 7:
            raise ValueError(f"{self.robot.name} has {self.robot.nq} joints; swivel control needs a 7-DoF arm")
        self.mode = mode
        self.gains = np.array([position_gain] * 3 + [orientation_gain] * 3)
        self.swivel_gain = float(swivel_gain)
        self.damping_squared, self.swivel_damping_squared = damping**2, swivel_damping**2
        self.fade_start, self.fade_end = float(fade_start), float(fade_end)
        self.dt, self.scale, self.offset = float(dt), float(scale), offset
        for name, value in (("swivel_offset", swivel_offset), ("tool_roll", tool_roll)):
            if not math.isfinite(value):
                raise ValueError(f"{name} must be a finite angle (rad), got {value!r}")
        self.swivel_offset = float(swivel_offset)
        roll = np.array(
            [
                [math.cos(tool_roll), -math.sin(tool_roll), 0.0],
                [math.sin(tool_roll), math.cos(tool_roll), 0.0],
                [0.0, 0.0, 1.0],
            ]
        )
        self.flange_in_hand = FLANGE_IN_HAND @ roll  # turned about the tool axis by tool_roll
        self.shoulder = self.robot.site_pose(self.robot.home, "shoulder").translation.copy()
        self._frames = [self.robot.site_ids[site] for site in ("shoulder", "elbow", "wrist", "ee")]
        self._identity = np.eye(self.robot.nq)
        self.counts = {"scaled_velocity": 0, "clipped_position": 0}

    def target_from_hand(self, hand) -> tuple[np.ndarray, np.ndarray]:
        """End-effector target ``(position (m), rotation)`` in the robot's world for a human 6-D hand pose
        ``[x, y, z, theta_x, theta_y, theta_z]`` (m, rad): the hand mapping of the class docstring."""
        hand = np.asarray(hand, dtype=float)
        if hand.shape != (6,) or not np.all(np.isfinite(hand)):
            raise ValueError(f"hand must be 6 finite numbers {EULER_NAMES} (m, rad), got {hand.tolist()!r}")
        return self.shoulder + self.offset + self.scale * hand[:3], rotation_from_euler(*hand[3:]) @ self.flange_in_hand

    def robot_swivel(self, human: float) -> float:
        """The robot's swivel angle (rad) for a human's: ``human + swivel_offset``, wrapped into (-pi, pi]."""
        return -math.remainder(-(human + self.swivel_offset), 2 * math.pi)

    def human_swivel(self, robot: float) -> float:
        """The human's swivel angle (rad) a robot's stands for: the inverse of :meth:`robot_swivel`."""
        return -math.remainder(-(robot - self.swivel_offset), 2 * math.pi)

    def _kinematics(self, q):
        """Site positions (shoulder, elbow, wrist, ee), the ee rotation, the ee Jacobian (6 x 7) and the shoulder,
        elbow and wrist position Jacobians (3 x 7 each), from one forward-kinematics pass."""
        import pinocchio as pin

        model, data = self.robot.model, self.robot.data
        pin.computeJointJacobians(model, data, q)
        placements = [pin.updateFramePlacement(model, data, frame) for frame in self._frames]
        jacobians = [pin.getFrameJacobian(model, data, frame, pin.LOCAL_WORLD_ALIGNED) for frame in self._frames]
        positions = [placement.translation for placement in placements]
        return positions, placements[3].rotation, jacobians[3], [jacobian[:3] for jacobian in jacobians[:3]]

    def swivel_jacobian(self, q) -> tuple[float, np.ndarray]:
        """The robot's swivel angle psi (rad) at joint positions ``q`` and its Jacobian ``dpsi/dq`` (7,), through
        the shoulder, elbow and wrist sites. ValueError where psi is undefined (a straight arm)."""
        (shoulder, elbow, wrist, _), _, _, site_jacobians = self._kinematics(self._joints(q, "q"))
        return float(swivel_angle(shoulder, elbow, wrist)), _swivel_jacobian(shoulder, elbow, wrist, site_jacobians)

    def step(self, q, position, rotation, swivel: float, twist=None, swivel_rate: float = 0.0) -> SwivelStep:
        """One control step at measured joint positions ``q`` (rad) towards the ee target ``position`` (m) and
        ``rotation`` (3 x 3) and the desired swivel angle ``swivel`` (rad); ``twist`` is the target's velocity
        (6: m/s, then rad/s, world axes; zero when None) and ``swivel_rate`` the desired swivel rate (rad/s), both
        feed-forward."""
        import pinocchio as pin

        q = self._joints(q, "q")
        (shoulder, elbow, wrist, ee), ee_rotation, jacobian, site_jacobians = self._kinematics(q)
        position_error = position - ee
        task = np.concatenate([position_error, pin.log3(rotation @ ee_rotation.T)]) * self.gains
        if twist is not None:
            task += twist
        gram = jacobian @ jacobian.T
        gram.flat[::7] += self.damping_squared
        inverse = np.linalg.solve(gram, jacobian).T
        velocity = inverse @ task
        upper_arm, forearm = elbow - shoulder, wrist - elbow
        cos_elbow = -upper_arm @ forearm / math.sqrt((upper_arm @ upper_arm) * (forearm @ forearm))
        fade = self._fade(math.acos(min(1.0, max(-1.0, cos_elbow))))
        try:
            measured_swivel = float(swivel_angle(shoulder, elbow, wrist))
        except ValueError:
            measured_swivel = math.nan
        if fade > 0.0:
            null_space = self._identity - inverse @ jacobian
            if self.mode == "task_priority":
                swivel_row = _swivel_jacobian(shoulder, elbow, wrist, site_jacobians)
                projected = swivel_row @ null_space
                error = math.remainder(swivel - measured_swivel, 2 * math.pi)
                wanted = swivel_rate + self.swivel_gain * error - swivel_row @ velocity
                velocity = (
                    velocity + (fade * wanted / (projected @ projected + self.swivel_damping_squared)) * projected
                )
            else:
                elbow_velocity = swivel_rate * swivel_direction(shoulder, elbow, wrist)
                velocity = velocity + fade * (null_space @ (np.linalg.pinv(site_jacobians[1]) @ elbow_velocity))
        velocity, command = self._within_limits(q, velocity)
        return SwivelStep(command, velocity, measured_swivel, math.sqrt(position_error @ position_error), fade)

    def _fade(self, elbow_angle: float) -> float:
        if elbow_angle <= self.fade_start:
            return 1.0
        if elbow_angle >= self.fade_end:
            return 0.0
        s = (self.fade_end - elbow_angle) / (self.fade_end - self.fade_start)
        return s * s * (3.0 - 2.0 * s)

    def _within_limits(self, q: np.ndarray, velocity: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The velocities scaled into the velocity limits, and the next position clipped into the position limits
        (with the velocity that reaches it)."""
        robot = self.robot
        excess = float(np.max(np.abs(velocity) / robot.velocity_limit))
        if excess > 1.0:
            velocity = velocity / excess
            self.counts["scaled_velocity"] += 1
        command = q + velocity * self.dt
        clipped = np.minimum(np.maximum(command, robot.lower), robot.upper)
        if not np.array_equal(clipped, command):
            self.counts["clipped_position"] += 1
            return (clipped - q) / self.dt, clipped
        return velocity, command

    def _joints(self, q, what: str) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (self.robot.nq,) or not np.all(np.isfinite(q)):
            raise ValueError(
                f"{self.robot.name}: {what} must be {self.robot.nq} finite joint positions "
                f"{self.robot.joint_names} (rad), got {q.tolist()!r}"
            )
        return q


def _swivel_jacobian(shoulder, elbow, wrist, site_jacobians) -> np.ndarray:
    """``dpsi/dq = dpsi/dE J_E + dpsi/dW J_W + dpsi/dS J_S`` with ``dpsi/dS = -(dpsi/dE + dpsi/dW)``."""
    d_elbow, d_wrist = swivel_angle_gradient(shoulder, elbow, wrist)
    shoulder_jacobian, elbow_jacobian, wrist_jacobian = site_jacobians
    return d_elbow @ elbow_jacobian + d_wrist @ wrist_jacobian - (d_elbow + d_wrist) @ shoulder_jacobian
