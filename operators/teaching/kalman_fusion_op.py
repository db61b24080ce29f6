"""The ``kalman_fusion`` operator: each joint's measured angle fused with its measured angular velocity (the
method: :class:`operators.teaching.kalman_fusion.KalmanFusion`)."""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import model_validator

from flowcore import Field, Operator, Params, Sample
from operators.teaching.kalman_fusion import KalmanFusion
from operators.teaching.kinect_angles import JOINT_NAMES

KINECT_ANGLE_VARIANCE = [0.002, 0.029, 0.026, 0.0056, 0.10]
"""Variance (rad^2) of the Kinect's space-vector angles of :data:`JOINT_NAMES`: their squared RMS error against the
truth in ``recordings/teaching.mcap`` (2.6, 9.7, 9.2, 4.3 and 18.4 degrees)."""

PerJoint = float | list[float]


class KalmanFusionParams(Params):
    joints: list[str] = Field(list(JOINT_NAMES), min_length=1, description="the joints to fuse, in output order")
    measurement_noise: PerJoint = Field(
        KINECT_ANGLE_VARIANCE,
        description="R: variance of a measured angle (rad^2), one for all joints or one per joint",
    )
    process_noise: PerJoint = Field(
        1e-4,
        description="q: density of the white noise on an angle's rate (rad^2/s), one for all joints or one per joint",
    )
    bias_noise: PerJoint | None = Field(
        1e-5,
        description="qb: density of the velocity bias's random walk "
        "(rad^2/s^3), one or one per joint; null: no bias state",
    )
    initial_bias_variance: PerJoint = Field(
        1e-3, description="variance of the bias when a joint's filter starts ((rad/s)^2)"
    )
    emit_on: Literal["angles", "velocity"] = Field(
        "angles",
        description="when to emit the fused state: after each angle sample (its update), or after each velocity sample",
    )

    @model_validator(mode="after")
    def _a_valid_filter(self):
        self.method()
        return self

    def method(self) -> KalmanFusion:
        """The filter these parameters describe (ValueError naming the parameter when they describe none)."""
        return KalmanFusion(
            self.measurement_noise,
            self.process_noise,
            self.bias_noise,
            self.initial_bias_variance,
            joints=len(self.joints),
        )


class KalmanFusionOperator(Operator):
    """Fuses measured joint angles (``angles``: a JointState's ``position``, e.g. the Kinect's at 30 Hz, with
    dropouts) with measured angular velocities (``velocity``: a JointState's ``velocity``, e.g. the Myo's at 50 Hz,
    biased), one Kalman filter per joint, after Li et al.'s eqs. 4-7.

    The two inputs come merged in event-time order (at equal times the angles first). Each velocity sample carries
    the filters to its time with the velocity held so far and is then held; each angle sample carries them to its
    time and corrects them. A dropout (no angle message, or a message lacking a joint) is prediction only; a joint
    missing from a velocity message keeps its held velocity; both are counted (``joints_missing``). Joints are
    matched by name; names not in ``joints`` are ignored.

    Output ``fused`` (wire it to ``fused/joint_angles``): a JointState with ``joints`` as ``name``, the fused angle
    (rad) as ``position``, the fused rate (the velocity less its estimated bias, rad/s) as ``velocity``, and **the
    variance of the fused angle (rad^2) as** ``effort``, after each angle sample (``emit_on: angles``) or each
    velocity sample (``emit_on: velocity``). Nothing is emitted before every joint has had an angle
    (``before_first_angle``).

    Parameters
    ----------
    joints, measurement_noise, process_noise, bias_noise, initial_bias_variance
        The method's (:class:`operators.teaching.kalman_fusion.KalmanFusion`); per-joint values in ``joints``'
        order. The default R is the Kinect's error on the teaching recording (:data:`KINECT_ANGLE_VARIANCE`).
    emit_on
        ``angles`` (the Kinect's times) or ``velocity`` (the Myo's: a regular stream through the dropouts).

    Examples
    --------
    >>> from flowcore.testing import OperatorHarness
    >>> op = OperatorHarness(KalmanFusionOperator, joints=["elbow"], measurement_noise=0.01)
    >>> op.feed("angles", {"name": ["elbow"], "position": [0.5]}, time_ns=0)
    >>> op.feed("velocity", {"name": ["elbow"], "velocity": [1.0]}, time_ns=10_000_000)
    >>> op.feed("angles", {"name": ["elbow"], "position": [0.6]}, time_ns=110_000_000)
    >>> [(e.time_ns, e.data["name"], round(e.data["position"][0], 3)) for e in op.emitted]
    [(0, ['elbow'], 0.5), (110000000, ['elbow'], 0.6)]

    References
    ----------
    Li, Zhong, Yang, Yang, "An Incremental Learning Framework to Enhance Teaching by Demonstration Based on
    Multimodal Sensor Fusion", Front. Neurorobot. 2020: eqs. 4-7.
    """

    inputs = {"angles": "JointState", "velocity": "JointState"}
    outputs = {"fused": "JointState"}
    Params = KalmanFusionParams
    counts = {
        "late_angles": "angle samples earlier than the filters' time (inputs taken in arrival order): dropped",
        "late_velocity": "velocity samples earlier than the filters' time (inputs taken in arrival order): dropped",
        "refused_position": "angle samples refused: no position, or not one position per name",
        "refused_velocity": "velocity samples refused: no velocity, or not one velocity per name",
        "joints_missing": "joints missing from a sample, one per joint and sample: a missing angle is predicted "
        "only, a missing velocity keeps the one held",
        "before_first_angle": "fused states not emitted: a joint had had no angle yet",
    }

    def setup(self) -> None:
        # The filter's loops are compiled (or loaded from numba's cache) here, not at the first sample; checking a
        # pipeline imports no numba.
        import operators.teaching.kalman_loops  # noqa: F401

        self.fusion = self.params.method()
        self.joints = list(self.params.joints)
        self.columns: dict[tuple[str, ...], tuple[np.ndarray, np.ndarray, int]] = {}
        self.origin_ns: int | None = None

    def on_sample(self, port: str, sample: Sample) -> None:
        field = "position" if port == "angles" else "velocity"
        values = self._values(sample, field)
        if values is None:
            return
        if self.origin_ns is None:
            self.origin_ns = sample.time_ns
        time_s = (sample.time_ns - self.origin_ns) * 1e-9
        if self.fusion.time_s is not None and time_s < self.fusion.time_s:
            self.count(f"late_{port}")  # only where the inputs are taken in arrival order
            return
        if port == "angles":
            self.fusion.update(time_s, values)
        else:
            self.fusion.predict(time_s, velocity=values)
        if port == self.params.emit_on:
            self._emit_state(sample.time_ns)

    def _values(self, sample: Sample, field: str) -> np.ndarray | None:
        """The sample's ``field`` in ``joints``' order, NaN for a joint it lacks; None (counted) when it has no
        such field or not one value per name."""
        names, values = sample.data.get("name", []), sample.data.get(field)
        if values is None or len(values) != len(names):
            self.count(f"refused_{field}")
            return None
        key = tuple(names)
        if key not in self.columns:
            where = {name: i for i, name in enumerate(names)}
            found = np.array([name in where for name in self.joints])
            self.columns[key] = (
                found,
                np.array([where.get(name, 0) for name in self.joints]),
                int(np.count_nonzero(~found)),
            )
        found, index, missing = self.columns[key]
        if not missing:
            return np.asarray(values, dtype=float)[index]
        self.count("joints_missing", missing)
        return (
            np.where(found, np.asarray(values, dtype=float)[index], np.nan)
            if len(values)
            else np.full(len(self.joints), np.nan)
        )

    def _emit_state(self, time_ns: int) -> None:
        variance = self.fusion.variance
        if np.isnan(variance).any():
            self.count("before_first_angle")
            return
        self.emit(
            "fused",
            {
                "name": self.joints,
                "position": self.fusion.angle.tolist(),
                "velocity": self.fusion.rate.tolist(),
                "effort": variance.tolist(),
            },
            time_ns,
        )
