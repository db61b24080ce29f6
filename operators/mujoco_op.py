"""The ``mujoco`` operator: a simulated robot arm driven by JointState commands (adapter over ArmSimulator)."""

from __future__ import annotations

import threading
import time
from typing import Literal

import numpy as np
from pydantic import ValidationInfo, field_validator, model_validator

from flowcore import Field, Operator, Params, Sample
from operators import robots
from operators.joint_state import in_joint_order
from operators.robots import Control, RobotName

WALLCLOCK_BATCH_S = 0.002  # wallclock mode steps this much (at least a step) at a time: 500 wake-ups a second


class MujocoParams(Params):
    robot: RobotName = Field("kuka_lwr4", description="robot model, one of operators/robots/*.xml")
    rate_hz: float = Field(
        100.0,
        gt=0,
        description="publish rate of state and ee_pose, Hz of simulated time (in wallclock mode, of wall time); "
        "rounded to whole steps. In lockstep mode one period is also the delay from a command to the state it "
        "releases",
    )
    mode: Literal["lockstep", "wallclock"] = Field(
        "lockstep",
        description="lockstep: each command advances the simulation to its event time and one publish period "
        "beyond (deterministic, as fast as possible, able to close a loop); wallclock: the simulation runs in real "
        "time, each command is applied from its arrival",
    )
    control: Control = Field(
        "position",
        description="position: a command's position and velocity are the target of a servo that also compensates "
        "gravity; effort: a command's effort (N m) is the whole joint torque, held until the next command, with "
        "no servo and no gravity compensation (a torque-controlled arm)",
    )
    initial_state: bool = Field(
        False,
        description="start in setup, at rest at initial_position, and publish that state at once, before any "
        "command (what a controller closing a loop answers first); false: start at the first command",
    )
    initial_position: list[float] | None = Field(
        None,
        description="joint positions (rad, in the robot's joint order) to start from; the robot's home keyframe "
        "by default",
    )
    start_time_s: float = Field(
        0.0, ge=0, description="lockstep mode with initial_state: the event time (s) of the initial state"
    )
    max_gap_s: float = Field(
        60.0,
        gt=0,
        description="lockstep: a command further than this (s of event time) after the simulated time is "
        "a jump in time (a stream that starts long after the initial state, a gap between recordings): the clock "
        "moves to it without stepping the gap, the arm as it was; counted as jumped",
    )
    frame_id: str = Field("world", description="frame_id of the published ee_pose")

    @field_validator("rate_hz")
    @classmethod
    def _at_most_the_step_rate(cls, rate_hz: float, info: ValidationInfo) -> float:
        if "robot" in info.data:
            step_rate = 1.0 / robots.timestep_s(info.data["robot"])
            if rate_hz > step_rate:
                raise ValueError(f"rate_hz {rate_hz:g} is above the robot's step rate ({step_rate:g} Hz)")
        return rate_hz

    @field_validator("initial_position")
    @classmethod
    def _one_per_joint_within_the_limits(cls, position: list[float] | None, info: ValidationInfo):
        if position is None or "robot" not in info.data:
            return position
        robot, joints = info.data["robot"], robots.joints(info.data["robot"])
        if len(position) != len(joints.names):
            raise ValueError(
                f"initial_position has {len(position)} values; {robot} needs {len(joints.names)}, one per joint in "
                f"its order ({', '.join(joints.names)})"
            )
        outside = [
            f"{name} = {value:g} is not within [{low:.4g}, {high:.4g}]"
            for name, value, low, high in zip(joints.names, position, joints.lower, joints.upper)
            if not low <= value <= high
        ]
        if outside:
            raise ValueError(f"initial_position is outside {robot}'s joint limits (rad): {'; '.join(outside)}")
        return position

    @model_validator(mode="after")
    def _start_parameters_that_apply(self) -> "MujocoParams":
        if self.start_time_s != 0 and not (self.initial_state and self.mode == "lockstep"):
            raise ValueError(
                "start_time_s is the event time of the initial state in lockstep mode: it needs initial_state: true "
                "and mode: lockstep (in wallclock mode the initial state is stamped with the wall time)"
            )
        if self.initial_position is not None and not self.initial_state and self.control == "position":
            raise ValueError(
                "initial_position is where the arm starts before any command: it needs initial_state: true (without "
                "it, under control: position, the arm starts at the first command's position)"
            )
        return self


class MujocoOperator(Operator):
    """Simulates a robot arm in MuJoCo driven by the joint commands on ``command``; publishes what it measures.

    **Control** (``control``; the physics: :class:`operators.mujoco_sim.ArmSimulator`). In position control a
    command's ``position`` and ``velocity`` (zero when absent) are the target of a servo that also compensates
    gravity. In effort control a command's ``effort`` (N m) is the whole joint torque, held until the next command,
    with no servo and no gravity compensation added: a torque-controlled arm, held up only by a gravity term of the
    controller's own (as ``joint_pd``'s); its ``position`` and ``velocity`` are not applied (see **Start** for the
    first command's). Values come for every joint; with ``name`` they may come in any order; empty lists mean "not
    given", as in ROS. ``state`` carries the measured joint positions and velocities and the torques that drive
    the joints as ``effort`` (the actuators', gravity compensation included, or the applied command); ``ee_pose``
    the end-effector pose, computed only while something takes it (:meth:`~flowcore.operator.Operator.wanted`).

    **Start.** With ``initial_state`` the simulation starts in ``setup``, at rest at ``initial_position`` (the
    robot's ``home`` keyframe by default), and publishes its state and pose at once, before any command: stamped
    ``start_time_s`` in lockstep mode, the wall time in wallclock mode. That state is what a controller closing a
    loop answers first. Without it the simulation starts at the first command, at its event time (lockstep) or
    at the wall time it arrives (wallclock), at rest at its position clipped into the joint limits (in effort
    control, at ``initial_position`` when that command has none), and publishes the same way; a first command
    that cannot start it (malformed, or a NaN position) is refused, and the next one is waited for.

    **Lockstep mode**: deterministic, as fast as possible; the output depends only on the commands, never on the
    wall clock. State and pose are stamped with simulated time, published at the start and every period
    P = ``1 / rate_hz`` (whole model steps) of simulated time after it. A command with event time t

    1. advances the simulation, in whole steps, to t under the commands before it, publishing every P on the way;
    2. is applied at t (a refused one leaves the command before it in force);
    3. advances it to t + P, and publishes the state there, stamped t + P; publishing goes on every P from there.

    So a command's effect is first measured one period after it: the positive delay around a closed loop. A
    controller that answers each state with a command of the same event time gets its next state P later, and
    the loop runs in lockstep, one state, one command and P of simulated time a round; every state it gets is
    later than the command that released it. A command stream at ``rate_hz`` (pipelines/robot_demo.yaml) gets
    a state P after each command, and the simulation ends P after the last one. A command further than P from
    the one before also releases the states between (step 1, stamped before it; a closed loop has none). A
    command whose event time the simulation has already passed (it came less than P after the one before, or its
    time went back) is ``late``: applied at once, and answered at t + P when that is still ahead, so the
    simulation is never more than P ahead of the commands.

    **Wallclock mode**: the simulation starts as above and a stepping thread of the operator's own advances it
    with the wall clock, in batches of ``WALLCLOCK_BATCH_S`` of steps; each command is applied when it arrives,
    whatever its event time. State and pose are stamped with the wall time (ns since the epoch) that the simulated
    instant stands for, P apart. A batch that finishes after the next one is due counts an ``overrun``; the
    simulation then catches up, so it falls behind the wall clock only on a machine that cannot step the model in
    real time. At the end of the command stream the simulation is brought up to the wall time it ended at, and
    stops; when the pipeline stops, at once.

    Counted in the run summary: ``clipped_position`` and ``clipped_velocity`` (position control) and
    ``clipped_effort`` (effort control: beyond a joint's ``actuatorfrcrange``), clipped into the limits;
    ``refused_nan`` (a NaN or infinity in what would be applied: not applied); ``refused_malformed`` (missing or
    unknown joints, wrong lengths, no ``position`` in position control, no ``effort`` in effort control: not
    applied); ``late`` (lockstep, see above); ``jumped`` (lockstep: a command more than ``max_gap_s`` ahead of the
    simulated time moved its clock there, without simulating the gap); ``overrun`` (wallclock).

    Parameters
    ----------
    robot, rate_hz, mode, control, initial_state, initial_position, start_time_s, max_gap_s, frame_id
        See :class:`MujocoParams`.

    Examples
    --------
    A loop closed in lockstep: the arm publishes its initial state, and a controller answers each state with the
    gravity torques at its position, stamped with the state's time; each answer releases the next state, P later.

    >>> from flowcore.testing import OperatorHarness
    >>> arm = OperatorHarness(MujocoOperator, robot="zeno_arm", rate_hz=100, control="effort", initial_state=True)
    >>> for _ in range(3):
    ...     state = arm.output("state")[-1]
    ...     command = {"effort": arm.operator.sim.robot.gravity(state.data["position"]).tolist()}
    ...     arm.feed("command", command, time_ns=state.time_ns)
    >>> arm.times("state")
    [0, 10000000, 20000000, 30000000]
    >>> bool(np.allclose(arm.data("state")[-1]["position"], arm.operator.sim.robot.home, atol=1e-9))
    True

    References
    ----------
    docs/methods.md, "Robots"; MuJoCo documentation, "Simulation" (``mj_step``) and the references of
    :class:`operators.mujoco_sim.ArmSimulator`.
    """

    inputs = {"command": "JointState"}
    outputs = {"state": "JointState", "ee_pose": "Pose"}
    Params = MujocoParams
    counts = {
        "refused_malformed": "commands refused: missing or unknown joints, a wrong number of values, or no position "
        "(position control) or effort (effort control): not applied",
        "refused_nan": "commands refused: a position, velocity or effort to apply was NaN or infinite: not applied, "
        "the command before stays in force",
        "clipped_position": "position control: commands whose joint positions were clipped to the robot's limits",
        "clipped_velocity": "position control: commands whose joint velocities were clipped to the robot's velocity "
        "limits",
        "clipped_effort": "effort control: commands whose joint torques were clipped to the joints' torque limits "
        "(actuatorfrcrange)",
        "late": "lockstep: commands whose event time the simulation had already passed: applied at once",
        "jumped": "lockstep: commands more than max_gap_s ahead of the simulated time: the clock moved there, the "
        "gap not simulated",
        "overrun": "wallclock: batches of steps that finished after the next batch was due",
    }

    def setup(self) -> None:
        from operators.mujoco_sim import ArmSimulator  # MuJoCo: imported to simulate, not to check a pipeline

        p = self.params
        self.sim = ArmSimulator(p.robot, control=p.control)
        robot = self.sim.robot
        self.joint_names = list(robot.joint_names)
        self._joint_index = {name: index for index, name in enumerate(robot.joint_names)}
        self._joint_count = len(self.joint_names)
        self._sorted_names = sorted(self.joint_names)
        self._frame_id = p.frame_id
        self._effort = p.control == "effort"
        self._initial_position = np.asarray(robot.home if p.initial_position is None else p.initial_position, float)
        self.step_ns = round(self.sim.timestep * 1e9)
        self.publish_every = max(1, round(1.0 / (p.rate_hz * self.sim.timestep)))
        self.start_ns: int | None = None
        self.steps = 0
        self._next_publish = self.publish_every
        self._reported = dict(self.sim.counts)
        self._lockstep = p.mode == "lockstep"
        self._lock = threading.Lock()  # the simulation, between on_sample and the wallclock stepping thread
        self._stepper: threading.Thread | None = None
        self._ended = threading.Event()
        self._stepper_error: Exception | None = None
        self._wall_minus_monotonic_ns = time.time_ns() - time.monotonic_ns()
        if p.initial_state:
            self._start(self._initial_position, round(p.start_time_s * 1e9) if self._lockstep else self._now_ns())

    def _now_ns(self) -> int:
        """Wall time (ns since the epoch) read off the monotonic clock, so a clock adjustment cannot stall the arm."""
        return time.monotonic_ns() + self._wall_minus_monotonic_ns

    def on_sample(self, port: str, sample: Sample) -> None:
        if self._stepper_error is not None:
            self._raise_if_the_stepper_failed()
        command = self._command(sample.data)
        with self._lock:
            if self.start_ns is None:
                position = None if command is None else self._start_position(command)
                if position is None:
                    self.count("refused_malformed")
                    return
                if not np.isfinite(position).all():
                    self.count("refused_nan")
                    return
                self._start(
                    np.clip(position, self.sim.robot.lower, self.sim.robot.upper),
                    sample.time_ns if self._lockstep else self._now_ns(),
                )
            elif self._lockstep:
                self._jump_if_far(sample.time_ns)
                self._advance_to(sample.time_ns)
            if command is None:
                self.count("refused_malformed")
            elif self._effort:
                self.sim.command_effort(command[2])
            else:
                self.sim.command(command[0], command[1])
            if self._lockstep:
                self._answer(sample.time_ns)
            self._report_counts()

    def on_end(self) -> None:
        """Wallclock: stop the stepping thread, and simulate up to now, when the command stream ended."""
        if self._stepper is not None:
            self._ended.set()
            self._stepper.join()
            self._raise_if_the_stepper_failed()
            if not self.stopping:
                self._advance_to(self._now_ns())

    def _command(self, data: dict) -> tuple | None:
        """(position, velocity, effort) in the robot's joint order, each None when not given, as given (what is
        applied is made an array where it is applied: the simulator's commands take lists); None when the command
        does not fit the robot or lacks what the control applies."""
        position, velocity, effort = _given(data, "position"), _given(data, "velocity"), _given(data, "effort")
        names = _given(data, "name")
        if names is not None and not isinstance(names, list):
            names = list(names)  # (a decoded payload's names are a list already)
        count = self._joint_count
        if (
            (effort if self._effort else position) is None
            or (position is not None and len(position) != count)
            or (velocity is not None and len(velocity) != count)
            or (effort is not None and len(effort) != count)
        ):
            return None
        if names is None or names == self.joint_names:
            return position, velocity, effort
        if sorted(names) != self._sorted_names:
            return None
        order = [self._joint_index[name] for name in names]
        return in_joint_order(position, order), in_joint_order(velocity, order), in_joint_order(effort, order)

    def _start_position(self, command: tuple) -> np.ndarray:
        """Where a first command starts the arm: its position, or (effort control, none given) initial_position."""
        position = command[0]
        return self._initial_position if position is None else position

    def _start(self, position: np.ndarray, time_ns: int) -> None:
        """Start at rest at ``position`` at ``time_ns``, publish that state; in wallclock mode start the stepper."""
        self.sim.reset(position)
        self.start_ns = time_ns
        self.steps = 0
        self._next_publish = self.publish_every
        self._publish()
        if not self._lockstep:
            self._stepper = threading.Thread(
                target=self._step_with_the_wall_clock, daemon=True, name=f"{self.name}:wallclock"
            )
            self._stepper.start()

    def _step_with_the_wall_clock(self) -> None:
        """The wallclock stepping thread: advance a batch of steps each time the wall clock passes one."""
        batch_ns = max(1, round(WALLCLOCK_BATCH_S * 1e9 / self.step_ns)) * self.step_ns
        due_ns = self.start_ns
        try:
            while not self._ended.is_set():
                due_ns += batch_ns
                if self.wait(max(0, due_ns - self._now_ns()) / 1e9):
                    return
                with self._lock:
                    self._advance_to(due_ns)
                    if self._now_ns() > due_ns + batch_ns:
                        self.count("overrun")
        except Exception as error:
            if not self.stopping:  # while stopping, a publish may meet the closed session: not a fault
                self._stepper_error = error

    def _raise_if_the_stepper_failed(self) -> None:
        if self._stepper_error is not None:
            raise RuntimeError(
                f"the wallclock stepping thread failed: {self._stepper_error!r}; the simulation stopped"
            ) from self._stepper_error

    def _jump_if_far(self, time_ns: int) -> None:
        """Lockstep: move the clock, not the simulation, to a command more than ``max_gap_s`` ahead: simulating the
        gap step by step could take longer than anyone waits (a recording stamped in epoch time after an initial
        state at 0 s is decades ahead)."""
        gap = (time_ns - self.start_ns) // self.step_ns - self.steps
        if gap * self.step_ns > self.params.max_gap_s * 1e9:
            self.start_ns += gap * self.step_ns
            self.count("jumped")

    def _advance_to(self, time_ns: int) -> None:
        """Simulate up to ``time_ns`` (whole steps), publishing on the way; a time already passed counts ``late``."""
        target = (time_ns - self.start_ns) // self.step_ns
        if target < self.steps:
            self.count("late")
        self._run_to(target)

    def _answer(self, time_ns: int) -> None:
        """Lockstep, after a command at ``time_ns``: simulate one publish period past it and publish there, unless
        the simulation is past that already; publishing goes on every period from there."""
        answer = (time_ns - self.start_ns) // self.step_ns + self.publish_every
        if answer > self.steps:
            self._next_publish = answer
            self._run_to(answer)

    def _run_to(self, target: int) -> None:
        """Step up to step ``target``, publishing at each step that is due."""
        while self.steps < target:
            count = min(target, self._next_publish) - self.steps
            self.sim.step(count)
            self.steps += count
            if self.steps == self._next_publish:
                self._publish()
                self._next_publish += self.publish_every

    def _publish(self) -> None:
        time_ns = self.start_ns + self.steps * self.step_ns
        position, velocity, effort = self.sim.state()
        self.emit(
            "state",
            {"name": self.joint_names, "position": position, "velocity": velocity, "effort": effort},
            time_ns,
        )
        if not self.wanted("ee_pose"):  # its forward kinematics, for no one
            return
        position, orientation = self.sim.ee_pose()
        (x, y, z), (qx, qy, qz, qw) = position.tolist(), orientation.tolist()
        self.emit(
            "ee_pose",
            {
                "position": {"x": x, "y": y, "z": z},
                "orientation": {"x": qx, "y": qy, "z": qz, "w": qw},
                "frame_id": self._frame_id,
            },
            time_ns,
        )

    def _report_counts(self) -> None:
        if self.sim.counts == self._reported:
            return
        for what, total in self.sim.counts.items():
            if total != self._reported[what]:
                self.count(what, total - self._reported[what])
                self._reported[what] = total


def _given(data: dict, field: str):
    """``data[field]``, or None when absent or empty (a JointState's empty list means "not given", as in ROS)."""
    values = data.get(field)
    return None if values is None or len(values) == 0 else values
