"""The compiled loops of :class:`operators.teaching.kalman_fusion.KalmanFusion` (numba): every joint's prediction,
correction and held velocity, in place on the filter's state array. Compiled (or loaded from numba's cache) when
this module is imported, by the filter's first step or the ``kalman_fusion`` operator's setup, not with the filter
itself: checking a pipeline's parameters compiles nothing.
"""

from __future__ import annotations

import numpy as np

from operators.compiled import compiled
from operators.teaching.kalman_fusion import ANGLE, BIAS, HELD, P00, P01, P11


@compiled
def predict(state, process_noise, bias_noise, dt, with_bias):
    """Propagate every joint's state by ``dt`` seconds with its held velocity (eq. 6 discretised), in place."""
    for joint in range(state.shape[1]):
        p00, p01, p11 = state[P00, joint], state[P01, joint], state[P11, joint]
        q, qb = process_noise[joint], bias_noise[joint]
        if with_bias:
            state[ANGLE, joint] += dt * (state[HELD, joint] - state[BIAS, joint])
            state[P00, joint] = p00 - 2.0 * dt * p01 + dt * dt * p11 + q * dt + qb * dt**3 / 3.0
            state[P01, joint] = p01 - dt * p11 - qb * dt * dt / 2.0
            state[P11, joint] = p11 + qb * dt
        else:
            state[ANGLE, joint] += dt * state[HELD, joint]
            state[P00, joint] = p00 + q * dt


@compiled
def update(state, measurement_noise, angles, initial_bias_variance, with_bias):
    """Correct every joint whose angle is finite with it (the Joseph form, as filterpy's ``KalmanFilter``), or
    start its filter there if it has none yet; joints with a NaN angle are left as predicted. In place."""
    for joint in range(state.shape[1]):
        z, r = angles[joint], measurement_noise[joint]
        if np.isnan(z):
            continue
        if np.isnan(state[ANGLE, joint]):  # the joint's first angle
            state[ANGLE, joint], state[BIAS, joint] = z, 0.0
            state[P00, joint], state[P01, joint] = r, 0.0
            state[P11, joint] = initial_bias_variance[joint] if with_bias else 0.0
            continue
        p00, p01, p11 = state[P00, joint], state[P01, joint], state[P11, joint]
        gain_angle = p00 / (p00 + r)
        innovation = z - state[ANGLE, joint]
        state[ANGLE, joint] += gain_angle * innovation
        state[P00, joint] = (1.0 - gain_angle) ** 2 * p00 + gain_angle * gain_angle * r
        if with_bias:
            gain_bias = p01 / (p00 + r)
            state[BIAS, joint] += gain_bias * innovation
            state[P01, joint] = (1.0 - gain_angle) * (p01 - gain_bias * p00) + gain_angle * gain_bias * r
            state[P11, joint] = gain_bias * gain_bias * (p00 + r) - 2.0 * gain_bias * p01 + p11


@compiled
def hold(state, velocity):
    """Hold each joint's new velocity, keeping the old one where the new is NaN, in place."""
    for joint in range(state.shape[1]):
        if not np.isnan(velocity[joint]):
            state[HELD, joint] = velocity[joint]


_warm_up = np.zeros((6, 1))  # compile the loops at import (or load numba's cache), not at a stream's first sample
predict(_warm_up, np.zeros(1), np.zeros(1), 0.1, True)
update(_warm_up, np.ones(1), np.zeros(1), np.zeros(1), True)
hold(_warm_up, np.zeros(1))
del _warm_up
