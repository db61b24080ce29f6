"""The ``swivel_control`` operator: joint position commands that put a robot arm's end effector where a human's
hand is and its elbow at a desired swivel angle (the method: :class:`operators.swivel.swivel_control.SwivelController`)."""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import Field as PydanticField
from pydantic import model_validator

from flowcore import Field, Operator, Params, Sample
from operators.joint_state import in_joint_order
from operators.robots import RobotName
from operators.swivel.human_arm import EULER_NAMES
from operators.swivel.swivel_control import (
    DEFAULT_FADE_END,
    DEFAULT_FADE_START,
    DEFAULT_OFFSET,
    DEFAULT_SCALE,
    Mode,
    SwivelController,
)


class SwivelControlParams(Params):
    robot: RobotName = Field("kuka_lwr4", description="robot arm controlled, a 7-DoF arm of operators/robots/*.xml")
    mode: Mode = Field(
        "task_priority",
        description="task_priority: the swivel task in the end-effector task's null "
        "space through the exact swivel Jacobian, with feedback; paper: eqs. 18-20 of Su et al. "
        "(J_E^+ u_psi, u_psi's sign matched to psi's; feed-forward only), to compare with",
    )
    position_gain: float = Field(100.0, ge=0, description="end-effector position gain, 1/s")
    orientation_gain: float = Field(50.0, ge=0, description="end-effector orientation gain, 1/s")
    swivel_gain: float = Field(50.0, ge=0, description="swivel-angle feedback gain, 1/s (task_priority)")
    damping: float = Field(
        0.01,
        ge=0,
        description="damping lambda of the end-effector damped least squares, in the Jacobian's units (m/rad, rad/rad)",
    )
    swivel_damping: float = Field(0.01, ge=0, description="damping mu of the swivel task's inverse, rad/rad")
    fade_start: float = Field(
        DEFAULT_FADE_START,
        gt=0,
        le=math.pi,
        description="elbow angle (rad, pi = straight arm) from which the swivel task fades out",
    )
    fade_end: float = Field(
        DEFAULT_FADE_END, gt=0, le=math.pi, description="elbow angle (rad) from which the swivel task is off"
    )
    dt_s: float = Field(
        0.001,
        gt=0,
        description="control period, s: the plant's state period (the command's position is q + velocity dt_s)",
    )
    scale: float = Field(DEFAULT_SCALE, gt=0, description="human hand position -> robot end-effector position factor")
    offset: list[float] = PydanticField(
        list(DEFAULT_OFFSET),
        min_length=3,
        max_length=3,
        description="added to the scaled hand position, m, world axes, from the robot's shoulder site",
    )
    swivel_offset: float = Field(
        0.0,
        description="rad added to the desired (human) swivel angle to give the "
        "robot's: pi puts an upright arm's elbow up where the human's hangs down",
    )
    tool_roll: float = Field(
        0.0,
        description="rad the flange is turned about its tool axis against the hand, to "
        "keep the forearm roll joint inside its range",
    )
    hold: Literal["velocity", "position"] = Field(
        "velocity",
        description="what the held hand target and swivel angle do until the next: velocity (they move "
        "on at the rate of their last two samples, fed forward, as a stream slower than the loop means) or position "
        "(they stay put)",
    )
    hold_gap_s: float = Field(
        0.2,
        gt=0,
        description="velocity hold: two samples further apart than this (a pause, "
        "a new trajectory) give no rate, and the target stays put",
    )

    @model_validator(mode="after")
    def _fade_in_order(self) -> "SwivelControlParams":
        if not self.fade_start < self.fade_end:
            raise ValueError(f"fade_start ({self.fade_start:g} rad) must be below fade_end ({self.fade_end:g} rad)")
        return self


class SwivelControlOperator(Operator):
    """Joint position commands that put a robot arm's end effector where a human's hand is, mapped into the robot's
    workspace, with its elbow at a desired swivel angle (:class:`SwivelController`).

    One ``command`` per sample on ``state`` (the plant's rate), for that measurement with the latest ``hand`` and
    ``swivel`` held, stamped with the state's event time, together with ``robot_swivel`` (the robot's own swivel
    angle at the measured state less ``swivel_offset``: in the human's terms, to plot against the desired one; rad;
    NaN where undefined) and ``ee_error`` (the end-effector position error there,
    m). ``hand`` and ``swivel`` only change what is held; they emit nothing. With ``hold: velocity``
    (the default) what is held moves on at the rate of its last two samples (no further apart than ``hold_gap_s``),
    and that rate is fed forward to the controller, so 30 Hz hand poses drive a faster loop smoothly; ``hold:
    position`` keeps it put. A state that comes before both have
    come is held and answered when the last of them arrives, at that sample's event time; a later state replaces a
    held one not yet answered. The inputs are declared hand, swivel, state, so targets at a state's event time are
    taken before it. The targets are held still (no feed-forward): a 30 Hz hand stream is followed a step at a time,
    through the controller's feedback gains.

    ``hand`` is a Vector with the human 6-D hand pose ``[x, y, z, theta_x, theta_y, theta_z]`` (m, rad; with
    ``name`` it must be those names in that order), ``swivel`` a Scalar (rad; for example the IN-DCNN's prediction),
    ``state`` a JointState with ``position`` (with ``name`` in any order), meant to be wired as a feedback input
    from the ``mujoco`` operator. ``command`` carries the robot's joint ``name``, ``position`` (``q + velocity
    dt_s``) and ``velocity`` (rad/s), for the ``mujoco`` operator's ``control: position``.

    Counted in the run summary: ``refused_malformed`` (a hand, swivel or state that does not fit: not used),
    ``refused_nan`` (NaN or infinity: not used), ``scaled_velocity`` and ``clipped_position`` (commands brought
    into the joint limits, see :class:`SwivelController`), ``waited_for_target`` (a state answered only when the
    targets came) and ``dropped_before_target`` (a state before the targets that a later state replaced, or that
    no target ever came for).

    Parameters
    ----------
    robot, mode, position_gain, orientation_gain, swivel_gain, damping, swivel_damping, fade_start, fade_end, dt_s,
    scale, offset
        See :class:`SwivelControlParams` and :class:`SwivelController`.

    Examples
    --------
    >>> from flowcore.testing import OperatorHarness
    >>> op = OperatorHarness(SwivelControlOperator)
    >>> state = {"position": [-0.63, -1.92, -0.51, -1.52, 0.55, -1.26, 1.77]}
    >>> op.feed("state", state, time_ns=0)  # no targets yet: held
    >>> op.feed("hand", {"values": [0.35, -0.15, 0.05, 0.0, 0.3, 0.0]}, time_ns=0)
    >>> op.feed("swivel", {"value": -0.5}, time_ns=0)
    >>> op.feed("state", state, time_ns=1_000_000)
    >>> [emitted.port for emitted in op.emitted]
    ['command', 'robot_swivel', 'ee_error', 'command', 'robot_swivel', 'ee_error']
    >>> dict(op.counters)
    {'waited_for_target': 1}

    References
    ----------
    Su et al., "An Incremental Learning Framework for Human-like Redundancy Optimization of Anthropomorphic
    Manipulators", eqs. 17-20: see :class:`SwivelController`; operators/mujoco_op.py for the JointState conventions.
    """

    inputs = {"hand": "Vector", "swivel": "Scalar", "state": "JointState"}
    outputs = {"command": "JointState", "robot_swivel": "Scalar", "ee_error": "Scalar"}
    Params = SwivelControlParams
    counts = {
        "refused_malformed": "input samples refused: a hand pose not of 6 values (or not named x, y, z, theta_x, "
        "theta_y, theta_z), a swivel angle not a number, or a state without position, with missing or unknown "
        "joints or a wrong number of positions",
        "refused_nan": "input samples refused: a hand pose, swivel angle or joint position was NaN or infinite",
        "scaled_velocity": "commands whose joint velocities were past the robot's velocity limits: all scaled "
        "down by one factor into them",
        "clipped_position": "commands whose joint positions were clipped to the robot's limits",
        "waited_for_target": "states that came before a hand pose and a swivel angle had both come, answered when "
        "the last of them came",
        "dropped_before_target": "states that came before the targets and were never answered: a later state "
        "replaced them, or the targets never came",
    }

    def setup(self) -> None:
        p = self.params
        self.controller = SwivelController(
            p.robot,
            p.mode,
            p.position_gain,
            p.orientation_gain,
            p.swivel_gain,
            p.damping,
            p.swivel_damping,
            p.fade_start,
            p.fade_end,
            p.dt_s,
            p.scale,
            p.offset,
            p.swivel_offset,
            p.tool_roll,
        )
        self.joint_names = list(self.controller.robot.joint_names)
        self._joint_index = {name: index for index, name in enumerate(self.joint_names)}
        self._target: tuple[np.ndarray, np.ndarray] | None = None
        self._swivel: float | None = None
        self._unanswered: np.ndarray | None = None
        self._reported = dict(self.controller.counts)
        self._hand_at = self._swivel_at = None  # the event time of the held hand target, of the held swivel angle
        self._twist = np.zeros(6)  # the held hand target's velocity (m/s, rad/s, world axes), velocity hold
        self._swivel_rate = 0.0  # the held swivel angle's rate (rad/s), velocity hold

    def on_sample(self, port: str, sample: Sample) -> None:
        import pinocchio as pin

        data = sample.data
        if port == "state":
            position = self._joint_position(data)
            if position is None:
                return
            if self._target is None or self._swivel is None:
                if self._unanswered is not None:
                    self.count("dropped_before_target")
                self._unanswered = position
                return
            self._command(position, sample.time_ns)
            return
        if port == "hand":
            names, values = data.get("name"), data.get("values")
            if (names and list(names) != list(EULER_NAMES)) or values is None or len(values) != 6:
                self.count("refused_malformed")
                return
            if not all(map(math.isfinite, values)):
                self.count("refused_nan")
                return
            target = self.controller.target_from_hand(values)
            if self._target is not None and self._rate_over(self._hand_at, sample.time_ns):
                span = (sample.time_ns - self._hand_at) * 1e-9
                self._twist = np.concatenate(
                    ((target[0] - self._target[0]) / span, pin.log3(target[1] @ self._target[1].T) / span)
                )
            else:
                self._twist = np.zeros(6)
            self._target, self._hand_at = target, sample.time_ns
        else:
            value = data.get("value")
            if not isinstance(value, (int, float)):
                self.count("refused_malformed")
                return
            if not math.isfinite(value):
                self.count("refused_nan")
                return
            if self._swivel is not None and self._rate_over(self._swivel_at, sample.time_ns):
                self._swivel_rate = (float(value) - self._swivel) / ((sample.time_ns - self._swivel_at) * 1e-9)
            else:
                self._swivel_rate = 0.0
            self._swivel, self._swivel_at = float(value), sample.time_ns
        if self._unanswered is not None and self._target is not None and self._swivel is not None:
            position, self._unanswered = self._unanswered, None
            self.count("waited_for_target")
            self._command(position, sample.time_ns)

    def on_end(self) -> None:
        if self._unanswered is not None:
            self.count("dropped_before_target")
            self._unanswered = None

    def _rate_over(self, before: int | None, now: int) -> bool:
        """Whether two samples, at event times ``before`` and ``now``, give the rate a velocity hold goes on at."""
        return (
            self.params.hold == "velocity" and before is not None and 0 < now - before <= self.params.hold_gap_s * 1e9
        )

    def _command(self, position: np.ndarray, now: int) -> None:
        """The command for the measured joint ``position`` at event time ``now``."""
        import pinocchio as pin

        (target, rotation), swivel = self._target, self._swivel
        if self.params.hold == "velocity":  # the held targets moved on to the state's time, their rates fed forward
            ahead_hand, ahead_swivel = (now - self._hand_at) * 1e-9, (now - self._swivel_at) * 1e-9
            target = target + self._twist[:3] * ahead_hand
            rotation = pin.exp3(self._twist[3:] * ahead_hand) @ rotation
            swivel = swivel + self._swivel_rate * ahead_swivel
        step = self.controller.step(
            position,
            target,
            rotation,
            self.controller.robot_swivel(swivel),
            twist=self._twist,
            swivel_rate=self._swivel_rate,
        )
        for what, total in self.controller.counts.items():
            if total != self._reported[what]:
                self.count(what, total - self._reported[what])
                self._reported[what] = total
        self.emit("command", {"name": self.joint_names, "position": step.position, "velocity": step.velocity})
        self.emit("robot_swivel", {"value": self.controller.human_swivel(step.swivel)})
        self.emit("ee_error", {"value": step.ee_error})

    def _joint_position(self, data: dict) -> np.ndarray | None:
        """The measured positions in the robot's joint order, or None (counted) when they do not fit the robot."""
        position, names = data.get("position"), data.get("name")
        if (
            position is None
            or len(position) != len(self.joint_names)
            or (names and (len(names) != len(position) or set(names) != set(self.joint_names)))
        ):
            self.count("refused_malformed")
            return None
        if not all(map(math.isfinite, position)):
            self.count("refused_nan")
            return None
        if names and list(names) != self.joint_names:
            return in_joint_order(position, [self._joint_index[name] for name in names])
        return np.asarray(position, dtype=float)
