"""The ``mujoco`` operator: a simulated robot arm that follows JointState commands (adapter over ArmSimulator)."""

from __future__ import annotations

import threading
import time
from typing import Literal

import mujoco
import numpy as np
from pydantic import ValidationInfo, field_validator

from flowcore import Field, Operator, Params, Sample
from operators import robots
from operators.mujoco_sim import ArmSimulator
from operators.robots import RobotName

WALLCLOCK_BATCH_S = 0.002  # wallclock mode steps this much (at least a step) at a time: 500 wake-ups a second


class MujocoParams(Params):
    robot: RobotName = Field("kuka_lwr4", description="robot model, one of operators/robots/*.xml")
    rate_hz: float = Field(
        100.0,
        gt=0,
        description="publish rate of state and ee_pose, Hz of simulated time (in wallclock mode, of wall time); "
        "rounded to whole steps",
    )
    mode: Literal["lockstep", "wallclock"] = Field(
        "lockstep",
        description="lockstep: each command advances the simulation to its event time (deterministic, as fast as "
        "possible); wallclock: the simulation runs in real time from the first command, each command is the "
        "target from its arrival",
    )
    frame_id: str = Field("world", description="frame_id of the published ee_pose")

    @field_validator("rate_hz")
    @classmethod
    def _at_most_the_step_rate(cls, rate_hz: float, info: ValidationInfo) -> float:
        if "robot" in info.data:
            model = mujoco.MjModel.from_xml_path(str(robots.ROBOT_DIR / f"{info.data['robot']}.xml"))
            step_rate = 1.0 / model.opt.timestep
            if rate_hz > step_rate:
                raise ValueError(f"rate_hz {rate_hz:g} is above the robot's step rate ({step_rate:g} Hz)")
        return rate_hz


class MujocoOperator(Operator):
    """Simulates a robot arm in MuJoCo following the joint commands on ``command``; publishes what it measures.

    In lockstep mode the simulation starts, at rest, at the first command's position (clipped into the joint
    limits) and event time. Every later command first advances the simulation, in whole model timesteps, to its
    own event time (under the previous command), then becomes the target. So the output depends only on the
    commands, never on the wall clock, and the simulation ends at the last command's event time. The measured
    joint state and the end-effector pose are published every ``1 / rate_hz`` of simulated time, stamped with
    simulated time. How the joints are driven: :class:`operators.mujoco_sim.ArmSimulator`.

    In wallclock mode the simulation starts the same way on the first command, at the wall time it arrives, and
    a stepping thread of the operator's own advances it with the wall clock, in batches of about 2 ms of steps; each
    command becomes the target when it arrives, whatever its event time. State and pose are stamped with the
    wall time (ns since the epoch) that the simulated instant stands for, ``1 / rate_hz`` apart. A batch that
    finishes after the next one is due counts an ``overrun``; the simulation then catches up, so it falls
    behind the wall clock only on a machine that cannot step the model in real time. At the end of the command
    stream the simulation is brought up to the wall time it ended at, and stops; when the pipeline stops, at once.

    A command is a JointState with ``position`` and optionally ``velocity`` (zero when absent) for every joint;
    with ``name`` the values may come in any order. Counted in the run summary: ``clipped_position`` and
    ``clipped_velocity`` (clipped into the limits), ``refused_nan`` (a NaN or infinity: not applied),
    ``refused_malformed`` (missing or unknown joints, wrong lengths: not applied), ``late`` (an event time before
    the simulated time, lockstep: applied at once), ``overrun`` (wallclock).

    Parameters
    ----------
    robot, rate_hz, mode, frame_id
        See :class:`MujocoParams`.

    Examples
    --------
    >>> out = []
    >>> op = MujocoOperator(MujocoParams(robot="zeno_arm", rate_hz=100),
    ...                     emit=lambda port, data, time_ns: out.append((port, time_ns)))
    >>> op.setup()
    >>> for t_ms in (0, 10, 20):
    ...     command = {"position": [0.1, 0.2, 0.0, 0.5]}
    ...     op.on_sample("command", Sample("arm/command", "command", t_ms * 1_000_000, command, b""))
    >>> out[:4]
    [('state', 0), ('ee_pose', 0), ('state', 10000000), ('ee_pose', 10000000)]

    References
    ----------
    Issue 4 (robots); DESIGN.md, "Time, order and the end of a stream".
    """

    inputs = {"command": "JointState"}
    outputs = {"state": "JointState", "ee_pose": "Pose"}
    Params = MujocoParams

    def setup(self) -> None:
        self.sim = ArmSimulator(self.params.robot)
        robot = self.sim.robot
        self.joint_names = list(robot.joint_names)
        self._joint_index = {name: index for index, name in enumerate(robot.joint_names)}
        self.step_ns = round(self.sim.timestep * 1e9)
        self.publish_every = max(1, round(1.0 / (self.params.rate_hz * self.sim.timestep)))
        self.start_ns: int | None = None
        self.steps = 0
        self._reported = dict(self.sim.counts)
        self._lockstep = self.params.mode == "lockstep"
        self._lock = threading.Lock()  # the simulation, between on_sample and the wallclock stepping thread
        self._stepper: threading.Thread | None = None
        self._ended = threading.Event()
        self._stepper_error: Exception | None = None
        self._wall_minus_monotonic_ns = time.time_ns() - time.monotonic_ns()

    def _now_ns(self) -> int:
        """Wall time (ns since the epoch) read off the monotonic clock, so a clock adjustment cannot stall the arm."""
        return time.monotonic_ns() + self._wall_minus_monotonic_ns

    def on_sample(self, port: str, sample: Sample) -> None:
        self._raise_if_the_stepper_failed()
        command = self._command(sample.data)
        if command is None:
            self.count("refused_malformed")
            return
        position, velocity = command
        with self._lock:
            if self.start_ns is None:
                self._start(position, sample.time_ns if self._lockstep else self._now_ns())
            elif self._lockstep:
                self._advance_to(sample.time_ns)
            self.sim.command(position, velocity)
            self._report_counts()

    def on_end(self) -> None:
        """Wallclock: stop the stepping thread, and simulate up to now, when the command stream ended."""
        if self._stepper is not None:
            self._ended.set()
            self._stepper.join()
            self._raise_if_the_stepper_failed()
            if not self.stopping:
                self._advance_to(self._now_ns())

    def _command(self, data: dict) -> tuple[np.ndarray, np.ndarray | None] | None:
        """(position, velocity) in the robot's joint order, or None when the command does not fit the robot.

        Empty ``name`` and ``velocity`` lists mean "not given", as in ROS.
        """
        position, velocity, names = data.get("position"), data.get("velocity") or None, data.get("name") or None
        count = len(self.joint_names)
        if position is None or len(position) != count or (velocity is not None and len(velocity) != count):
            return None
        if names is None or names == self.joint_names:
            return np.asarray(position, dtype=float), None if velocity is None else np.asarray(velocity, dtype=float)
        if sorted(names) != sorted(self.joint_names):
            return None
        order = [self._joint_index[name] for name in names]
        return _in_joint_order(position, order), None if velocity is None else _in_joint_order(velocity, order)

    def _start(self, position: np.ndarray, time_ns: int) -> None:
        """Start at rest at ``position`` clipped into the limits; a NaN first command waits for the next one."""
        if np.isfinite(position).all():
            self.sim.reset(np.clip(position, self.sim.robot.lower, self.sim.robot.upper))
            self.start_ns = time_ns
            self._publish()
            if not self._lockstep:
                self._stepper = threading.Thread(target=self._step_with_the_wall_clock, daemon=True,
                                                 name=f"{self.name}:wallclock")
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
            raise RuntimeError(f"the wallclock stepping thread failed: {self._stepper_error!r}; the simulation "
                               f"stopped") from self._stepper_error

    def _advance_to(self, time_ns: int) -> None:
        target = (time_ns - self.start_ns) // self.step_ns
        if target < self.steps:
            self.count("late")
        while self.steps < target:
            next_publish = (self.steps // self.publish_every + 1) * self.publish_every
            count = min(target, next_publish) - self.steps
            self.sim.step(count)
            self.steps += count
            if self.steps == next_publish:
                self._publish()

    def _publish(self) -> None:
        time_ns = self.start_ns + self.steps * self.step_ns
        position, velocity, effort = self.sim.state()
        self.emit(
            "state",
            {"name": self.joint_names, "position": position, "velocity": velocity, "effort": effort},
            time_ns,
        )
        position, orientation = self.sim.ee_pose()
        (x, y, z), (qx, qy, qz, qw) = position.tolist(), orientation.tolist()
        self.emit(
            "ee_pose",
            {
                "position": {"x": x, "y": y, "z": z},
                "orientation": {"x": qx, "y": qy, "z": qz, "w": qw},
                "frame_id": self.params.frame_id,
            },
            time_ns,
        )

    def _report_counts(self) -> None:
        for what, total in self.sim.counts.items():
            if total != self._reported[what]:
                self.count(what, total - self._reported[what])
                self._reported[what] = total


def _in_joint_order(values: list, order: list[int]) -> np.ndarray:
    """``values`` whose k-th entry belongs to joint ``order[k]``, rearranged into joint order."""
    result = np.empty(len(values))
    result[order] = values
    return result
