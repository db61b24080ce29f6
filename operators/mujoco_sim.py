"""Headless MuJoCo simulation of a robot arm that follows joint commands (no runtime, no bus)."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from operators.robots import Robot, load

_XYZW = [1, 2, 3, 0]  # MuJoCo quaternions are (w, x, y, z)


class ArmSimulator:
    """Simulate a robot arm in MuJoCo, headless, following joint position and velocity commands.

    A command (q_c, qd_c) received at time t_c drives each joint with

        tau = kp (q_c + qd_c (t - t_c) - q) + kv (qd_c - qd) + g(q)

    an integrated-velocity position servo (its set-point moves with the commanded velocity between commands,
    so a 100 Hz command stream does not leave the arm a step behind), a damper toward the commanded velocity,
    and gravity compensation through the actuators. A position servo alone lags a moving target by about
    15 mm at the hand; with the velocity reference and gravity compensation the hand stays within 1 mm of a
    smooth trajectory. Gains, torque limits and the timestep come from the robot's MJCF file.

    Commands outside the joint position or velocity limits are clipped and counted; commands holding NaN or
    infinity are refused (the previous command stays in force) and counted, see :attr:`counts`.

    Parameters
    ----------
    robot
        A robot name (see :func:`operators.robots.names`) or a loaded :class:`operators.robots.Robot`.
    initial_position
        Joint positions to start from, at rest; the robot's ``home`` keyframe by default.

    Examples
    --------
    >>> sim = ArmSimulator("kuka_lwr4")
    >>> sim.command(sim.robot.home + 0.01, np.zeros(7))
    True
    >>> sim.step(200)
    >>> round(sim.time, 3), bool(np.allclose(sim.state()[0], sim.robot.home + 0.01, atol=1e-4))
    (0.2, True)
    >>> sim.command(np.full(7, np.nan)), sim.counts["refused_nan"]
    (False, 1)

    References
    ----------
    Issue 4 (robots); MuJoCo documentation: ``intvelocity`` and ``velocity`` actuators, body ``gravcomp``.
    """

    def __init__(self, robot: str | Robot, initial_position=None):
        self.robot = robot if isinstance(robot, Robot) else load(robot)
        self.model = mujoco.MjModel.from_xml_path(str(self.robot.mjcf_path))
        self.data = mujoco.MjData(self.model)
        self.timestep = self.model.opt.timestep
        self._joint_count = self.robot.nq
        self._check_layout()
        self._ee = self.model.site("ee").id
        self._no_velocity = np.zeros(self._joint_count)
        self._slowest = -self.robot.velocity_limit
        # views into MuJoCo's buffers, made once: attribute access on MjData costs more than the copy itself
        self._setpoint = self.data.act
        self._servo_velocity = self.data.ctrl[: self._joint_count]
        self._damper_velocity = self.data.ctrl[self._joint_count :]
        self._qpos, self._qvel, self._qfrc_actuator = self.data.qpos, self.data.qvel, self.data.qfrc_actuator
        self._ee_position = self.data.site_xpos[self._ee]
        self._ee_quaternion_wxyz = self.data.site_xquat[self._ee]
        self.counts = {"clipped_position": 0, "clipped_velocity": 0, "refused_nan": 0}
        self.reset(self.robot.home if initial_position is None else initial_position)

    def _check_layout(self):
        """Actuators must be ``<joint>_servo`` (intvelocity) for every joint, then ``<joint>_damper`` (velocity)."""
        model = self.model
        mujoco_joints = tuple(model.joint(index).name for index in range(model.njnt))
        if mujoco_joints != self.robot.joint_names:
            raise ValueError(
                f"{self.robot.mjcf_path}: MuJoCo joints {mujoco_joints} != Pinocchio joints {self.robot.joint_names}"
            )
        expected = [f"{joint}_servo" for joint in mujoco_joints] + [f"{joint}_damper" for joint in mujoco_joints]
        actual = [model.actuator(index).name for index in range(model.nu)]
        if actual != expected or model.na != len(mujoco_joints):
            raise ValueError(
                f"{self.robot.mjcf_path}: actuators must be, in order, {expected} (an <intvelocity> servo then a "
                f"<velocity> damper per joint); found {actual}"
            )

    def reset(self, position) -> None:
        """Put the arm at rest at ``position`` (within the joint limits), holding it there; time restarts at 0."""
        position = self._vector(position, "position")
        if not (np.all(position >= self.robot.lower) and np.all(position <= self.robot.upper)):
            raise ValueError(f"{self.robot.name}: initial position {position.tolist()} is outside the joint limits")
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = position
        self.data.act[:] = position
        mujoco.mj_kinematics(self.model, self.data)

    def _vector(self, values, what: str) -> np.ndarray:
        values = np.asarray(values, dtype=float)
        if values.shape != (self._joint_count,):
            raise ValueError(
                f"{self.robot.name}: {what} needs {self._joint_count} values {self.robot.joint_names}, "
                f"got shape {values.shape}"
            )
        return values

    def command(self, position, velocity=None) -> bool:
        """Set the joint target: positions (rad) and velocities (rad/s, zero when None). False if refused."""
        position = self._vector(position, "position")
        velocity = self._no_velocity if velocity is None else self._vector(velocity, "velocity")
        # checks on seven numbers run several times faster on Python lists than through numpy's any() and all()
        given_position, given_velocity = position.tolist(), velocity.tolist()
        if not all(map(math.isfinite, given_position + given_velocity)):
            self.counts["refused_nan"] += 1
            return False
        robot = self.robot
        clipped_position = np.minimum(np.maximum(position, robot.lower), robot.upper)
        clipped_velocity = np.minimum(np.maximum(velocity, self._slowest), robot.velocity_limit)
        self.counts["clipped_position"] += clipped_position.tolist() != given_position
        self.counts["clipped_velocity"] += clipped_velocity.tolist() != given_velocity
        self._setpoint[:] = clipped_position
        self._servo_velocity[:] = clipped_velocity
        self._damper_velocity[:] = clipped_velocity
        return True

    def step(self, count: int = 1) -> None:
        """Advance the simulation by ``count`` model timesteps."""
        mujoco.mj_step(self.model, self.data, count)

    @property
    def time(self) -> float:
        """Simulated time (s) since the last reset."""
        return self.data.time

    def state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Measured joint positions (rad), velocities (rad/s), actuator torques (N m, gravity compensation included)."""
        return self._qpos.copy(), self._qvel.copy(), self._qfrc_actuator.copy()

    def ee_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """End-effector site position (m) and orientation quaternion (x, y, z, w) at the current joint positions."""
        mujoco.mj_kinematics(self.model, self.data)
        return self._ee_position.copy(), self._ee_quaternion_wxyz[_XYZW]
