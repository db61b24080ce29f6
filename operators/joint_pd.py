"""PD joint control with gravity compensation: the plain controller, and the ``joint_pd`` operator around it."""

from __future__ import annotations

import math
from typing import Literal, Union

import numpy as np
from pydantic import ValidationInfo, field_validator

from flowcore import Field, Operator, Params, Sample
from operators import robots
from operators.joint_state import in_joint_order
from operators.robots import RobotName

DEFAULT_KP = 2000.0
"""Default proportional gain, N m/rad, every joint: stiff enough for a kuka_lwr4 to follow smooth targets closely."""

DEFAULT_KD = 25.0
"""Default derivative gain, N m s/rad, every joint.

The torque is applied explicitly over a timestep, so a joint's velocity feedback ``kd dt / M`` must stay well below
one (M: the joint's inertia, armature included); a kuka_lwr4's wrist joints at 1 kHz bound ``kd`` this way, with
room left for a step or two of delay between measuring and applying.
"""


class JointPDController:
    """Joint torques that drive a robot arm to a target: PD feedback plus gravity compensation.

    For measured joint positions q and velocities qd, and the target (q_d, qd_d) held since :meth:`set_target`,

        tau = Kp (q_d - q) + Kd (qd_d - qd) + g(q)

    with g(q) the torques that hold the arm still against gravity, from Pinocchio (:meth:`Robot.gravity`). Takegaki
    and Arimoto showed that for a constant target this law brings the arm to rest at the target for any positive
    gains: the gravity term cancels the only force that would hold it elsewhere, and the damping takes out the
    energy. A moving target is followed with an error that shrinks as the gains grow; the law has no inertial
    feed-forward, so the error grows with the target's acceleration.

    The torques are clipped to the joint torque limits of the robot's MJCF file (``actuatorfrcrange``, read by
    Pinocchio into :attr:`Robot.effort_limit`; a joint without one is not clipped); each clipped result is counted
    in :attr:`counts`. The controller holds no time: call :meth:`effort` once per measurement, at the plant's rate.

    Parameters
    ----------
    robot
        A robot name (see :func:`operators.robots.names`) or a loaded :class:`operators.robots.Robot`.
    kp
        Proportional gain, N m/rad: one number for every joint, or one per joint in the robot's joint order.
    kd
        Derivative gain, N m s/rad: one number or one per joint.
    gravity_compensation
        Add g(q); without it the arm sags below a target by about g(q) / kp.

    Examples
    --------
    At the target and at rest, the torque is the gravity torque:

    >>> controller = JointPDController("kuka_lwr4")
    >>> home = controller.robot.home
    >>> controller.set_target(home)
    >>> bool(np.allclose(controller.effort(home, np.zeros(7)), controller.robot.gravity(home)))
    True

    Closing the loop in MuJoCo, torques applied through ``qfrc_applied`` with the MJCF's own actuators (and the
    gravity compensation they carry) disabled, the arm holds still at home:

    >>> import mujoco
    >>> model = mujoco.MjModel.from_xml_path(str(controller.robot.mjcf_path))
    >>> model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_ACTUATION
    >>> data = mujoco.MjData(model)
    >>> data.qpos[:] = home
    >>> for _ in range(500):
    ...     data.qfrc_applied[:] = controller.effort(data.qpos, data.qvel)
    ...     mujoco.mj_step(model, data)
    >>> bool(np.abs(data.qpos - home).max() < 1e-9), controller.counts
    (True, {'clipped_effort': 0})

    References
    ----------
    M. Takegaki and S. Arimoto, "A new feedback method for dynamic control of manipulators", Journal of Dynamic
    Systems, Measurement, and Control 103(2), 119-125, 1981. Pinocchio documentation:
    ``computeGeneralizedGravity``. MuJoCo documentation: ``mjData.qfrc_applied``, ``mjDSBL_ACTUATION``, joint
    ``actuatorfrcrange`` and ``actuatorgravcomp``.
    """

    def __init__(self, robot: str | robots.Robot, kp=DEFAULT_KP, kd=DEFAULT_KD, gravity_compensation: bool = True):
        self.robot = robots.load(robot) if isinstance(robot, str) else robot
        self.joint_names = self.robot.joint_names
        self.nq = self.robot.nq
        self.kp = self._gain(kp, "kp", "N m/rad")
        self.kd = self._gain(kd, "kd", "N m s/rad")
        self.gravity_compensation = bool(gravity_compensation)
        self.effort_limit = self.robot.effort_limit.copy()
        self._lowest = -self.effort_limit
        self._no_gravity = np.zeros(self.nq)
        self.position_target: np.ndarray | None = None
        self.velocity_target = np.zeros(self.nq)
        self.counts = {"clipped_effort": 0}

    def _gain(self, gain, what: str, unit: str) -> np.ndarray:
        try:
            values = np.asarray(gain, dtype=float)
        except (TypeError, ValueError):
            values = np.empty(0)
        if values.ndim == 0:
            values = np.full(self.nq, float(values))
        if values.shape != (self.nq,) or not np.all(np.isfinite(values)) or np.any(values < 0):
            raise ValueError(
                f"{what} must be one number >= 0 ({unit}) or {self.nq} of them, one per joint of {self.robot.name} "
                f"{self.joint_names}; got {gain!r}"
            )
        return values

    def _vector(self, values, what: str) -> np.ndarray:
        values = np.asarray(values, dtype=float)
        if values.shape != (self.nq,):
            raise ValueError(
                f"{self.robot.name}: {what} needs {self.nq} values {self.joint_names}, got shape {values.shape}"
            )
        return values

    def set_target(self, position, velocity=None) -> None:
        """Hold the target joint positions (rad) and velocities (rad/s, zero when None) until the next call."""
        position = self._vector(position, "target position").copy()
        velocity = np.zeros(self.nq) if velocity is None else self._vector(velocity, "target velocity").copy()
        if not (np.all(np.isfinite(position)) and np.all(np.isfinite(velocity))):
            raise ValueError(
                f"{self.robot.name}: the target holds NaN or infinity: {position.tolist()}, {velocity.tolist()}"
            )
        self.position_target, self.velocity_target = position, velocity

    def effort(self, position, velocity) -> np.ndarray:
        """Joint torques (N m) for the measured joint positions (rad) and velocities (rad/s), clipped to the limits."""
        if self.position_target is None:
            raise RuntimeError("no target yet: call set_target(position, velocity=None) before effort()")
        position = self._vector(position, "measured position")
        velocity = self._vector(velocity, "measured velocity")
        gravity = self.robot.gravity(position) if self.gravity_compensation else self._no_gravity
        tau = self.kp * (self.position_target - position) + self.kd * (self.velocity_target - velocity) + gravity
        if not np.all(np.isfinite(tau)):
            raise ValueError(
                f"{self.robot.name}: the measured state holds NaN or infinity: {position.tolist()}, {velocity.tolist()}"
            )
        clipped = np.minimum(np.maximum(tau, self._lowest), self.effort_limit)
        if np.any(clipped != tau):
            self.counts["clipped_effort"] += 1
        return clipped


Gain = Union[float, list[float]]


class JointPDParams(Params):
    robot: RobotName = Field(
        "kuka_lwr4", description="robot whose joints are controlled, one of operators/robots/*.xml"
    )
    kp: Gain = Field(
        DEFAULT_KP,
        description="proportional gain, N m/rad: one number for every joint, or one per "
        "joint in the robot's joint order",
    )
    kd: Gain = Field(
        DEFAULT_KD,
        description="derivative gain, N m s/rad: one number for every joint, or one per "
        "joint in the robot's joint order",
    )
    gravity_compensation: bool = Field(
        True, description="add the gravity torques g(q) (from Pinocchio) to the PD torques"
    )
    hold: Literal["velocity", "position"] = Field(
        "velocity",
        description="what the held target does until the next: velocity (first-order hold: its position "
        "moves on with its velocity from its event time, as a trajectory streamed slower than the loop means) or "
        "position (zero-order hold: it stays put)",
    )

    @field_validator("kp", "kd", mode="before")
    @classmethod
    def _one_or_one_per_joint(cls, gain, info: ValidationInfo):
        unit = "N m/rad" if info.field_name == "kp" else "N m s/rad"
        names = robots.joints(info.data["robot"]).names if "robot" in info.data else None
        right = f"one number >= 0 ({unit}) for every joint, or a list of one per joint" + (
            f" ({len(names)} for {info.data['robot']}: {', '.join(names)})" if names else ""
        )
        if isinstance(gain, (int, float)) and not isinstance(gain, bool):
            numbers = [gain]
        elif isinstance(gain, (list, tuple)) and all(
            isinstance(g, (int, float)) and not isinstance(g, bool) for g in gain
        ):
            numbers = list(gain)
            if names is not None and len(numbers) != len(names):
                raise ValueError(f"{info.field_name} has {len(numbers)} values; it takes {right}")
        else:
            raise ValueError(f"{info.field_name} is {gain!r}; it takes {right}")
        if not all(math.isfinite(g) and g >= 0 for g in numbers):
            raise ValueError(f"{info.field_name} is {gain!r}; it takes {right}")
        return [float(g) for g in gain] if isinstance(gain, (list, tuple)) else float(gain)


class JointPDOperator(Operator):
    """Torque commands for a robot arm from its measured joint state: PD feedback plus gravity compensation.

    One ``command`` per sample on ``state`` (the plant's rate), with the effort of :class:`JointPDController` for
    that measurement and the latest ``target`` held; a target only changes what is held, it emits nothing. With
    ``hold: velocity`` (the default) the held target moves on with its own velocity from its event time to the
    state's, so 30 Hz targets drive a 1 kHz loop smoothly; ``hold: position`` keeps it where it was. The command is stamped with the event time of the state it answers. A state that comes before any
    target is held and answered when the first target arrives, at that target's event time; a later state replaces
    a held one that has not been answered yet. ``target`` is declared first, so a target at the same event time as
    a state is taken before it.

    ``target`` is a JointState with ``position`` and optionally ``velocity`` (zero when absent); ``state`` one with
    ``position`` and ``velocity``. With ``name`` the values may come in any order; empty lists mean "not given", as
    in ROS. ``command`` carries the robot's joint ``name``, the held target's ``position`` and ``velocity`` and the
    torques as ``effort`` (N m), so a position-controlled plant can follow it as well.

    Counted in the run summary: ``refused_malformed`` (a target or state with missing or unknown joints, wrong
    lengths, or a state without velocity: not used), ``refused_nan`` (a target or state holding NaN or infinity: not
    used), ``clipped_effort`` (a command whose torques were clipped to the joint torque limits),
    ``waited_for_target`` (a state answered only when the first target came) and ``dropped_before_target`` (a
    state before any target that a later state replaced, or that no target ever came for: never answered).

    Parameters
    ----------
    robot, kp, kd, gravity_compensation
        See :class:`JointPDParams`.

    Examples
    --------
    >>> from flowcore.testing import OperatorHarness
    >>> op = OperatorHarness(JointPDOperator, robot="zeno_arm", kp=2.0, kd=0.5, gravity_compensation=False)
    >>> state = {"position": [0.0, 0.0, 0.0, 0.0], "velocity": [0.0, 0.0, 0.0, 0.0]}
    >>> op.feed("state", state, time_ns=0)  # no target yet: held
    >>> op.feed("target", {"position": [0.5, 0.0, 0.0, 0.0]}, time_ns=3)
    >>> op.feed("state", state, time_ns=10)
    >>> [(time_ns, data["effort"].tolist()) for time_ns, data in zip(op.times("command"), op.data("command"))]
    [(3, [1.0, 0.0, 0.0, 0.0]), (10, [1.0, 0.0, 0.0, 0.0])]
    >>> dict(op.counters)
    {'waited_for_target': 1}

    (The held state is answered when the target comes, at the target's event time.)

    References
    ----------
    Takegaki and Arimoto (1981), see :class:`JointPDController`; operators/mujoco_op.py for the JointState
    conventions.
    """

    inputs = {"target": "JointState", "state": "JointState"}
    outputs = {"command": "JointState"}
    Params = JointPDParams
    counts = {
        "refused_malformed": "input samples refused: a target or state without position, with missing or unknown "
        "joints or a wrong number of values, or a state without velocity",
        "refused_nan": "input samples refused: a position or velocity was NaN or infinite",
        "clipped_effort": "commands whose joint torques were clipped to the robot's torque limits",
        "waited_for_target": "states that came before any target, answered when the first target came",
        "dropped_before_target": "states that came before any target and were never answered: a later state "
        "replaced them, or no target came",
    }

    def setup(self) -> None:
        p = self.params
        self.controller = JointPDController(p.robot, p.kp, p.kd, p.gravity_compensation)
        self.joint_names = list(self.controller.joint_names)
        self._joint_index = {name: index for index, name in enumerate(self.joint_names)}
        self._joint_count = len(self.joint_names)
        self._sorted_names = sorted(self.joint_names)
        self._hold_velocity = p.hold == "velocity"
        self._unanswered: tuple[np.ndarray, np.ndarray] | None = None
        self._clipped = 0
        self._held: tuple[np.ndarray, np.ndarray, int] | None = None  # the target's position, velocity, event time

    def on_sample(self, port: str, sample: Sample) -> None:
        if port == "target":
            values = self._joint_values(sample.data, velocity_required=False)
            if values is None:
                return
            self.controller.set_target(*values)
            self._held = self.controller.position_target, self.controller.velocity_target, sample.time_ns
            if self._unanswered is not None:
                state, self._unanswered = self._unanswered, None
                self.count("waited_for_target")
                self._command(*state, sample.time_ns)
        else:
            values = self._joint_values(sample.data, velocity_required=True)
            if values is None:
                return
            if self.controller.position_target is None:
                if self._unanswered is not None:
                    self.count("dropped_before_target")
                self._unanswered = values
                return
            self._command(*values, sample.time_ns)

    def on_end(self) -> None:
        if self._unanswered is not None:
            self.count("dropped_before_target")
            self._unanswered = None

    def _command(self, position: np.ndarray, velocity: np.ndarray, time_ns: int) -> None:
        controller = self.controller
        if self._hold_velocity:
            target, target_velocity, since_ns = self._held
            controller.position_target = target + target_velocity * ((time_ns - since_ns) * 1e-9)
        effort = controller.effort(position, velocity)
        if controller.counts["clipped_effort"] != self._clipped:
            self._clipped = controller.counts["clipped_effort"]
            self.count("clipped_effort")
        self.emit(
            "command",
            {
                "name": self.joint_names,
                "position": controller.position_target,
                "velocity": controller.velocity_target,
                "effort": effort,
            },
        )

    def _joint_values(self, data: dict, velocity_required: bool) -> tuple[np.ndarray, np.ndarray | None] | None:
        """(position, velocity) in the robot's joint order, or None (counted) when they do not fit the robot."""
        position, velocity, names = _given(data.get("position")), _given(data.get("velocity")), _given(data.get("name"))
        if names is not None and not isinstance(names, list):
            names = list(names)  # (a decoded payload's names are a list already)
        count = self._joint_count
        reordered = names is not None and names != self.joint_names
        if (
            position is None
            or len(position) != count
            or (velocity is None and velocity_required)
            or (velocity is not None and len(velocity) != count)
            or (reordered and sorted(names) != self._sorted_names)
        ):
            self.count("refused_malformed")
            return None
        # checks on a few numbers: plain Python, which costs less than numpy's all() at this size
        if not all(map(math.isfinite, position)) or (velocity is not None and not all(map(math.isfinite, velocity))):
            self.count("refused_nan")
            return None
        position = np.asarray(position, dtype=float)
        velocity = None if velocity is None else np.asarray(velocity, dtype=float)
        if reordered:
            order = [self._joint_index[name] for name in names]
            position = in_joint_order(position, order)
            velocity = None if velocity is None else in_joint_order(velocity, order)
        return position, velocity


def _given(values):
    """``values``, or None when absent or empty (a JointState's empty list means "not given", as in ROS)."""
    return None if values is None or len(values) == 0 else values
