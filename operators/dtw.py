"""Dynamic time warping, once for the whole project: whole-sequence DTW and its warping path from dtaidistance's C
library, an online DTW that takes the other sequence one sample at a time, and a set of single-channel online DTWs
stepped together (one per joint).

Both use the accumulated cost of Li, Zhong, Yang, Yang, "An Incremental Learning Framework to Enhance Teaching by
Demonstration Based on Multimodal Sensor Fusion" (Front. Neurorobot. 2020), eq. 9, with the squared Euclidean
distance as the local cost::

    E(i, j) = |x_i - y_j|^2 + min(E(i - 1, j), E(i, j - 1), E(i - 1, j - 1)),   E(0, 0) = |x_0 - y_0|^2

and the cost of two sequences is ``E(n - 1, m - 1)``. dtaidistance returns the square root of that sum (its
"distance"); :func:`dtw` squares it back, so both functions here give the same number. :class:`ChannelOnlineDTW`
also offers the norm ``|x_i - y_j|`` as the local cost (``local_cost="norm"``), the segment online DTW's eq. 1.
Sequences are arrays of shape (n,) (one channel) or (n, d) (d channels, compared as one vector per sample).

Plain numpy, dtaidistance and numba, no runtime.
"""

from __future__ import annotations

import warnings

import numba
import numpy as np
from dtaidistance import dtw as dtw_1d
from dtaidistance import dtw_ndim

from operators.compiled import compiled

LOCAL_COSTS = ("squared", "norm")
"""The local costs :class:`ChannelOnlineDTW` offers: the squared difference, or its absolute value."""


def as_sequence(values, name: str = "sequence", channels: int | None = None) -> np.ndarray:
    """``values`` as a float64, C-contiguous array of shape (n, d), n >= 1: a 1-D array is one channel.

    ValueError naming ``name`` for another number of dimensions, an empty sequence, values that are not finite, or
    (when ``channels`` is given) a number of channels other than ``channels``.

    >>> as_sequence([1.0, 2.0]).shape
    (2, 1)
    """
    array = np.ascontiguousarray(values, dtype=float)
    if array.ndim == 1:
        array = array[:, None]
    if array.ndim != 2:
        raise ValueError(f"{name} must have shape (n,) or (n, d), got shape {array.shape}")
    if array.shape[0] == 0:
        raise ValueError(f"{name} is empty: it needs at least one sample")
    if channels is not None and array.shape[1] != channels:
        raise ValueError(f"{name} has {array.shape[1]} channels per sample, the other sequence {channels}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} holds values that are not finite (NaN or inf)")
    return array


def dtw(x, y, window: int | None = None, return_path: bool = False):
    """The DTW cost of sequences ``x`` and ``y`` (eq. 9, squared Euclidean local cost) and, with
    ``return_path=True``, the optimal warping path, by dtaidistance's C library.

    Parameters
    ----------
    x, y
        Sequences of shape (n,) or (n, d) and (m,) or (m, d), the same d (a (n,) array and an (m, 1) array match).
    window
        dtaidistance's band (Sakoe-Chiba): sample i of x may only match samples j of y with
        ``|i - j| < window`` beyond the length difference (``window=1`` on equal lengths is the diagonal).
        None: no band.
    return_path
        Also return the path: an int array of shape (k, 2) of index pairs (i, j), from (0, 0) to (n - 1, m - 1),
        each step adding 0 or 1 to each index and at least 1 to one.

    Returns
    -------
    The cost (a float, the sum of the squared distances along the path), or ``(cost, path)``.

    Examples
    --------
    >>> dtw([0.0, 1.0, 2.0], [0.0, 1.0, 1.0, 2.0])
    0.0
    >>> cost, path = dtw([0.0, 1.0], [0.0, 3.0], return_path=True)
    >>> cost, path.tolist()
    (4.0, [[0, 0], [1, 1]])

    References
    ----------
    Li et al., "An Incremental Learning Framework to Enhance Teaching by Demonstration Based on Multimodal Sensor
    Fusion": eqs. 8-9. W. Meert et al., dtaidistance (DTAI Research Group, KU Leuven).
    """
    x = as_sequence(x, "dtw: x")
    y = as_sequence(y, "dtw: y", channels=x.shape[1])
    if window is not None and (isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 1):
        raise ValueError(f"dtw: window must be an integer >= 1 or None, got {window!r}")
    settings = {"use_c": True} if window is None else {"use_c": True, "window": int(window)}
    if x.shape[1] == 1:
        library, x, y = dtw_1d, np.ascontiguousarray(x[:, 0]), np.ascontiguousarray(y[:, 0])
    else:
        library = dtw_ndim
    if not return_path:
        return float(library.distance(x, y, **settings)) ** 2
    path, distance = library.warping_path(x, y, include_distance=True, **settings)
    return float(distance) ** 2, np.asarray(path, dtype=np.int64).reshape(-1, 2)


def _sample_values(sample, channels: int, caller: str) -> np.ndarray:
    """``sample`` as a flat float array of the reference's ``channels`` values; a ValueError naming ``caller``
    when it has another number of values."""
    values = np.asarray(sample, dtype=float).reshape(-1)
    if values.shape != (channels,):
        raise ValueError(
            f"{caller}: a sample must have {channels} values (the reference's channels), got shape {np.shape(sample)}"
        )
    return values


@compiled
def _column(reference, sample, previous, previous_start, column, start, first, open_begin):
    """Write eq. 9's column of one new sample of the other sequence into ``column`` (and, in ``start``, the
    reference index where the best path to each cell began) from the previous column; return the last cell, or
    NaN, writing nothing, when the sample is not finite."""
    m, d = reference.shape
    for k in range(d):
        if not np.isfinite(sample[k]):
            return np.nan
    for i in range(m):
        local = 0.0
        for k in range(d):
            difference = reference[i, k] - sample[k]
            local += difference * difference
        if first:
            if i == 0 or open_begin:
                column[i], start[i] = local, i
            else:
                column[i], start[i] = local + column[i - 1], start[i - 1]
        elif i == 0:
            column[i], start[i] = local + previous[i], previous_start[i]
        else:
            best, best_start = previous[i - 1], previous_start[i - 1]  # diagonal first: ties keep the diagonal
            if column[i - 1] < best:
                best, best_start = column[i - 1], start[i - 1]
            if previous[i] < best:
                best, best_start = previous[i], previous_start[i]
            column[i], start[i] = local + best, best_start
    return column[m - 1]


class OnlineDTW:
    """DTW of a stream against a fixed reference, one sample at a time: each :meth:`update` adds one column of
    eq. 9's accumulated cost matrix E (reference index i down, stream index j across) in O(len(reference)), and
    returns the cost so far, ``E(m - 1, j)``: the DTW cost of the whole reference against the stream up to now.
    After the stream's last sample it equals :func:`dtw` of the reference and the whole stream.

    Parameters
    ----------
    reference
        Shape (m,) or (m, d). Each stream sample is then a scalar (or shape (1,)), or of shape (d,).
    open_begin
        False: the path starts at (0, 0), the stream's first sample against the reference's first. True (a
        subsequence start): the stream's first sample may match any reference sample i0, the path then runs from
        (i0, 0) to (m - 1, j), and the cost is the least over i0 (the reference samples before i0 cost nothing):
        the stream may have started part-way through the reference. :attr:`start` says where. The path always
        ends at the reference's last sample; :meth:`best_end` gives the open end (the best reference prefix).

    Attributes
    ----------
    samples
        Stream samples taken since the start or the last :meth:`reset`.
    cost
        ``E(m - 1, j)`` after the last sample (inf before the first).
    start
        The reference index i0 at which the optimal path to ``E(m - 1, j)`` began (0 unless ``open_begin``).

    Examples
    --------
    >>> online = OnlineDTW([0.0, 1.0, 2.0])
    >>> [online.update(value) for value in [0.0, 1.0, 1.0, 2.0]]
    [5.0, 1.0, 1.0, 0.0]
    >>> OnlineDTW([5.0, 0.0, 1.0], open_begin=True).update(0.0), online.best_end()
    (1.0, (0.0, 2))

    References
    ----------
    Li et al., "An Incremental Learning Framework to Enhance Teaching by Demonstration Based on Multimodal Sensor
    Fusion": eq. 9, computed column by column as online and segment online DTW do (Nazzi et al., "Segment online
    DTW for smart rehabilitation of ASD children", GOODTECHS 2015).
    """

    def __init__(self, reference, open_begin: bool = False):
        self.reference = as_sequence(reference, "OnlineDTW: reference")
        self.open_begin = bool(open_begin)
        m = len(self.reference)
        self._columns = [np.full(m, np.inf), np.full(m, np.inf)]  # the previous and the current column, by turns
        self._starts = [np.zeros(m, dtype=np.int64), np.zeros(m, dtype=np.int64)]
        self.reset()

    def reset(self) -> None:
        """Forget the stream: the next sample is its first."""
        for column in self._columns:
            column[:] = np.inf
        self._current = 0
        self.samples = 0
        self.cost = float("inf")

    def update(self, sample) -> float:
        """Take the stream's next sample (a scalar or shape (d,)) and return the cost so far, ``E(m - 1, j)``."""
        values = _sample_values(sample, self.reference.shape[1], "OnlineDTW.update")
        previous, current = self._current, 1 - self._current
        cost = _column(
            self.reference,
            values,
            self._columns[previous],
            self._starts[previous],
            self._columns[current],
            self._starts[current],
            self.samples == 0,
            self.open_begin,
        )
        if cost != cost:
            raise ValueError(f"OnlineDTW.update: the sample holds values that are not finite: {values.tolist()}")
        self.cost = cost
        self._current = current
        self.samples += 1
        return self.cost

    @property
    def column(self) -> np.ndarray:
        """The last column ``E(:, j)`` (shape (m,), a copy): entry i is the cost of the stream so far against the
        reference up to sample i."""
        return self._columns[self._current].copy()

    @property
    def start(self) -> int:
        """The reference index at which the optimal path to ``E(m - 1, j)`` began."""
        return int(self._starts[self._current][-1])

    def best_end(self) -> tuple[float, int]:
        """The open end: ``(min_i E(i, j), i)``, the stream so far against the reference prefix (up to sample i)
        it matches best, and that i (the earliest of equal costs). ``(inf, 0)`` before the first sample."""
        column = self._columns[self._current]
        index = int(np.argmin(column))
        return float(column[index]), index


@compiled
def _channel_columns(references, sample, previous, previous_start, columns, starts, first, open_begin, squared, costs):
    """:func:`_column` for each channel k on its own: ``references[:, k]`` (m,) against ``sample[k]``, into
    ``columns[:, k]`` and ``starts[:, k]`` from ``previous[:, k]`` and ``previous_start[:, k]``, the last cells into
    ``costs``; False, writing nothing, when a value of the sample is not finite. The local cost is the squared
    difference when ``squared``, else its absolute value (the norm of a one-channel difference).

    The reference index runs outside and the channels inside: each cell waits for the one above it, but the
    channels' chains are independent, so the processor works on d cells at once instead of one at a time."""
    m, d = references.shape
    for k in range(d):
        if not np.isfinite(sample[k]):
            return False
    for i in range(m):
        for k in range(d):
            difference = references[i, k] - sample[k]
            local = difference * difference if squared else abs(difference)
            if first:
                if i == 0 or open_begin:
                    columns[i, k], starts[i, k] = local, i
                else:
                    columns[i, k], starts[i, k] = local + columns[i - 1, k], starts[i - 1, k]
            elif i == 0:
                columns[i, k], starts[i, k] = local + previous[i, k], previous_start[i, k]
            else:
                best, best_start = previous[i - 1, k], previous_start[i - 1, k]  # diagonal first: ties keep it
                if columns[i - 1, k] < best:
                    best, best_start = columns[i - 1, k], starts[i - 1, k]
                if previous[i, k] < best:
                    best, best_start = previous[i, k], previous_start[i, k]
                columns[i, k], starts[i, k] = local + best, best_start
    for k in range(d):
        costs[k] = columns[m - 1, k]
    return True


class ChannelOnlineDTW:
    """One single-channel :class:`OnlineDTW` per channel of a reference, stepped together: each :meth:`update`
    takes a sample of d values and adds one column of eq. 9 to each channel's own DTW (channel k of the stream
    against channel k of the reference, warped on its own), in one compiled call, and returns the d costs so far.
    The same costs as ``[OnlineDTW(reference[:, k], open_begin) for k in range(d)]`` updated one by one, with the
    per-call overhead paid once instead of d times: what a per-joint segment online DTW needs.

    Parameters
    ----------
    reference
        Shape (m, d): d channels of m samples (a 1-D array is one channel).
    open_begin
        As :class:`OnlineDTW`'s, for every channel.
    local_cost
        ``"squared"`` (eq. 9's ``|x_i - y_j|^2``, as :func:`dtw` and :class:`OnlineDTW`) or ``"norm"`` (``|x_i -
        y_j|``, the local cost of the segment online DTW of Ashary et al., "Adaptive Motion Imitation for Robot
        Assisted Physiotherapy Using DTW and RNN", eq. 1, and of MIRA, eq. 1; dtaidistance's
        ``inner_dist="euclidean"``). The squares weigh a large difference more than many small ones.

    Attributes
    ----------
    samples
        Stream samples taken since the start or the last :meth:`reset`.
    costs
        ``E_k(m - 1, j)`` of each channel after the last sample (inf before the first).

    Examples
    --------
    >>> online = ChannelOnlineDTW([[0.0, 5.0], [1.0, 5.0], [2.0, 5.0]])
    >>> [online.update(sample).tolist() for sample in [[0.0, 5.0], [1.0, 5.0], [1.0, 5.0], [2.0, 5.0]]]
    [[5.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 0.0]]
    >>> ChannelOnlineDTW([[0.0], [1.0], [2.0]], local_cost="norm").update([0.0]).tolist()
    [3.0]

    References
    ----------
    See :class:`OnlineDTW`.
    """

    def __init__(self, reference, open_begin: bool = False, local_cost: str = "squared"):
        self.reference = reference = as_sequence(reference, "ChannelOnlineDTW: reference")
        self.open_begin = bool(open_begin)
        if local_cost not in LOCAL_COSTS:
            raise ValueError(
                f"ChannelOnlineDTW: local_cost must be one of {', '.join(LOCAL_COSTS)}, got {local_cost!r}"
            )
        self.local_cost = local_cost
        self._squared = local_cost == "squared"
        m, d = reference.shape
        self._references = np.ascontiguousarray(reference)
        self._columns = np.full((2, m, d), np.inf)  # the previous and the current columns, by turns
        self._starts = np.zeros((2, m, d), dtype=np.int64)
        self.costs = np.full(d, np.inf)
        self.reset()

    def reset(self) -> None:
        """Forget the stream: the next sample is its first."""
        self._columns[:] = np.inf
        self._current = 0
        self.samples = 0
        self.costs[:] = np.inf

    def update(self, sample) -> np.ndarray:
        """Take the stream's next sample (d values) and return each channel's cost so far (a view: copy to keep)."""
        values = _sample_values(sample, self.reference.shape[1], "ChannelOnlineDTW.update")
        previous, current = self._current, 1 - self._current
        if not _channel_columns(
            self._references,
            values,
            self._columns[previous],
            self._starts[previous],
            self._columns[current],
            self._starts[current],
            self.samples == 0,
            self.open_begin,
            self._squared,
            self.costs,
        ):
            raise ValueError(f"ChannelOnlineDTW.update: the sample holds values that are not finite: {values.tolist()}")
        self._current = current
        self.samples += 1
        return self.costs

    @property
    def starts(self) -> np.ndarray:
        """Per channel, the reference index at which the optimal path to ``E_k(m - 1, j)`` began."""
        return self._starts[self._current][-1].copy()


with warnings.catch_warnings():  # compile once at import (or load numba's cache), not at a stream's first sample
    warnings.simplefilter("ignore", numba.NumbaWarning)
    OnlineDTW([0.0]).update(0.0)
    for local_cost in LOCAL_COSTS:
        ChannelOnlineDTW([[0.0, 0.0]], local_cost=local_cost).update([0.0, 0.0])
