"""The DFT shape factor, speed factor and range of one cycle of periodic joint motion: the inputs of the reference
generator of Ashary et al. and MIRA. The ``dft_features`` operator (``operators.physio.dft_features_op``) computes
them per cycle of a stream; the class knows nothing of flowcore."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class CycleFeatures(NamedTuple):
    """The features of one cycle, per joint: ``shape`` (joints, components), ``speed`` (joints,), ``range``
    (joints,); :meth:`vector` lays them out joint by joint, as :func:`feature_names` names them."""

    shape: np.ndarray
    speed: np.ndarray
    range: np.ndarray

    def vector(self) -> np.ndarray:
        """``[shape_1 .. shape_c, speed, range]`` of the first joint, then of the next, ...: (joints * (c + 2),)."""
        return np.column_stack([self.shape, self.speed, self.range]).reshape(-1)

    @classmethod
    def from_vector(cls, values, joints: int) -> CycleFeatures:
        """The inverse of :meth:`vector` for ``joints`` joints.

        >>> features = CycleFeatures(np.ones((2, 2)), np.array([1.0, 1.0]), np.array([0.5, 0.2]))
        >>> CycleFeatures.from_vector(features.vector(), 2).range.tolist()
        [0.5, 0.2]
        """
        table = np.asarray(values, dtype=float).reshape(joints, -1)
        return cls(table[:, :-2], table[:, -2], table[:, -1])


def feature_names(joints, components: int = 2) -> list[str]:
    """The names of :meth:`CycleFeatures.vector`'s entries, ``<joint>/shape_<k>``, ``<joint>/speed``,
    ``<joint>/range``.

    >>> feature_names(["gamma"])
    ['gamma/shape_1', 'gamma/shape_2', 'gamma/speed', 'gamma/range']
    """
    per_joint = [f"shape_{k}" for k in range(1, components + 1)] + ["speed", "range"]
    return [f"{joint}/{name}" for joint in joints for name in per_joint]


class DFTFeatures:
    """Shape factor, speed factor and range of a cycle of joint angles, from its discrete Fourier transform.

    For each joint's cycle ``x`` of N samples ``dt`` apart (eq. 3: ``S_k = sum_l x_l exp(-i 2 pi k l / N)``), with
    the one-sided amplitude of frequency ``k / (N dt)`` being ``A_k = 2 |S_k| / N`` (k >= 1; the mean, k = 0, is
    the posture, not the motion):

    - the **shape factor** is the ``components`` largest amplitudes ``A_k``, largest first ("the largest two
      fundamental components of amplitude", Ashary et al. Sec. 3), divided by half the range: the papers
      normalise the coefficients "to make the training uniform for all ranges of motion" without saying how;
      divided by half the range, a pure sinusoid has shape factor 1 whatever its size, and the size is the range
      input's alone (``normalise=False`` keeps them in rad);
    - the **speed factor** is the fundamental frequency, that of the largest amplitude (for a window of one
      cycle, ``1 / (N dt)``), times ``normal_period_s``: 1 at the normal speed, 1.3 at the papers' fast variation
      and 0.7 at the slow one (the papers give the frequency without a unit; ``normal_period_s=1`` gives it in Hz);
    - the **range** is the peak-to-peak of the cycle (rad).

    A joint that does not move (range 0) has shape factor 0.

    Parameters
    ----------
    components
        How many amplitudes make the shape factor (the papers: 2).
    normal_period_s
        The period of the normal speed (s): the recording's 2.0 s.
    normalise
        Divide the amplitudes by half the range.

    Examples
    --------
    A cosine of amplitude 0.5 rad and a 2 s period with a second harmonic of 0.1 rad, in 60 samples:

    >>> t = np.arange(60) * 2.0 / 60
    >>> cycle = (0.5 * np.cos(np.pi * t) + 0.1 * np.cos(2 * np.pi * t))[:, None]
    >>> features = DFTFeatures().extract(cycle, sample_period_s=2.0 / 60)
    >>> features.shape.round(3).tolist(), features.speed.round(3).tolist(), features.range.round(3).tolist()
    ([[1.0, 0.2]], [1.0], [1.0])

    References
    ----------
    A. Ashary, M. M. Rayguru, J. Dowdy, N. Taghavi, D. O. Popa, "Adaptive Motion Imitation for Robot Assisted
    Physiotherapy Using Dynamic Time Warping and Recurrent Neural Network", PETRA 2024: Sec. 2 (normalised DFT
    coefficients and range as the network's inputs), eq. 3, Sec. 3 (the two largest amplitudes, the frequency),
    Fig. 9. "MIRA: Multi-Joint Imitation with Recurrent Adaptation for Robot-Assisted Rehabilitation", 2024: Sec. 2,
    Fig. 7.
    """

    def __init__(self, components: int = 2, normal_period_s: float = 2.0, normalise: bool = True):
        if components < 1:
            raise ValueError(f"DFTFeatures: components must be >= 1, got {components!r}")
        if not normal_period_s > 0:
            raise ValueError(f"DFTFeatures: normal_period_s must be > 0 (s), got {normal_period_s!r}")
        self.components, self.normal_period_s, self.normalise = components, normal_period_s, normalise

    def extract(self, cycle, sample_period_s: float) -> CycleFeatures:
        """The features of ``cycle`` (N samples x joints, rad; a 1-D array is one joint) sampled
        ``sample_period_s`` apart."""
        cycle = np.asarray(cycle, dtype=float)
        cycle = cycle[:, None] if cycle.ndim == 1 else cycle
        n = len(cycle)
        if cycle.ndim != 2 or n // 2 < self.components:
            raise ValueError(f"DFTFeatures.extract: a cycle must be (samples, joints) with at least "
                             f"{2 * self.components} samples for {self.components} components, got shape "
                             f"{cycle.shape}")
        if not np.all(np.isfinite(cycle)):
            raise ValueError("DFTFeatures.extract: the cycle holds values that are not finite")
        if not sample_period_s > 0:
            raise ValueError(f"DFTFeatures.extract: sample_period_s must be > 0 (s), got {sample_period_s!r}")
        amplitudes = 2 * np.abs(np.fft.rfft(cycle, axis=0))[1:] / n  # (bins, joints), bin k at index k - 1
        largest = np.argsort(-amplitudes, axis=0, kind="stable")[: self.components]
        shape = np.take_along_axis(amplitudes, largest, axis=0).T  # (joints, components)
        spread = np.ptp(cycle, axis=0)
        if self.normalise:
            shape = np.divide(shape, spread[:, None] / 2, out=np.zeros_like(shape), where=spread[:, None] > 0)
        fundamental = (largest[0] + 1) / (n * sample_period_s)
        return CycleFeatures(shape, fundamental * self.normal_period_s, spread)
