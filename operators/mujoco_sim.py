"""Headless MuJoCo simulation of a robot arm under joint position or joint torque control (no runtime, no bus)."""

from __future__ import annotations

import math
from typing import get_args

import mujoco
import numpy as np

from operators.robots import Control, load
from operators.robots.model import Robot

_XYZW = [1, 2, 3, 0]  # MuJoCo quaternions are (w, x, y, z)

CONTROLS = get_args(Control)


class ArmSimulator:
    """Simulate a robot arm in MuJoCo, headless, under joint position control or joint torque (effort) control.

    **Position control** (the default). A command (q_c, qd_c) received at time t_c drives each joint with

        tau = kp (q_c + qd_c (t - t_c) - q) + kv (qd_c - qd) + g(q)

    an integrated-velocity position servo (its set-point moves with the commanded velocity between commands, so a
    command stream does not leave the arm a step behind), a damper toward the commanded velocity, and gravity
    compensation through the actuators (the MJCF's body ``gravcomp`` and joint ``actuatorgravcomp``). Gains,
    torque limits and the timestep come from the robot's MJCF file. Commands outside the joint position or
    velocity limits are clipped and counted.

    **Effort control**. A command tau_c (N m, one per joint) is the whole joint torque, held until the next command
    (zero before the first), so the arm moves as a textbook torque-controlled arm,

        M(q) qdd + c(q, qd) + g(q) = tau_c

    with no servo, no damper and no gravity compensation: a controller holds the arm up with a gravity term of its
    own, such as :meth:`operators.robots.Robot.gravity`. The torque is written to ``mjData.qfrc_applied``; the
    model's actuators are switched off with the ``actuation`` disable flag (``mjDSBL_ACTUATION``), which also
    drops the gravity compensation that ``actuatorgravcomp`` routes through them, and the bodies' ``gravcomp`` is
    set to zero, so that no compensation is left as a passive force either. Torques beyond a joint's
    ``actuatorfrcrange`` are clipped to it and counted (a joint without one is not clipped).

    Commands holding NaN or infinity are refused (the previous command stays in force) and counted. The counts,
    :attr:`counts`, are those of the control in use: ``clipped_position``, ``clipped_velocity`` and
    ``refused_nan`` in position control; ``clipped_effort`` and ``refused_nan`` in effort control.

    Parameters
    ----------
    robot
        A robot name (see :func:`operators.robots.names`) or a loaded :class:`operators.robots.Robot`.
    initial_position
        Joint positions to start from, at rest; the robot's ``home`` keyframe by default.
    control
        ``"position"``: :meth:`command` sets the target of the servos. ``"effort"``: :meth:`command_effort` sets
        the joint torques.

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

    Under effort control only the commanded torque holds the arm: its gravity torque holds it still.

    >>> arm = ArmSimulator("kuka_lwr4", control="effort")
    >>> arm.command_effort(arm.robot.gravity(arm.robot.home))
    True
    >>> arm.step(500)
    >>> bool(np.abs(arm.state()[0] - arm.robot.home).max() < 1e-9)
    True
    >>> arm.command_effort(np.zeros(7))
    True
    >>> arm.step(100)
    >>> bool(np.abs(arm.state()[0] - arm.robot.home).max() > 0.01)  # nothing holds it: it falls
    True

    References
    ----------
    docs/methods.md, "Robots". MuJoCo documentation: ``intvelocity`` and ``velocity`` actuators; body ``gravcomp`` and
    joint ``actuatorgravcomp`` and ``actuatorfrcrange`` (XML reference); ``mjData.qfrc_applied`` and the disable
    flag ``mjDSBL_ACTUATION`` (API reference, ``mjtDisableBit``).
    """

    def __init__(self, robot: str | Robot, initial_position=None, control: Control = "position"):
        if control not in CONTROLS:
            raise ValueError(f"control must be 'position' or 'effort', got {control!r}")
        self.robot = robot if isinstance(robot, Robot) else load(robot)
        self.control = control
        self._effort_control = control == "effort"
        self.model = mujoco.MjModel.from_xml_path(str(self.robot.mjcf_path))
        self.data = mujoco.MjData(self.model)
        self.timestep = self.model.opt.timestep
        self._joint_count = self.robot.nq
        self._check_layout()
        self._ee = self.model.site("ee").id
        self._no_velocity = np.zeros(self._joint_count)
        self._slowest = -self.robot.velocity_limit
        # views into MuJoCo's buffers, made once, so that a command or a state does not look them up each time
        self._setpoint = self.data.act
        self._servo_velocity = self.data.ctrl[: self._joint_count]
        self._damper_velocity = self.data.ctrl[self._joint_count :]
        self._qpos, self._qvel, self._qfrc_applied = self.data.qpos, self.data.qvel, self.data.qfrc_applied
        self._ee_position = self.data.site_xpos[self._ee]
        self._ee_quaternion_wxyz = self.data.site_xquat[self._ee]
        if self._effort_control:
            self.model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_ACTUATION
            self.model.body_gravcomp[:] = 0.0
            limited = self.model.jnt_actfrclimited.astype(bool)
            self._lowest_effort = np.where(limited, self.model.jnt_actfrcrange[:, 0], -np.inf)
            self._highest_effort = np.where(limited, self.model.jnt_actfrcrange[:, 1], np.inf)
            self._joint_torque = self.data.qfrc_applied
            self.counts = {"clipped_effort": 0, "refused_nan": 0}
        else:
            self._joint_torque = self.data.qfrc_actuator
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
        """Put the arm at rest at ``position`` (within the joint limits); time restarts at 0.

        Position control holds it there; effort control applies no torque until the next command.
        """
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

    def _wrong_control(self, call: str) -> ValueError:
        other = "effort" if self.control == "position" else "position"
        return ValueError(
            f"{self.robot.name}: {call} needs control='{other}'; this simulator has control='{self.control}'"
        )

    def command(self, position, velocity=None) -> bool:
        """Position control: set the joint target, positions (rad) and velocities (rad/s, zero when None).

        Returns False when refused (NaN or infinity).
        """
        if self._effort_control:
            raise self._wrong_control("command(position, velocity)")
        position = self._vector(position, "position")
        velocity = self._no_velocity if velocity is None else self._vector(velocity, "velocity")
        # checks on a few numbers: plain Python on lists, which costs less than numpy's any() and all() at this size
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

    def command_effort(self, effort) -> bool:
        """Effort control: apply the joint torques ``effort`` (N m), clipped to ``actuatorfrcrange``, until the next
        command. Returns False when refused (NaN or infinity)."""
        if not self._effort_control:
            raise self._wrong_control("command_effort(effort)")
        effort = self._vector(effort, "effort")
        given = effort.tolist()
        if not all(map(math.isfinite, given)):
            self.counts["refused_nan"] += 1
            return False
        clipped = np.minimum(np.maximum(effort, self._lowest_effort), self._highest_effort)
        self.counts["clipped_effort"] += clipped.tolist() != given
        self._qfrc_applied[:] = clipped
        return True

    def step(self, count: int = 1) -> None:
        """Advance the simulation by ``count`` model timesteps."""
        mujoco.mj_step(self.model, self.data, count)

    @property
    def time(self) -> float:
        """Simulated time (s) since the last reset."""
        return self.data.time

    def state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Measured joint positions (rad), velocities (rad/s) and the torques that drive the joints (N m).

        The torques are the actuators' (gravity compensation included) in position control, and the applied
        command (after clipping) in effort control.
        """
        return self._qpos.copy(), self._qvel.copy(), self._joint_torque.copy()

    def ee_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """End-effector site position (m) and orientation quaternion (x, y, z, w) at the current joint positions."""
        mujoco.mj_kinematics(self.model, self.data)
        return self._ee_position.copy(), self._ee_quaternion_wxyz[_XYZW]
