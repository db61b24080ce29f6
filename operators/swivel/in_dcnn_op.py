"""The ``in_dcnn`` operator: the human-like elbow swivel angle of each hand pose, learnt incrementally while it
streams (the method: :class:`operators.swivel.in_dcnn.INDCNN`)."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from pydantic import field_validator, model_validator

from flowcore import Field, Operator, Params, Sample
from operators.swivel.in_dcnn_settings import DEFAULTS, WEIGHTS, Challenger, Expansion, Trigger, Update
from operators.weights_file import readable_weights


class INDCNNParams(Params):
    """The operator's parameters: the method's, each with the method's default (:data:`DEFAULTS`) but ``update``
    and ``trigger``, where the operator's default is ours (the guarded update, started by Page-Hinkley) and the
    method's the paper's; then the operator's own (:data:`OPERATOR_PARAMETERS`)."""

    update: Update = Field(
        "guarded",
        description="guarded: a challenger FC layer served only if it predicts better, "
        "earlier layers kept to return to; paper: the FC layer retrained",
    )
    trigger: Trigger = Field(
        "page_hinkley",
        description="when to update: a river detector, or eq. 13's query strategy (paper: it fires without drift too)",
    )
    xi: float = Field(DEFAULTS.xi, gt=0, description="factor of the error quantile in eq. 13's threshold")
    zeta: int = Field(
        DEFAULTS.zeta, ge=1, description="an update is due once more than this many hard samples are stored"
    )
    quantile: float = Field(DEFAULTS.quantile, gt=0, lt=1, description="level of the streaming quantile of past errors")
    drift_window: int = Field(
        DEFAULTS.drift_window,
        ge=1,
        description="update paper, adwin/page_hinkley: samples after a detection to train on",
    )
    fc_epochs: int = Field(
        DEFAULTS.fc_epochs,
        ge=1,
        description="update paper: passes over the training set when the FC layer is retrained",
    )
    incremental_loss: bool = Field(
        DEFAULTS.incremental_loss, description="update paper: the FC layer minimises eq. 11 in closed form"
    )
    subset_dropout: tuple[float, float, float] | None = Field(
        DEFAULTS.subset_dropout,
        description="update paper: probabilities that a step changes a small, middle, large weight (eqs. 14-16)",
    )
    prior: float = Field(DEFAULTS.prior, gt=0, description="precision of the new FC layer's prior about the old one")
    span: int = Field(
        DEFAULTS.span, ge=1, description="update guarded: samples over which each layer's squared error is averaged"
    )
    margin: float = Field(
        DEFAULTS.margin,
        ge=0,
        lt=1,
        description="update guarded: a layer takes over if its error is below (1 - margin) times the served one's",
    )
    min_samples: int = Field(
        DEFAULTS.min_samples, ge=1, description="update guarded: samples a challenger learns before it may take over"
    )
    max_samples: int = Field(
        DEFAULTS.max_samples, ge=1, description="update guarded: a challenger not served after this many is dropped"
    )
    pool_size: int = Field(
        DEFAULTS.pool_size, ge=2, description="update guarded: most FC layers kept, the trained one included"
    )
    challenger: Challenger = Field(
        DEFAULTS.challenger,
        description="update guarded: always: a challenger learns from the start, a detection restarts it; "
        "on_drift: only a detection starts one",
    )
    seed: int = Field(DEFAULTS.seed, description="seeds the initial training (train_samples) and every update")
    expansion: Expansion = Field(DEFAULTS.expansion, description="over what eq. 1's mean and deviation are taken")
    weights: str | None = Field(str(WEIGHTS), description="trained model to start from (a path)")
    train_samples: int | None = Field(None, ge=2, description="instead of weights: train on the first N pairs")
    takeover: Literal["event_time", "live"] = Field(
        "event_time",
        description="update paper, event_time: the update takes over takeover_samples after its "
        "trigger; live: once trained",
    )
    takeover_samples: int = Field(30, ge=0, description="event_time: measured samples from trigger to takeover")

    @field_validator("weights")
    @classmethod
    def _weights_readable(cls, weights: str | None) -> str | None:
        return weights if weights is None else readable_weights(weights, "INDCNN.save")

    @model_validator(mode="after")
    def _one_start(self):
        if self.train_samples is not None and "weights" in self.model_fields_set and self.weights is not None:
            raise ValueError("give weights or train_samples, not both")
        if self.max_samples < self.min_samples:
            raise ValueError(f"max_samples ({self.max_samples}) must be at least min_samples ({self.min_samples})")
        if self.subset_dropout is not None and not all(0 <= p <= 1 for p in self.subset_dropout):
            raise ValueError(f"subset_dropout must be three probabilities in [0, 1], not {self.subset_dropout}")
        return self


OPERATOR_PARAMETERS = ("weights", "train_samples", "takeover", "takeover_samples")
"""The parameters of :class:`INDCNNParams` that are the operator's own; every other one is the method's."""


def configured(params: INDCNNParams):
    """The method, :class:`operators.swivel.in_dcnn.INDCNN`, untrained, with the method's parameters of ``params``
    (all but :data:`OPERATOR_PARAMETERS`): what the operator runs.

    >>> model = configured(INDCNNParams(zeta=7))
    >>> model.rule, model.strategy.trigger, model.strategy.zeta
    ('guarded', 'page_hinkley', 7)
    """
    from operators.swivel.in_dcnn import INDCNN  # torch: imported to run, not to check a pipeline

    return INDCNN(**params.model_dump(exclude=set(OPERATOR_PARAMETERS)))


@dataclass
class Training:
    """An update of ``update: paper`` from its trigger to its takeover: the FC layer trains on a thread of its
    own while the old model goes on predicting."""

    trigger: int
    """Measured samples the operator had taken at the trigger."""
    trigger_ns: int
    """Event time of the trigger's sample."""
    samples: int
    """Size of the training set."""
    started: float = field(default_factory=time.perf_counter)
    """When the training started (``time.perf_counter``, s)."""
    thread: threading.Thread | None = None
    """The thread that trains (:meth:`INDCNN.retrain`), once started."""
    weights: dict | None = None
    """The FC layer's new weights, once trained."""
    seconds: float = 0.0
    """Wall-clock time of the training, once done (s)."""


class INDCNNOperator(Operator):
    """Predicts the elbow swivel angle (rad) of each 6-D hand pose, and learns from the measured angle that
    follows: the IN-DCNN of Su et al. as a stream operator.

    Each ``pose`` (a Vector ``[x, y, z, theta_x, theta_y, theta_z]``) gives a ``predicted_swivel`` at its event
    time. Each measured ``swivel`` (a Scalar) is matched with the pose of the same event time (declared first, so
    it comes first) and gives ``swivel_error`` (predicted - measured) at its time; it then goes to the query
    strategy (a river drift detector, or eq. 13: ``trigger``), which says when a drift is detected (a ``drift``
    Event, ``kind: "drift"``).

    With ``update: guarded`` (the default, :class:`operators.swivel.in_dcnn.GuardedHead`) every measured sample
    scores the pool of FC layers and teaches the challenger (learning from the start, restarted at each detection;
    ``challenger: on_drift``, started by a detection only), at once and on the operator's
    thread (microseconds); an Event ``kind: "update"`` marks each change of the FC layer served (the challenger
    taking over, or an earlier layer coming back), ``kind: "dropped"`` a challenger given up; the counts go to the
    summary (``took_over``, ``returned``, ``dropped``). The outputs are the same on every run.

    With ``update: paper``, when an update is due the FC layer trains on a thread of its own while the old model
    goes on predicting
    (counted as ``served_by_old_model``); a second Event (``kind: "update"``) marks the takeover. With ``takeover:
    event_time`` the new model takes over when ``takeover_samples`` more measured samples have come after the
    trigger, waiting for the training there only if it is not done: the outputs are then the same on every run.
    With ``live`` it takes over at the first sample after the training ends. An update that comes due while one
    trains is skipped and counted (``updates_skipped``).

    The model starts from ``weights`` (by default the shipped file, see :mod:`operators.swivel.in_dcnn` for the
    command that regenerates it) or, with ``train_samples: N``, from the first N (pose, swivel) pairs of the stream,
    trained at once before any prediction (poses before then get none: ``before_training``). A swivel angle with
    no pose at its time is counted (``unmatched``) and dropped. The update Event's ``duration_s`` is the update's
    duration in event time, from the trigger's sample to the takeover's, and ``after_samples`` the measured samples
    between them; the training's wall-clock time is summed in the summary (``training_ms``), not in the outputs,
    so that with ``takeover: event_time`` two runs give the same recording, every channel alike.

    Parameters
    ----------
    update, trigger, xi, zeta, quantile, drift_window, fc_epochs, incremental_loss, subset_dropout, seed, expansion
        The method's (:class:`operators.swivel.in_dcnn.INDCNN`).
    prior, span, margin, min_samples, max_samples, pool_size, challenger
        The guarded update's (:class:`operators.swivel.in_dcnn.GuardedHead`).
    weights
        Path of a model saved by :meth:`INDCNN.save`; its ``expansion`` must be this one.
    train_samples
        Train from the stream's first N pairs instead of ``weights``.
    takeover, takeover_samples
        ``update: paper``: when an update's weights replace the old ones.

    Examples
    --------
    >>> from flowcore.testing import OperatorHarness
    >>> op = OperatorHarness(INDCNNOperator)
    >>> op.feed("pose", {"values": [0.3, -0.2, 0.0, 0.0, 0.0, 0.0]}, time_ns=0)
    >>> op.feed("swivel", {"value": -0.3}, time_ns=0)
    >>> [emitted.port for emitted in op.emitted]
    ['predicted_swivel', 'swivel_error']

    References
    ----------
    Su et al., "An Incremental Learning Framework for Human-like Redundancy Optimization of Anthropomorphic
    Manipulators", IEEE: eq. 1, Sec. II-C, eqs. 9-16, Sec. III-B.
    """

    inputs = {"pose": "Vector", "swivel": "Scalar"}
    outputs = {"predicted_swivel": "Scalar", "swivel_error": "Scalar", "drift": "Event"}
    Params = INDCNNParams
    counts = {
        "refused_pose": "poses refused: not 6 values",
        "before_training": "poses given no prediction: they came before the model was trained (train_samples)",
        "served_by_old_model": "update paper: predictions made by the old model while an update trained",
        "unmatched": "measured swivel angles with no pose at their event time: dropped",
        "took_over": "update guarded: times the challenger FC layer took over as the one served",
        "returned": "update guarded: times an earlier FC layer of the pool took over again",
        "dropped": "update guarded: challenger FC layers given up, not served after max_samples samples",
        "updates": "update paper: retrained FC layers that took over",
        "updates_skipped": "update paper: updates that came due while one trained: skipped",
        "training_ms": "update paper: wall-clock time spent training the FC layers that took over, summed (ms)",
        "hard": "trigger paper: hard samples stored, their error above xi times the error quantile (eq. 13)",
        "detections": "drifts the trigger detected (trigger paper: the store of hard samples overflowing zeta)",
    }

    def setup(self) -> None:
        p = self.params
        self.model = configured(p)
        if p.train_samples is None:
            self.model.load(p.weights)
        self.training_set: list[tuple[list, float]] = []
        self.pending: dict[int, tuple[np.ndarray, float | None]] = {}  # event time -> pose, prediction
        self.measured = 0
        self.training: Training | None = None
        self.queried = dict.fromkeys(self.model.strategy.counts, 0)  # the trigger's counts told the summary so far

    def on_sample(self, port: str, sample: Sample) -> None:
        if port == "pose":
            self._on_pose(sample)
        else:
            self._on_swivel(sample)

    def _on_pose(self, sample: Sample) -> None:
        pose = np.asarray(sample.data["values"], dtype=float)
        if pose.shape != (6,):
            self.count("refused_pose")
            return
        predicted = None
        if self.model.net is None:
            self.count("before_training")
        else:
            predicted = self.model.predict_one(pose)
            self.count("served_by_old_model", self.training is not None)
            self.emit("predicted_swivel", {"value": predicted}, sample.time_ns)
        self.pending[sample.time_ns] = (pose, predicted)

    def _on_swivel(self, sample: Sample) -> None:
        measured = sample.data["value"]
        if sample.time_ns not in self.pending:
            self.count("unmatched")
            return
        for time_ns in [t for t in self.pending if t < sample.time_ns]:  # poses whose angle never came
            del self.pending[time_ns]
        pose, predicted = self.pending.pop(sample.time_ns)
        self.measured += 1
        if predicted is None:
            self._collect(pose, measured)
            return
        self.emit("swivel_error", {"value": predicted - measured}, sample.time_ns)
        self._take_over(sample.time_ns)
        training_set = self.model.query(pose, measured, predicted)
        for what, total in self.model.strategy.counts.items():  # the trigger's own (QueryStrategy.counts)
            self.count(what, total - self.queried[what])
            self.queried[what] = total
        if self.model.strategy.detected or training_set is not None:
            self._event(
                "drift", f"drift detected by {self.params.trigger}", sample.time_ns, due=training_set is not None
            )
        if training_set is not None:
            self._start(training_set, sample.time_ns)
        if self.model.event is not None:  # update guarded: the served FC layer changed, or a challenger gave up
            self.count(self.model.event)
            texts = {
                "took_over": "the challenger FC layer took over",
                "returned": "an earlier FC layer took over again",
                "dropped": "the challenger FC layer was dropped",
            }
            self._event(
                "update" if self.model.event != "dropped" else "dropped",
                texts[self.model.event],
                sample.time_ns,
                served=self.model.guard.served,
                pool=len(self.model.guard.pool),
            )

    def _collect(self, pose: np.ndarray, measured: float) -> None:
        self.training_set.append((pose, measured))
        if len(self.training_set) == self.params.train_samples:
            self.model.learn_many([pose for pose, _ in self.training_set], [angle for _, angle in self.training_set])
            self.training_set = []

    def _start(self, training_set, time_ns: int) -> None:
        if self.training is not None:
            self.count("updates_skipped")
            return
        training = Training(trigger=self.measured, trigger_ns=time_ns, samples=len(training_set[1]))

        def train() -> None:
            training.weights = self.model.retrain(*training_set)
            training.seconds = time.perf_counter() - training.started

        training.thread = threading.Thread(target=train, name=f"{self.name}-update", daemon=True)
        training.thread.start()
        self.training = training

    def _take_over(self, time_ns: int) -> None:
        training = self.training
        if training is None:
            return
        if self.params.takeover == "event_time":
            if self.measured - training.trigger < self.params.takeover_samples:
                return
            training.thread.join()
        elif training.thread.is_alive():
            return
        self.model.install(training.weights)
        self.training = None
        self.count("updates")
        self.count("training_ms", round(training.seconds * 1000))
        self._event(
            "update",
            "FC layer retrained",
            time_ns,
            samples=training.samples,
            duration_s=(time_ns - training.trigger_ns) / 1e9,
            after_samples=self.measured - training.trigger,
        )

    def _event(self, kind: str, text: str, time_ns: int, **data) -> None:
        self.emit("drift", {"kind": kind, "text": text, "data": {"sample": self.measured, **data}}, time_ns)

    def on_end(self) -> None:
        if self.training is not None:
            self.training.thread.join()
