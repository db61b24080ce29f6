"""Our update rule of IN-DCNN's fully connected layer: a linear output layer over fixed features, recalibrated
online under a guard, with a pool of earlier layers to return to (:class:`GuardedHead`). Plain numpy.
"""

from __future__ import annotations

from typing import get_args

import numpy as np

from operators.swivel.in_dcnn_settings import DEFAULTS, Challenger


def rls_step(weights: np.ndarray, P: np.ndarray, features: np.ndarray, error: float) -> np.ndarray:
    """One step of recursive least squares: ``weights`` moved in place by the sample of ``features`` whose
    prediction missed by ``error`` (prediction - target), so that they minimise the loss over the samples so far;
    returns the new inverse precision ``P``."""
    gain = P @ features / (1.0 + features @ P @ features)
    weights -= gain * error
    return P - np.outer(gain, features @ P)


class GuardedHead:
    """A linear output layer over fixed features, recalibrated online under a guard, with a pool of earlier layers
    to return to: the update rule of ``INDCNN(update="guarded")``.

    Every layer of the pool (weights over the features with a constant 1 last) is scored prequentially: each sample
    is predicted by every layer before any learns from it, and a layer's score is the exponentially weighted mean
    of its squared errors over about ``span`` samples. The layer served is replaced by the best scorer of the pool
    only when that one scores below ``1 - margin`` times the served one, so when an earlier concept comes back, its
    layer does within a few samples.

    A challenger starts from the served layer: at :meth:`challenge` (called when a drift is detected), and with
    ``challenger="always"`` also at the first measured sample and whenever none learns (one was dropped). It learns
    each sample after it has predicted it, by recursive least squares from its start ``w0`` with prior precision
    ``prior``: after n samples it is the exact minimiser of ``prior / 2 |w - w0|^2 + 1/2 sum (phi_i w - psi_i)^2``,
    our reading of Su et al.'s incremental loss (eqs. 9-11: a preservation term on the change of the parameters
    plus the squared error on the new samples) solved as eq. 12 asks, ``dL/dw = 0``, for the FC layer. It joins the
    pool and is served once it has learnt ``min_samples`` samples and its squared errors since it started sum to
    less than ``1 - margin`` times those of the layers served meanwhile, on samples it had not yet learnt when it
    predicted them (held back: test, then train); it then goes on learning, served or not, until the next
    challenge. A challenger not served after ``max_samples`` is dropped. A false alarm restarts the challenger (with
    ``challenger="always"``, one that may have been learning, or the served layer that goes on learning, stops
    learning then), and the challenger it starts is served only if it predicted better (by ``margin``) than the
    layers served meanwhile on samples held back from it, which is no promise about the samples after it takes
    over. When the pool is full the layer served least recently leaves it (never the first, the trained one).

    Parameters
    ----------
    weights
        The trained layer: weights over the features, the bias last.
    prior
        Precision of the challenger's prior about its start (in the units of the normalised target).
    span
        Samples over which a layer's squared error is averaged (the weight of a sample is ``2 / (span + 1)``).
    margin
        A layer takes over from the served one only if its error is below ``1 - margin`` times the served one's.
    min_samples
        Samples a challenger learns before it may take over.
    max_samples
        A challenger not served after this many samples is dropped.
    pool_size
        Most layers kept, the trained one included.
    challenger
        ``"always"``: a challenger learns from the first measured sample on, and a detection restarts it from the
        served layer. ``"on_drift"``: only a detection starts one, and no layer learns between a challenger's end
        and the next detection. A detector fed with few measurements (an elbow measured now and then) needs many
        samples of time to fire, and its challenger as many to learn ``min_samples``, so that on_drift may learn
        nothing at all there (docs/performance.md, "The elbow measured now and then").

    Examples
    --------
    Features ``[u, 1]``; the target is ``u`` and then ``1 - u``: the challenger takes over, then the trained layer
    comes back with the old concept.

    >>> rng = np.random.default_rng(0)
    >>> head = GuardedHead(np.array([1.0, 0.0]), challenger="on_drift")
    >>> events = []
    >>> for i, u in enumerate(rng.uniform(-1, 1, 600)):
    ...     if i == 200:
    ...         head.challenge()
    ...     events.append(head.learn(np.array([u, 1.0]), 1 - u if 200 <= i < 400 else u))
    >>> [(i, event) for i, event in enumerate(events) if event]
    [(219, 'took_over'), (401, 'returned')]

    With the default ``challenger="always"`` the challenger learning from the start follows the change unasked:

    >>> head, events = GuardedHead(np.array([1.0, 0.0])), []
    >>> for i, u in enumerate(np.random.default_rng(0).uniform(-1, 1, 600)):
    ...     events.append(head.learn(np.array([u, 1.0]), 1 - u if 200 <= i < 400 else u))
    >>> [(i, event) for i, event in enumerate(events) if event]
    [(221, 'took_over'), (402, 'returned')]

    References
    ----------
    Su et al., "An Incremental Learning Framework for Human-like Redundancy Optimization of Anthropomorphic
    Manipulators", IEEE: eqs. 9-12 (the incremental loss). Prequential (test-then-train) evaluation: J. Gama,
    R. Sebastiao, P. P. Rodrigues, "On evaluating stream learning algorithms", Machine Learning 90, 2013.
    Recurring concepts kept as a pool of models: J. Gama, P. Kosina, "Recurrent concepts in data streams
    classification", Knowledge and Information Systems 40, 2014.
    """

    def __init__(
        self,
        weights,
        prior: float = DEFAULTS.prior,
        span: int = DEFAULTS.span,
        margin: float = DEFAULTS.margin,
        min_samples: int = DEFAULTS.min_samples,
        max_samples: int = DEFAULTS.max_samples,
        pool_size: int = DEFAULTS.pool_size,
        challenger: Challenger = DEFAULTS.challenger,
    ):
        if (
            prior <= 0
            or span < 1
            or not 0 <= margin < 1
            or min_samples < 1
            or max_samples < min_samples
            or pool_size < 2
            or challenger not in get_args(Challenger)
        ):
            raise ValueError(
                f"prior must be > 0, span >= 1, margin in [0, 1), 1 <= min_samples <= max_samples, "
                f"pool_size >= 2 and challenger one of {get_args(Challenger)} (got {prior}, {span}, {margin}, "
                f"{min_samples}, {max_samples}, {pool_size}, {challenger!r})"
            )
        self.prior, self.alpha, self.margin = prior, 2.0 / (span + 1), margin
        self.min_samples, self.max_samples, self.pool_size = min_samples, max_samples, pool_size
        self.challenger = challenger
        self.pool = [np.array(weights, dtype=np.float64)]
        self.scores = [0.0]
        self.last_served = [0]
        self.served = 0
        """Index in :attr:`pool` of the layer that predicts."""
        self.learning: dict | None = None  # the challenger, or the pool's layer it became: w, P, samples, pool index
        self.samples = 0

    def predict(self, features) -> float:
        """The served layer's output for one feature vector (the constant 1 last)."""
        return float(self.pool[self.served] @ features)

    def challenge(self) -> None:
        """Start a challenger from the served layer (a challenger not yet served is dropped for it)."""
        start = self.pool[self.served].copy()
        self.learning = {
            "w": start,
            "P": np.eye(len(start)) / self.prior,
            "samples": 0,
            "index": None,
            "score": self.scores[self.served],
            "sse": 0.0,
            "served_sse": 0.0,
        }

    def learn(self, features, target: float) -> str | None:
        """Score every layer on a measured sample, then let the challenger learn it; return ``"took_over"`` (the
        challenger is served), ``"returned"`` (a layer of the pool is served again), ``"dropped"`` (the challenger
        gave up) or None."""
        features = np.asarray(features, dtype=np.float64)
        self.samples += 1
        if self.learning is None and self.challenger == "always":
            self.challenge()
        for index, weights in enumerate(self.pool):
            self.scores[index] += self.alpha * ((weights @ features - target) ** 2 - self.scores[index])
        event = self._learn_challenger(features, target)
        best = int(np.argmin(self.scores))
        if best != self.served and self.scores[best] < (1 - self.margin) * self.scores[self.served]:
            self.served, event = best, "returned"
        self.last_served[self.served] = self.samples
        return event

    def _learn_challenger(self, features: np.ndarray, target: float) -> str | None:
        learning = self.learning
        if learning is None:
            return None
        weights, P = learning["w"], learning["P"]
        error = weights @ features - target
        learning["score"] += self.alpha * (error**2 - learning["score"])
        learning["sse"] += error**2
        learning["served_sse"] += (self.pool[self.served] @ features - target) ** 2
        learning["P"] = rls_step(weights, P, features, error)
        learning["samples"] += 1
        if learning["index"] is not None:
            return None
        if learning["samples"] >= self.min_samples and learning["sse"] < (1 - self.margin) * learning["served_sse"]:
            if len(self.pool) == self.pool_size:
                oldest = 1 + int(np.argmin(self.last_served[1:]))
                for kept in (self.pool, self.scores, self.last_served):
                    del kept[oldest]
                self.served -= self.served > oldest
            self.pool.append(weights)
            self.scores.append(learning["score"])
            self.last_served.append(self.samples)
            learning["index"] = self.served = len(self.pool) - 1
            return "took_over"
        if learning["samples"] >= self.max_samples:
            self.learning = None
            return "dropped"
        return None
