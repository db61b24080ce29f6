"""Smooth joint targets for a robot arm: sinusoids around its home posture, and the source operator that emits them."""

from __future__ import annotations

import time

import numpy as np

from flowcore import Field, Operator, Params
from operators import robots
from operators.robots import RobotName


def sinusoid_targets(
    robot: robots.Robot, times, amplitude: float = 0.25, frequency_hz: float = 0.3, spread_hz: float = 0.2
) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities ((len(times), nq), rad and rad/s) of sinusoids around ``robot.home``.

    Joint k of n moves at ``frequency_hz + spread_hz * k / (n - 1)``, so the joints drift in and out of phase. Each
    joint's amplitude is at most a quarter of its range, and its centre is moved off the limits when needed, so the
    targets always stay inside the joint limits.

    >>> positions, velocities = sinusoid_targets(robots.load("zeno_arm"), [0.0, 0.5])
    >>> positions.shape, bool(np.all(velocities[0] > 0))
    ((2, 4), True)
    """
    amplitude = np.minimum(amplitude, 0.25 * (robot.upper - robot.lower))
    centre = np.clip(robot.home, robot.lower + amplitude, robot.upper - amplitude)
    omega = 2 * np.pi * (frequency_hz + spread_hz * np.linspace(0.0, 1.0, robot.nq))
    phase = omega * np.asarray(times, dtype=float)[:, None]
    return centre + amplitude * np.sin(phase), amplitude * omega * np.cos(phase)


class JointTargetsParams(Params):
    robot: RobotName = Field("kuka_lwr4", description="robot whose joints the targets are for")
    rate_hz: float = Field(100.0, gt=0, le=1e4, description="command rate, Hz of event time")
    duration_s: float = Field(10.0, gt=0, description="length of the stream, s of event time")
    amplitude: float = Field(0.25, gt=0, description="largest swing of a joint, rad (at most a quarter of its range)")
    frequency_hz: float = Field(0.3, gt=0, description="frequency of the first joint, Hz")
    spread_hz: float = Field(0.2, ge=0, description="the last joint moves this much faster, Hz")
    realtime: bool = Field(
        False,
        description="pace the commands at rate_hz on the wall clock, stamped with the wall "
        "time each is for (for a mujoco arm in wallclock mode); false: as "
        "fast as the pipeline takes them, event time from 0",
    )


class JointTargetsOperator(Operator):
    """Emits smooth joint commands (JointState with names, positions and velocities) for a robot arm.

    Sinusoids around the robot's home posture, inside its joint limits (:func:`sinusoid_targets`), stamped
    ``i / rate_hz`` from zero and emitted as fast as the pipeline takes them: every run emits the same commands.
    With ``realtime`` the i-th command is the target for, stamped with and emitted at the wall time
    ``t0 + i / rate_hz`` (``t0`` when the stream starts), like a live teleoperation stream.

    Parameters
    ----------
    robot, rate_hz, duration_s, amplitude, frequency_hz, spread_hz, realtime
        See :class:`JointTargetsParams`.

    Examples
    --------
    >>> from flowcore.testing import OperatorHarness
    >>> targets = OperatorHarness(JointTargetsOperator, robot="zeno_arm", rate_hz=10, duration_s=0.3)
    >>> targets.run()
    >>> [(data["name"][0], time_ns) for data, time_ns in zip(targets.data("out"), targets.times("out"))]
    [('shoulder_alpha', 0), ('shoulder_alpha', 100000000), ('shoulder_alpha', 200000000)]

    References
    ----------
    docs/methods.md, "Robots": the generator of joint targets of pipelines/robot_demo.yaml.
    """

    outputs = {"out": "JointState"}
    Params = JointTargetsParams

    def run(self) -> None:
        p = self.params
        robot = robots.load(p.robot)
        count = max(1, round(p.duration_s * p.rate_hz))
        stamps = [round(index * 1e9 / p.rate_hz) for index in range(count)]
        positions, velocities = sinusoid_targets(
            robot, np.arange(count) / p.rate_hz, p.amplitude, p.frequency_hz, p.spread_hz
        )
        names = list(robot.joint_names)
        started_ns = time.time_ns()
        for stamp, position, velocity in zip(stamps, positions, velocities):
            if p.realtime:
                stamp += started_ns
                if self.wait(max(0, stamp - time.time_ns()) / 1e9):
                    return
            elif self.stopping:
                return
            self.emit("out", {"name": names, "position": position, "velocity": velocity}, stamp)
