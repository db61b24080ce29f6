"""When IN-DCNN should learn again, and from which samples: eq. 13's query strategy of Su et al., or a drift
detector of river on the prediction error (:class:`QueryStrategy`). The module imports river and no torch itself
(the package's ``__init__`` loads torch).
"""

from __future__ import annotations

from river import drift, stats

from operators.swivel.in_dcnn_settings import DEFAULTS, Trigger


class QueryStrategy:
    """When an incremental model should learn again, and from which samples (Su et al., eq. 13).

    :meth:`observe` takes each absolute prediction error with the sample it belongs to. With ``trigger="paper"``
    a sample whose error exceeds ``xi`` times a streaming quantile of the errors before it (eq. 13's threshold
    eta_t) is a hard sample and is stored; once more than ``zeta`` are stored, :meth:`observe` returns them and the
    store starts again. The quantile keeps running across updates: it is the reference of what an error is.

    Eq. 13 gives the quantile as the "(n - 1)-th" of the errors without a level; the (n - 1)-th of n sorted errors
    tends to the maximum, which one outlier would set, so the default ``quantile=0.99`` is a high quantile
    estimated with the P-square algorithm (``river.stats.Quantile``). Note that even a stationary stream has hard
    samples (with half-normal errors about three in ten exceed 0.4 times the 99th percentile), so ``trigger="paper"``
    updates at a steady pace without drift and faster with it: that is the paper's rule, not a fault of this
    reading (the literal "(n - 1)-th" error only makes the threshold larger), and why it is not the ``in_dcnn``
    operator's default.

    With ``trigger="adwin"`` or ``"page_hinkley"`` a drift detector of river watches the absolute error instead
    (``ADWIN()`` with river's defaults; ``PageHinkley(mode="up", threshold=1.0)``: a rise of the mean error summed
    over samples, in rad, since river's default threshold of 50 would take hundreds of samples of a 0.2 rad rise).
    The paper's store holds hard samples from before the drift as well, so at a detection the strategy collects
    the ``drift_window`` samples that follow it, all of them, and returns those: the new concept only.

    Parameters
    ----------
    trigger
        ``"paper"``, ``"adwin"`` or ``"page_hinkley"``.
    xi
        Factor of the quantile in eq. 13's threshold (the paper's 0.4).
    zeta
        An update is due once more than this many hard samples are stored (the paper's 500).
    quantile
        Level of the streaming quantile of past errors, in (0, 1).
    drift_window
        With a detector: how many samples after a detection the update trains on.

    Examples
    --------
    Half-normal errors of 0.05 rad scale, 0.3 rad larger from sample 600: the store of 100 fills once in the 600
    samples before the step, then every 101 samples: each error after the step is a hard one.

    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> errors = np.abs(rng.normal(0, 0.05, 1000)) + 0.3 * (np.arange(1000) >= 600)
    >>> query = QueryStrategy(zeta=100)
    >>> [i for i, error in enumerate(errors) if query.observe(error, i) is not None]
    [233, 606, 707, 808, 909]

    References
    ----------
    Su et al., "An Incremental Learning Framework for Human-like Redundancy Optimization of Anthropomorphic
    Manipulators", IEEE: Sec. III-B-1 "Query strategy", eq. 13. River: ``stats.Quantile``, ``drift.ADWIN``,
    ``drift.PageHinkley``.
    """

    def __init__(
        self,
        trigger: Trigger = DEFAULTS.trigger,
        xi: float = DEFAULTS.xi,
        zeta: int = DEFAULTS.zeta,
        quantile: float = DEFAULTS.quantile,
        drift_window: int = DEFAULTS.drift_window,
    ):
        if trigger not in ("paper", "adwin", "page_hinkley"):
            raise ValueError(f"trigger must be 'paper', 'adwin' or 'page_hinkley', not {trigger!r}")
        if not 0 < quantile < 1:
            raise ValueError(f"quantile must be in (0, 1), not {quantile}")
        if xi <= 0 or zeta < 1 or drift_window < 1:
            raise ValueError(f"xi must be > 0 and zeta, drift_window >= 1 (got {xi}, {zeta}, {drift_window})")
        self.trigger, self.xi, self.zeta, self.drift_window = trigger, xi, zeta, drift_window
        self.quantile = stats.Quantile(quantile)
        self.detector = {
            "paper": None,
            "adwin": drift.ADWIN,
            "page_hinkley": lambda: drift.PageHinkley(mode="up", threshold=1.0),
        }[trigger]
        self.detector = self.detector() if self.detector else None
        self.store: list | None = [] if trigger == "paper" else None
        self.detected = False
        """Whether the last :meth:`observe` detected a drift (a detector fired, or the paper's store overflowed)."""
        self.counts = {"hard": 0, "detections": 0}

    def observe(self, error: float, sample) -> list | None:
        """Take the absolute error of one prediction and its sample; return the samples to learn from when an
        update is due, else None."""
        error = abs(error)
        if self.detector is None:
            threshold = self.quantile.get()
            self.quantile.update(error)
            if threshold is not None and error > self.xi * threshold:
                self.store.append(sample)
                self.counts["hard"] += 1
            self.detected = due = len(self.store) > self.zeta
        else:
            self.detector.update(error)
            self.detected = self.store is None and bool(self.detector.drift_detected)
            if self.detected:
                self.store = []
            if self.store is not None:
                self.store.append(sample)
            due = self.store is not None and len(self.store) >= self.drift_window
        self.counts["detections"] += self.detected
        if not due:
            return None
        samples, self.store = self.store, [] if self.detector is None else None
        return samples
