"""The ``rnn_reference`` operator: the robot's next exercise cycle from the adapted DFT features, by the shipped
LSTM or GRU generator (the method: :class:`operators.physio.rnn_reference.RNNReference`)."""

from __future__ import annotations

import numpy as np
from pydantic import field_validator, model_validator

from flowcore import Field, Operator, Params, Sample
from operators.physio.dft_features import feature_names
from operators.physio.rnn_cells import Cell, weights_path
from operators.physio.segments import ZENO_JOINTS
from operators.weights_file import readable_weights


class RNNReferenceParams(Params):
    cell: Cell = Field("lstm", description="the generator: lstm (Ashary et al.) or gru (MIRA)")
    weights: str | None = Field(
        None, description="a model saved by RNNReference.save (a path); None: the shipped one of cell"
    )
    joints: list[str] = Field(
        list(ZENO_JOINTS), min_length=1, description="joint names of the emitted targets, in the features' joint order"
    )
    centres: list[float] = Field(..., description="the middle of each joint's swing (rad, in joints' order)")
    normal_period_s: float = Field(2.0, gt=0, description="period of speed factor 1 (s)")
    initial_features: list[float] | None = Field(
        None,
        description="features of a first cycle, emitted at start_time_s before any input (the "
        "feature_names layout: per joint shape_1 .. shape_c, speed, range); None: the first "
        "cycle follows the first adaptation",
    )
    start_time_s: float = Field(0.0, ge=0, description="event time of the initial cycle's first sample (s)")
    clock: bool = Field(
        False,
        description="take a clock input, a stream from outside a loop that drives it (any "
        "type; the operator ends when it ends)",
    )

    @field_validator("weights")
    @classmethod
    def _weights_readable(cls, weights: str | None) -> str | None:
        try:
            return weights if weights is None else readable_weights(weights, "RNNReference.save")
        except ValueError as error:
            raise ValueError(f"{error}, or leave weights out for the shipped weights of cell") from None

    @model_validator(mode="after")
    def _one_per_joint(self) -> RNNReferenceParams:
        if len(self.centres) != len(self.joints):
            raise ValueError(
                f"centres has {len(self.centres)} values; joints names {len(self.joints)} "
                f"({', '.join(self.joints)}): one centre per joint"
            )
        if self.initial_features is not None and len(self.initial_features) % len(self.joints):
            raise ValueError(
                f"initial_features has {len(self.initial_features)} values, not a whole number of "
                f"rows for {len(self.joints)} joints (per joint: shape_1 .. shape_c, speed, range)"
            )
        return self


class RNNReferenceOperator(Operator):
    """Emits the robot's reference, one exercise cycle at a time, generated from the adapted DFT features: the
    prediction layer of Ashary et al.'s and MIRA's frameworks.

    Each ``features`` sample (a Vector named as :func:`operators.physio.dft_features.feature_names` names them: per
    joint ``shape_1 .. shape_c``, ``speed``, ``range``; the ``fuzzy_adapt`` operator's ``adapted`` features) makes
    the next cycle: the features go through the network (:meth:`RNNReference.generate`), which runs only when they
    differ from the last cycle's (else the cycle is played again, counted ``repeated``), and the cycle's
    ``cycle_samples`` samples go out on ``target`` (JointState of ``joints``, rad) one sample period apart. The
    period is ``normal_period_s`` over the speed factor of the joint with the widest range (a small joint's
    fundamental can be a harmonic). The first sample is one sample period after the features, or after the
    previous cycle's last sample if that is later: the cycles follow each other, and every sample is later than the
    input it answers. ``generated`` (a Vector, at each cycle's first sample) holds the features it was made from.

    The operator can close a loop (reference -> subject -> sodtw, dft_features -> fuzzy_adapt -> features): mark
    ``features`` as ``feedback: true``, start the loop with ``initial_features`` (a first cycle, emitted before any
    input, from ``start_time_s``) and, with ``clock: true``, wire the ``clock`` input to a stream from outside the
    loop (a ``generator``) that drives it: the operator ends when the clock ends, and its samples are otherwise
    ignored.

    Features whose names are not these joints' (``name`` may be left out) or whose values are not finite, with a
    speed factor <= 0 or a range < 0, are refused and counted (``refused_features``).

    Parameters
    ----------
    cell, weights
        The generator: the shipped LSTM or GRU (:mod:`operators.physio.rnn_reference` names the command that
        regenerates them), or a saved model.
    joints, centres
        The robot's joints, in the features' joint order, and the middle of each one's swing (rad).
    normal_period_s
        The period of speed factor 1 (s).
    initial_features, start_time_s
        A first cycle, emitted before any input, and the event time of its first sample.
    clock
        Declare the ``clock`` input.

    Examples
    --------
    >>> from flowcore.testing import OperatorHarness
    >>> op = OperatorHarness(RNNReferenceOperator, centres=[0.35, 0.2, 0.1, 1.0])
    >>> features = [0.88, 0.31, 0.7, 0.09, 0.88, 0.31, 0.7, 0.07, 0.88, 0.31, 0.7, 0.13, 0.88, 0.31, 0.7, 1.0]
    >>> op.feed("features", {"values": features}, time_ns=10**9)
    >>> targets = np.array([data["position"] for data in op.data("target")])
    >>> period_s = (op.emitted[-1].time_ns - op.emitted[1].time_ns) * 60 / 59 / 1e9  # speed factor 0.7: 2 s / 0.7
    >>> len(targets), round(float(np.ptp(targets[:, 3])), 6), round(period_s, 3)
    (60, 1.0, 2.857)

    References
    ----------
    A. Ashary, M. M. Rayguru, J. Dowdy, N. Taghavi, D. O. Popa, "Adaptive Motion Imitation for Robot Assisted
    Physiotherapy Using Dynamic Time Warping and Recurrent Neural Network", PETRA 2024: eqs. 2 (LSTM) and 3 (DFT
    features), 60-sample cycles. "MIRA: Multi-Joint Imitation with Recurrent Adaptation for Robot-Assisted
    Rehabilitation", 2024: eqs. 3-8 (LSTM), 9-12 (GRU). The generator:
    :class:`operators.physio.rnn_reference.RNNReference`.
    """

    inputs = {"features": "Vector", "clock": "*"}
    outputs = {"target": "JointState", "generated": "Vector"}
    Params = RNNReferenceParams
    counts = {
        "refused_features": "features refused: not one value per feature of these joints (or other names), a value "
        "NaN or infinite, a speed factor <= 0 or a range < 0",
        "repeated": "cycles played again: their features were the last cycle's, the network not run",
        "generated": "cycles generated by the network (the initial_features cycle included)",
    }

    @classmethod
    def ports(cls, params: RNNReferenceParams) -> tuple[dict[str, str], dict[str, str]]:
        inputs = dict(cls.inputs) if params.clock else {"features": cls.inputs["features"]}
        return inputs, dict(cls.outputs)

    def setup(self) -> None:
        import torch  # the method's library: imported to run, not to check a pipeline

        from operators.physio.rnn_reference import RNNReference

        p = self.params
        # One intra-op thread (process-wide, as in_dcnn's training sets it): a generation is under a millisecond,
        # too small to gain from torch's pool of a thread a core, which would compete with the pipeline's threads.
        torch.set_num_threads(1)
        self.model = RNNReference.load(p.weights or weights_path(p.cell))
        joints, per_joint = self.model.shape
        if joints != len(p.joints):
            raise ValueError(f"{self.name}: the model was trained on {joints} joints, joints names {len(p.joints)}")
        self.names = feature_names(p.joints, per_joint - 2)
        self.joints, self.centres = list(p.joints), np.array(p.centres)
        self._last: tuple[np.ndarray, np.ndarray] | None = None  # the last cycle's features and positions
        self._next_ns = 0.0  # no sample of the next cycle before this
        if p.initial_features is not None:
            initial = self._table({"values": p.initial_features})
            if initial is None:
                raise ValueError(
                    f"{self.name}: initial_features must be {len(self.names)} finite values "
                    f"({', '.join(self.names)}), speed factors > 0 and ranges >= 0"
                )
            self._play(initial, round(p.start_time_s * 1e9))

    def _table(self, data: dict) -> np.ndarray | None:
        """The features of a Vector payload as (joints, per joint), or None when they do not fit."""
        table = np.asarray(data["values"], dtype=float)
        if table.shape != (len(self.names),) or data.get("name", self.names) != self.names:
            return None
        table = table.reshape(len(self.joints), -1)
        fits = np.all(np.isfinite(table)) and np.all(table[:, -2] > 0) and np.all(table[:, -1] >= 0)
        return table if fits else None

    def _spacing_ns(self, features: np.ndarray) -> float:
        """The sample period of a cycle of ``features``: its period, that of the widest joint's speed factor."""
        speed = features[np.argmax(features[:, -1]), -2]
        return self.params.normal_period_s / speed / self.model.cycle_samples * 1e9

    def on_sample(self, port: str, sample: Sample) -> None:
        if port == "clock":
            return
        features = self._table(sample.data)
        if features is None:
            self.count("refused_features")
            return
        self._play(features, max(sample.time_ns + self._spacing_ns(features), self._next_ns))

    def _play(self, features: np.ndarray, start_ns: float) -> None:
        """Emit the cycle of ``features`` from ``start_ns`` on, generating it unless it is the last one's."""
        if self._last is not None and np.array_equal(features, self._last[0]):
            positions = self._last[1]
            self.count("repeated")
        else:
            positions = self.model.generate(features, self.centres, features[:, -1])
            self._last = (features, positions)
            self.count("generated")
        spacing_ns = self._spacing_ns(features)
        times = [round(start_ns + k * spacing_ns) for k in range(len(positions))]
        self.emit("generated", {"values": features.reshape(-1).tolist(), "name": self.names}, times[0])
        for time_ns, position in zip(times, positions.tolist()):
            self.emit("target", {"name": self.joints, "position": position}, time_ns)
        self._next_ns = times[-1] + spacing_ns
