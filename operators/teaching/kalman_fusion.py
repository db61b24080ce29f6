"""Kalman fusion of joint angles (Kinect, noisy, with dropouts) with joint angular velocities (Myo, biased), one
filter per joint, all joints at once.

Plain numpy and numba (its loops, compiled: :mod:`operators.teaching.kalman_loops`), no runtime; the
``kalman_fusion`` operator (``operators.teaching.kalman_fusion_op``) adapts :class:`KalmanFusion` to a stream.
"""

from __future__ import annotations

import numpy as np

ANGLE, BIAS, P00, P01, P11, HELD = range(6)
"""The rows of :attr:`KalmanFusion.state` (6 x joints, a column per joint), shared with its compiled loops
(:mod:`operators.teaching.kalman_loops`): the angle estimate (rad), the bias estimate (rad/s), the covariance
entries P00, P01 and P11 of (angle, bias), and the velocity held since the last measurement (rad/s)."""


def _per_joint(value, joints: int, name: str) -> np.ndarray:
    """``value`` (one number for every joint, or one per joint) as a float array of shape (joints,); ValueError
    naming ``name`` for another length or a negative or non-finite value."""
    array = np.full(joints, float(value)) if np.ndim(value) == 0 else np.array(value, dtype=float)
    if array.shape != (joints,):
        raise ValueError(f"KalmanFusion: {name} must be one number or {joints} (one per joint), got {np.shape(value)}")
    if not np.all(np.isfinite(array)) or np.any(array < 0):
        raise ValueError(f"KalmanFusion: {name} must be finite and >= 0, got {array.tolist()}")
    return array


class KalmanFusion:
    """Fuses each joint's measured angle with its measured angular velocity, a Kalman filter per joint (all joints
    in one compiled loop, equal to one filterpy ``KalmanFilter`` per joint).

    Each joint follows eq. 6, ``angle' = velocity + noise``: the velocity is the filter's control input, the angle
    its measurement. Discretised over an interval dt, the angle moves by ``dt * (u - bias)``, where u is the last
    velocity sample (held until the next one: :meth:`predict` first carries the state to the new sample's time with
    the velocity held so far, then holds the new one), and each angle sample corrects it at its own time
    (:meth:`update`). So the velocity stream (Myo, 50 Hz) and the angle stream (Kinect, 30 Hz) each act at their own
    rate, as long as both come in time order. An angle that is NaN (a dropout) leaves its joint as predicted.

    The paper writes eq. 7 in continuous time with a constant S; here it is discretised with the noise densities
    the paper's S and R stand for. With ``bias_noise`` the state of a joint is ``[angle, bias]``: the velocity
    sensor's bias is a random walk (the Myo's drifts), estimated from the angles; without it the state is the angle
    alone (the paper's model) and a constant bias makes the estimate drift between angle samples. The paper is
    silent on both; the bias state is the sound choice when the velocities are biased.

    The process noise over an interval dt is the exact integral of the continuous model with white angle noise q
    and a bias random walk qb::

        Q = [[q dt + qb dt^3 / 3, -qb dt^2 / 2],
             [-qb dt^2 / 2,        qb dt     ]]

    A joint's filter starts at its first finite angle, with the angle's variance R and the bias 0 with variance
    ``initial_bias_variance``; until then its estimate is NaN.

    Parameters
    ----------
    measurement_noise
        R per joint: variance of a measured angle (rad^2); one number for all joints or one per joint.
    process_noise
        q per joint: density of the white noise on the angle's rate (rad^2/s), the velocity sensor's noise.
    bias_noise
        qb per joint: density of the bias random walk (rad^2/s^3); None: no bias state.
    initial_bias_variance
        Variance of the bias when a joint's filter starts ((rad/s)^2); used with ``bias_noise`` only.
    joints
        How many joints (needed when every other parameter is one number).

    Examples
    --------
    A joint at rest, measured at 0.5 rad while its velocity sensor reads a bias of 0.1 rad/s:

    >>> fusion = KalmanFusion(measurement_noise=0.01, process_noise=1e-4, bias_noise=1e-4, joints=1)
    >>> for step in range(300):
    ...     fusion.predict(step * 0.02, velocity=[0.1])
    ...     fusion.update(step * 0.02 + 0.01, angles=[0.5])
    >>> round(float(fusion.angle[0]), 3), round(float(fusion.bias[0]), 2), bool(abs(fusion.rate[0]) < 0.01)
    (0.5, 0.1, True)

    References
    ----------
    Li, Zhong, Yang, Yang, "An Incremental Learning Framework to Enhance Teaching by Demonstration Based on
    Multimodal Sensor Fusion", Front. Neurorobot. 2020: eqs. 4-7. D. Simon, "Optimal State Estimation", 2006.
    R. Labbe, filterpy (``filterpy.kalman.KalmanFilter``).
    """

    def __init__(
        self, measurement_noise, process_noise, bias_noise=None, initial_bias_variance=1e-3, joints: int | None = None
    ):
        sizes = {
            np.size(v)
            for v in (measurement_noise, process_noise, bias_noise, initial_bias_variance)
            if v is not None and np.ndim(v) > 0
        }
        if joints is None and len(sizes) != 1:
            raise ValueError(
                "KalmanFusion: give joints, or one value per joint in at least one parameter "
                f"(all of the same length; got lengths {sorted(sizes)})"
            )
        joints = joints if joints is not None else sizes.pop()
        if joints < 1:
            raise ValueError(f"KalmanFusion: joints must be >= 1, got {joints}")
        self.measurement_noise = _per_joint(measurement_noise, joints, "measurement_noise")
        if np.any(self.measurement_noise == 0):
            raise ValueError("KalmanFusion: measurement_noise must be > 0 (an exact angle leaves nothing to fuse)")
        self.process_noise = _per_joint(process_noise, joints, "process_noise")
        self.with_bias = bias_noise is not None
        self.bias_noise = _per_joint(0.0 if bias_noise is None else bias_noise, joints, "bias_noise")
        self.initial_bias_variance = _per_joint(initial_bias_variance, joints, "initial_bias_variance")
        self.joints = joints
        self.state = np.zeros((6, joints))
        self.state[ANGLE] = np.nan
        self.time_s: float | None = None

    def predict(self, time_s: float, velocity=None) -> None:
        """Carry the state to ``time_s`` (s, on any fixed origin) with the velocity held so far (zero before the
        first), then hold ``velocity`` (rad/s, one per joint; NaN entries keep the held one) if given."""
        velocity = None if velocity is None else self._vector(velocity, "velocity")
        self._advance(time_s)
        if velocity is not None:
            from operators.teaching.kalman_loops import hold

            hold(self.state, velocity)

    def update(self, time_s: float, angles) -> None:
        """Carry the state to ``time_s`` as :meth:`predict` does, then correct it with the measured ``angles``
        (rad, one per joint; NaN: no measurement of that joint, which stays predicted)."""
        angles = self._vector(angles, "angles")
        self._advance(time_s)
        self._correct(angles)

    @property
    def angle(self) -> np.ndarray:
        """The fused angle of each joint (rad; NaN before its first angle)."""
        return self.state[ANGLE].copy()

    @property
    def rate(self) -> np.ndarray:
        """The fused angular velocity of each joint: the held velocity less the estimated bias (rad/s)."""
        return self.state[HELD] - self.state[BIAS]

    @property
    def bias(self) -> np.ndarray:
        """The estimated bias of each joint's velocity sensor (rad/s; zeros without a bias state)."""
        return self.state[BIAS].copy()

    @property
    def variance(self) -> np.ndarray:
        """The variance of each fused angle (rad^2; NaN before the joint's first angle)."""
        return np.where(np.isnan(self.state[ANGLE]), np.nan, self.state[P00])

    def _advance(self, time_s: float) -> None:
        if self.time_s is not None:
            dt = time_s - self.time_s
            if dt < 0:
                raise ValueError(
                    f"KalmanFusion: time goes back from {self.time_s} s to {time_s} s; samples must come in time order"
                )
            if dt > 0:
                self._propagate(dt)
        self.time_s = time_s

    def _propagate(self, dt: float) -> None:
        from operators.teaching.kalman_loops import predict

        predict(self.state, self.process_noise, self.bias_noise, dt, self.with_bias)

    def _correct(self, angles: np.ndarray) -> None:
        from operators.teaching.kalman_loops import update

        update(self.state, self.measurement_noise, angles, self.initial_bias_variance, self.with_bias)

    def _vector(self, values, name: str) -> np.ndarray:
        array = np.asarray(values, dtype=float)
        if array.shape != (self.joints,):
            raise ValueError(
                f"KalmanFusion: {name} must have shape ({self.joints},) (one per joint), got {array.shape}"
            )
        return array


class FilterpyFusion(KalmanFusion):
    """The baseline of :class:`KalmanFusion`, the same filter as one ``filterpy.kalman.KalmanFilter`` per joint
    (state ``[angle]`` or ``[angle, bias]``, control input the held velocity through ``B``, the process noise
    rebuilt for each interval), with the same parameters and verbs. Each filter's mean and covariance are copied
    into :attr:`state` after each step, so the properties read the same. filterpy is imported only here.

    Parameters
    ----------
    measurement_noise, process_noise, bias_noise, initial_bias_variance, joints
        As :class:`KalmanFusion`'s.

    Examples
    --------
    >>> fusion = FilterpyFusion(measurement_noise=0.01, process_noise=1e-4, joints=1)
    >>> fusion.update(0.0, [0.5]); fusion.predict(0.5, velocity=[1.0]); fusion.predict(1.0)
    >>> round(float(fusion.angle[0]), 6), round(float(fusion.variance[0]), 6)
    (1.0, 0.0101)

    References
    ----------
    Li, Zhong, Yang, Yang, Front. Neurorobot. 2020: eqs. 4-7, as :class:`KalmanFusion`. R. Labbe, filterpy
    (``filterpy.kalman.KalmanFilter.predict`` and ``update``).
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        from filterpy.kalman import KalmanFilter

        size = 2 if self.with_bias else 1
        self.filters = [KalmanFilter(dim_x=size, dim_z=1, dim_u=1) for _ in range(self.joints)]
        for kf in self.filters:
            kf.H = np.eye(1, size)

    def _propagate(self, dt: float) -> None:
        if self.with_bias:
            F, B = np.array([[1.0, -dt], [0.0, 1.0]]), np.array([[dt], [0.0]])
        else:
            F, B = np.eye(1), np.array([[dt]])
        for joint, kf in enumerate(self.filters):
            if np.isnan(self.state[ANGLE, joint]):
                continue
            q, qb = self.process_noise[joint], self.bias_noise[joint]
            Q = (
                np.array([[q * dt + qb * dt**3 / 3, -qb * dt**2 / 2], [-qb * dt**2 / 2, qb * dt]])
                if self.with_bias
                else np.array([[q * dt]])
            )
            kf.predict(u=self.state[HELD, joint], B=B, F=F, Q=Q)
            self._copy(joint)

    def _correct(self, angles: np.ndarray) -> None:
        for joint, kf in enumerate(self.filters):
            z, r = angles[joint], self.measurement_noise[joint]
            if np.isnan(z):
                continue
            if np.isnan(self.state[ANGLE, joint]):
                kf.x = np.array([[z], [0.0]]) if self.with_bias else np.array([[z]])
                kf.P = np.diag([r, self.initial_bias_variance[joint]]) if self.with_bias else np.array([[r]])
            else:
                kf.update(z, R=r)
            self._copy(joint)

    def _copy(self, joint: int) -> None:
        kf, state = self.filters[joint], self.state
        state[ANGLE, joint], state[P00, joint] = kf.x[0, 0], kf.P[0, 0]
        if self.with_bias:
            state[BIAS, joint], state[P01, joint], state[P11, joint] = kf.x[1, 0], kf.P[0, 1], kf.P[1, 1]


def fuse(fusion: KalmanFusion, angle_times_s, angles, velocity_times_s, velocities) -> dict[str, np.ndarray]:
    """Run ``fusion`` over a recorded angle stream and velocity stream merged in time order (at equal times the
    angle first, as the ``kalman_fusion`` operator takes them), and return its estimate after each angle sample:
    ``{"angle", "rate", "variance"}``, each of shape (len(angle_times_s), joints).

    >>> fusion = KalmanFusion(measurement_noise=0.01, process_noise=1e-4, joints=1)
    >>> fuse(fusion, [0.0, 1.0], [[0.0], [0.6]], [0.0, 0.5], [[1.0], [0.0]])["angle"].round(3).tolist()
    [[0.0], [0.55]]
    """
    angle_times_s, velocity_times_s = np.asarray(angle_times_s, float), np.asarray(velocity_times_s, float)
    angles, velocities = np.asarray(angles, float), np.asarray(velocities, float)
    times = np.concatenate([angle_times_s, velocity_times_s])
    is_velocity = np.concatenate([np.zeros(len(angle_times_s), bool), np.ones(len(velocity_times_s), bool)])
    index = np.concatenate([np.arange(len(angle_times_s)), np.arange(len(velocity_times_s))])
    estimates = {name: np.empty((len(angle_times_s), fusion.joints)) for name in ("angle", "rate", "variance")}
    for k in np.lexsort((is_velocity, times)):
        if is_velocity[k]:
            fusion.predict(times[k], velocity=velocities[index[k]])
            continue
        fusion.update(times[k], angles[index[k]])
        for name, values in estimates.items():
            values[index[k]] = getattr(fusion, name)
    return estimates
