"""Demonstrations aligned in time by DTW onto one reference demonstration, so that all have its length.

After Li, Zhong, Yang, Yang, "An Incremental Learning Framework to Enhance Teaching by Demonstration Based on
Multimodal Sensor Fusion" (Front. Neurorobot. 2020), eqs. 8-9 (the DTW of :mod:`operators.dtw`). Plain numpy, no
runtime; the ``dtw_align`` operator (``operators.teaching.dtw_align_op``) adapts it to a stream.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from operators.dtw import as_sequence, dtw

ReferenceRule = Literal["medoid", "longest", "first"]


@dataclass(frozen=True)
class Alignment:
    """The result of :func:`align_demonstrations`: ``aligned[n]`` is demonstration n on the reference's time base
    (shape (m, d), m the reference's length), ``costs[n, k]`` the DTW cost of demonstrations n and k (filled for
    the medoid rule; otherwise only the reference's row and column), ``reference`` the reference's index."""

    reference: int
    aligned: list[np.ndarray]
    costs: np.ndarray


def align_to(reference, sequence, window: int | None = None) -> tuple[np.ndarray, float]:
    """``sequence`` warped onto ``reference``'s time base by their optimal DTW path, and their DTW cost: sample i
    of the result is the mean of the samples of ``sequence`` that the path matches with reference sample i (at
    least one: a path visits every index). Shapes (m, d) and (n, d) (or (m,), (n,)); the result is (m, d).

    >>> aligned, cost = align_to([0.0, 1.0, 2.0], [0.0, 0.8, 1.2, 2.0, 2.0])
    >>> aligned[:, 0].round(6).tolist(), round(cost, 6)
    ([0.0, 1.0, 2.0], 0.08)
    """
    reference = as_sequence(reference, "align_to: reference")
    sequence = as_sequence(sequence, "align_to: sequence", channels=reference.shape[1])
    cost, path = dtw(reference, sequence, window=window, return_path=True)
    sums = np.zeros_like(reference)
    np.add.at(sums, path[:, 0], sequence[path[:, 1]])
    return sums / np.bincount(path[:, 0], minlength=len(reference))[:, None], cost


def choose_reference(sequences: list[np.ndarray], rule: ReferenceRule = "medoid",
                     window: int | None = None) -> tuple[int, np.ndarray]:
    """The index of the reference demonstration by ``rule``, and the matrix of DTW costs it computed (NaN where it
    needed none): ``medoid``, the demonstration of least total DTW cost to all others (the earliest of equals: the
    one most like the rest, so an outlier never sets the time base); ``longest``, the one of most samples (the
    earliest of equals: no demonstration is then compressed); ``first``, the first."""
    count = len(sequences)
    costs = np.full((count, count), np.nan)
    np.fill_diagonal(costs, 0.0)
    if rule == "medoid":
        for n in range(count):
            for k in range(n + 1, count):
                costs[n, k] = costs[k, n] = dtw(sequences[n], sequences[k], window=window)
        return int(np.argmin(costs.sum(axis=1))), costs
    if rule == "longest":
        return int(np.argmax([len(sequence) for sequence in sequences])), costs
    if rule == "first":
        return 0, costs
    raise ValueError(f"choose_reference: rule must be one of medoid, longest, first; got {rule!r}")


def align_demonstrations(sequences, rule: ReferenceRule = "medoid", window: int | None = None) -> Alignment:
    """Align every demonstration onto a reference chosen by ``rule`` (:func:`choose_reference`) with
    :func:`align_to`: all results have the reference's length, and the reference comes back unchanged.

    Parameters
    ----------
    sequences
        The demonstrations, each of shape (n_k,) or (n_k, d) (the joints' angles per sample), the same d.
    rule
        ``medoid`` (default), ``longest`` or ``first``: see :func:`choose_reference`.
    window
        The DTW band (:func:`operators.dtw.dtw`), None for none.

    Examples
    --------
    Three demonstrations of one move, the second most like the others (the third overshoots):

    >>> alignment = align_demonstrations([[0.0, 1.0, 2.0, 2.0], [0.0, 0.0, 1.2, 2.0], [0.0, 1.6, 3.0]])
    >>> alignment.reference, [a[:, 0].round(3).tolist() for a in alignment.aligned]
    (1, [[0.0, 0.0, 1.0, 2.0], [0.0, 0.0, 1.2, 2.0], [0.0, 0.0, 1.6, 3.0]])

    References
    ----------
    Li et al., "An Incremental Learning Framework to Enhance Teaching by Demonstration Based on Multimodal Sensor
    Fusion": eqs. 8-9 and Fig. 9 (the paper aligns its demonstrations but does not say onto what; the medoid is
    the sound choice, and the rule is a parameter).
    """
    if len(sequences) == 0:
        raise ValueError("align_demonstrations: no demonstrations to align")
    sequences = [as_sequence(s, f"align_demonstrations: demonstration {n}") for n, s in enumerate(sequences)]
    channels = {s.shape[1] for s in sequences}
    if len(channels) > 1:
        raise ValueError(f"align_demonstrations: the demonstrations have different numbers of channels "
                         f"{sorted(channels)}; each sample must hold the same joints")
    reference, costs = choose_reference(sequences, rule, window)
    aligned = []
    for n, sequence in enumerate(sequences):
        warped, cost = align_to(sequences[reference], sequence, window)
        costs[reference, n] = costs[n, reference] = cost
        aligned.append(warped)
    return Alignment(reference, aligned, costs)
