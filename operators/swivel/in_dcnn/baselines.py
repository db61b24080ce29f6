"""The baselines IN-DCNN is compared with (Su et al., Table I): the paper's DCNN learning online, a DCNN trained
again from scratch at IN-DCNN's triggers, and the FFNN, CFNN and LSTM regressors; and two not in the paper: the
last measured angle (:class:`PreviousAngle`), a stream's first baseline, and our guarded update less its trigger
and guard (:class:`RLSHeadCNN`). Each is a
:class:`operators.swivel.in_dcnn.network.SwivelModel`, with its verbs (``learn_many``, ``predict_one``,
``update``); only :class:`DCNN` and :class:`RetrainedDCNN` learn from the stream. The CNN that never updates,
the reference of every update, is the method's :class:`operators.swivel.in_dcnn.network.NoUpdateCNN`.
"""

from __future__ import annotations

from collections import deque

import numpy as np
import torch
from torch import nn

from operators.swivel.in_dcnn.guarded import rls_step
from operators.swivel.in_dcnn.method import INDCNN
from operators.swivel.in_dcnn.network import NoUpdateCNN, Squeezed, SwivelModel, seeded
from operators.swivel.in_dcnn_settings import DEFAULTS


class DCNN(NoUpdateCNN):
    """The DCNN of Su et al. as the paper defines its online learning (Fig. 5, eq. 8): the same network, every one
    of its parameters updated by a gradient step on the squared error of each measured sample, with Adam at the
    paper's rate (``lr``, 0.001) and dropout as in training. Batch normalisation cannot take a batch of one: it
    keeps the training set's statistics (its scale and shift, parameters, learn). Predictions go through torch's
    modules, since the weights change at every sample.

    Parameters are :class:`NoUpdateCNN`'s.

    >>> rng = np.random.default_rng(0)
    >>> X = rng.uniform(-1, 1, (300, 6)); y = 0.3 * X[:, 2]
    >>> model = DCNN(epochs=3)
    >>> model.learn_many(X[:200], y[:200])
    >>> before = abs(model.predict_one(X[200]) - y[200] - 0.5)
    >>> all(model.update(x, t + 0.5) for x, t in zip(X[200:], y[200:]))
    True
    >>> bool(abs(model.predict_one(X[200]) - y[200] - 0.5) < before)
    True

    References
    ----------
    Su et al., "An Incremental Learning Framework for Human-like Redundancy Optimization of Anthropomorphic
    Manipulators", IEEE: Fig. 5, eq. 8 (DCNN-based online learning), Table I (DCNN).
    """

    def _net_changed(self) -> None:
        self.optimizer = None

    def predict_one(self, pose) -> float:
        return SwivelModel.predict_one(self, pose)

    def update(self, pose, measured_swivel: float) -> bool:
        if self.optimizer is None:
            seeded(self.seed + 1)
            self.optimizer = torch.optim.Adam(self.net.parameters(), lr=self.lr)
        self.net.train()
        for module in self.net.modules():
            if isinstance(module, nn.BatchNorm2d):
                module.eval()
        target = torch.tensor([(measured_swivel - self.y_mean) / self.y_std], dtype=torch.float32)
        self.optimizer.zero_grad()
        nn.functional.mse_loss(self.net(self._input_one(np.asarray(pose, dtype=np.float64))), target).backward()
        self.optimizer.step()
        self.net.eval()
        return True


class RLSHeadCNN(NoUpdateCNN):
    """Our guarded update less its trigger and its guard: the FC layer of the trained CNN learns every measured
    sample by recursive least squares from its trained weights (prior precision ``prior``, as the guarded update's
    challenger does from its start) and is always served. What the guarded update owes to updating at all,
    apart from when it updates and whether it serves the result.

    Parameters are :class:`NoUpdateCNN`'s, and ``prior`` (:class:`~operators.swivel.in_dcnn.guarded.GuardedHead`'s).

    A constant offset of the target, learnt from the stream (every update changes the layer served):

    >>> rng = np.random.default_rng(1)
    >>> poses = rng.uniform(-1, 1, (400, 6))
    >>> model = RLSHeadCNN(epochs=3)
    >>> model.learn_many(poses[:200], 0.3 * poses[:200, 2])
    >>> sum(model.update(pose, 0.3 * pose[2] + 0.5) for pose in poses[200:])
    200
    >>> round(float(model.predict_one(poses[0]) - 0.3 * poses[0, 2]), 1)
    0.5
    """

    def __init__(self, prior: float = DEFAULTS.prior, **network):
        if prior <= 0:
            raise ValueError(f"prior must be > 0, not {prior}")
        super().__init__(**network)
        self.prior = prior

    def _net_changed(self) -> None:
        super()._net_changed()
        third, third_bias = self._layers[2]
        self.weights = np.r_[third[0], third_bias].astype(np.float64)
        self.P = np.eye(len(self.weights)) / self.prior

    def predict_one(self, pose) -> float:
        return float(self.weights @ np.r_[self._hidden(pose), 1.0]) * self.y_std + self.y_mean

    def update(self, pose, measured_swivel: float) -> bool:
        features = np.r_[self._hidden(pose), 1.0]
        error = self.weights @ features - (measured_swivel - self.y_mean) / self.y_std
        self.P = rls_step(self.weights, self.P, features, error)
        return True


class PreviousAngle:
    """The first baseline of a stream: each swivel angle predicted as the last measured one (persistence), the
    pose not looked at. In the prequential protocol of :func:`~operators.swivel.in_dcnn.evaluation.evaluate` every
    model is told each sample's measured angle before the next is predicted, so this uses no more than they do; it
    needs the angle measured up to the sample before, where the other models predict from the hand pose alone
    (what a robot needs once the human's elbow is not measured). The first prediction is the training set's last
    angle. Its verbs are :class:`~operators.swivel.in_dcnn.network.SwivelModel`'s; ``seed`` is taken and unused.

    >>> model = PreviousAngle(seed=0)
    >>> model.learn_many(np.zeros((3, 6)), np.array([0.1, 0.2, 0.3]))
    >>> model.predict_one(np.zeros(6)), model.update(np.zeros(6), 0.5), model.predict_one(np.zeros(6))
    (0.3, False, 0.5)
    """

    def __init__(self, *, seed: int = 0):
        self.seed, self.last = seed, None

    def learn_many(self, X, y) -> None:
        self.last = float(np.asarray(y, dtype=np.float64)[-1])

    def predict_one(self, pose) -> float:
        if self.last is None:
            raise RuntimeError("PreviousAngle has no angle yet: call learn_many first")
        return self.last

    def update(self, pose, measured_swivel: float) -> bool:
        """Keep ``measured_swivel`` for the next prediction; False: nothing is learnt."""
        self.last = float(measured_swivel)
        return False


class RetrainedDCNN(INDCNN):
    """Not the paper's DCNN (that is :class:`DCNN`): at each point where :class:`INDCNN` (``update="paper"``) would
    update, the whole network is trained again from scratch, on everything seen so far (the training set and every
    measured sample of the stream). The normalisation keeps the training set's statistics.

    Parameters are :class:`INDCNN`'s (the trigger points); ``epochs`` is that of every retraining.

    >>> rng = np.random.default_rng(0)
    >>> X = rng.uniform(-1, 1, (300, 6)); y = 0.3 * X[:, 2]
    >>> model = RetrainedDCNN(zeta=20, epochs=3)
    >>> model.learn_many(X[:200], y[:200])
    >>> sum(model.update(x, t + 0.5) for x, t in zip(X[200:], y[200:])) > 0
    True

    References
    ----------
    Su et al., "An Incremental Learning Framework for Human-like Redundancy Optimization of Anthropomorphic
    Manipulators", IEEE: Table I (DCNN), here retrained rather than learning online.
    """

    def learn_many(self, X, y) -> None:
        super().learn_many(X, y)
        self.seen = [(np.asarray(pose, float), float(angle)) for pose, angle in zip(X, y)]

    def query(self, pose, measured_swivel: float, predicted: float | None = None):
        self.seen.append((np.asarray(pose, float), measured_swivel))
        return None if super().query(pose, measured_swivel, predicted) is None else self._training_set(self.seen)

    def retrain(self, X, y) -> dict[str, torch.Tensor]:
        """A whole new network's state dict, trained from scratch on (X, y)."""
        seeded(self.seed + self.updates + 1)
        net = self._network()
        self._train(net, X, y)
        return net.state_dict()


class FFNN(SwivelModel):
    """The feed-forward baseline of Su et al.'s Table I: the normalised 6-D pose, one hidden layer of ``hidden``
    tanh units (the paper's 20), a linear output. Adam replaces MATLAB's Levenberg-Marquardt training.

    Parameters
    ----------
    hidden
        Hidden units.
    epochs, batch_size, lr, seed
        As :class:`NoUpdateCNN`'s.

    >>> rng = np.random.default_rng(0)
    >>> X = rng.uniform(-1, 1, (200, 6)); y = 0.3 * X[:, 2]
    >>> model = FFNN(epochs=20); model.learn_many(X, y)
    >>> bool(abs(model.predict_one(X[0]) - y[0]) < 0.1)
    True

    References
    ----------
    Su et al., "An Incremental Learning Framework for Human-like Redundancy Optimization of Anthropomorphic
    Manipulators", IEEE: Sec. IV, Table I (FFNN, 20 hidden neurons).
    """

    def __init__(self, hidden: int = 20, epochs: int = 100, batch_size: int = 32, lr: float = 1e-2, seed: int = 0):
        super().__init__(epochs=epochs, batch_size=batch_size, lr=lr, seed=seed)
        self.hidden = hidden

    def _network(self) -> nn.Module:
        return Squeezed(nn.Sequential(nn.Linear(6, self.hidden), nn.Tanh(), nn.Linear(self.hidden, 1)))


class _Cascade(nn.Module):
    def __init__(self, hidden: int):
        super().__init__()
        self.hidden = nn.Sequential(nn.Linear(6, hidden), nn.Tanh())
        self.out = nn.Linear(hidden + 6, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.out(torch.cat([self.hidden(x), x], dim=-1)).squeeze(-1)


class CFNN(FFNN):
    """The cascade-forward baseline of Su et al.'s Table I: :class:`FFNN` whose output layer takes the input
    directly as well as the hidden layer (MATLAB's ``cascadeforwardnet``). Parameters are :class:`FFNN`'s.

    >>> rng = np.random.default_rng(0)
    >>> X = rng.uniform(-1, 1, (200, 6)); y = 0.3 * X[:, 2]
    >>> model = CFNN(epochs=20); model.learn_many(X, y)
    >>> bool(abs(model.predict_one(X[0]) - y[0]) < 0.1)
    True

    References
    ----------
    Su et al., "An Incremental Learning Framework for Human-like Redundancy Optimization of Anthropomorphic
    Manipulators", IEEE: Table I (CFNN).
    """

    def _network(self) -> nn.Module:
        return _Cascade(self.hidden)


class _LastStep(nn.Module):
    def __init__(self, units: int, dropout: float):
        super().__init__()
        self.lstm = nn.LSTM(6, units, batch_first=True)
        self.out = nn.Sequential(nn.Dropout(dropout), nn.Linear(units, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.out(self.lstm(x)[0][:, -1]).squeeze(-1)


def _windows(poses: torch.Tensor, window: int) -> torch.Tensor:
    """For each pose, it and the ``window - 1`` before it (the first pose repeated before the start)."""
    index = np.arange(len(poses))[:, None] - np.arange(window - 1, -1, -1)[None, :]
    return poses[np.maximum(index, 0)]


class LSTMRegressor(SwivelModel):
    """The LSTM baseline of Su et al.'s Table I: an LSTM layer of 150 units over the last ``window`` normalised
    poses, dropout 0.3 and a linear output. The paper does not say what sequence the LSTM sees; a short window of
    consecutive poses (default 10, a third of a second at 30 Hz) gives it the motion without a long memory. In
    :meth:`learn_many` the rows of ``X`` are consecutive samples; :meth:`predict_one` keeps the poses it has
    seen, and before ``window`` of them repeats the first.

    Parameters
    ----------
    window
        Poses per input sequence.
    units
        LSTM units.
    epochs, batch_size, lr, seed
        As :class:`NoUpdateCNN`'s; the defaults are the paper's batch of 50 and rate of 0.01.

    >>> rng = np.random.default_rng(0)
    >>> X = rng.uniform(-1, 1, (100, 6)); y = 0.3 * X[:, 2]
    >>> model = LSTMRegressor(units=16, epochs=2); model.learn_many(X, y)
    >>> isinstance(model.predict_one(X[0]), float)
    True

    References
    ----------
    Su et al., "An Incremental Learning Framework for Human-like Redundancy Optimization of Anthropomorphic
    Manipulators", IEEE: Sec. IV (LSTM of 150 neurons, dropout 0.3, Adam, rate 0.01, batch 50), Table I.
    """

    def __init__(
        self,
        window: int = 10,
        units: int = 150,
        epochs: int = 10,
        batch_size: int = 50,
        lr: float = 1e-2,
        seed: int = 0,
    ):
        super().__init__(epochs=epochs, batch_size=batch_size, lr=lr, seed=seed)
        self.window, self.units = window, units
        self.history: deque = deque(maxlen=window)

    def _network(self) -> nn.Module:
        return _LastStep(self.units, 0.3)

    def _inputs(self, poses: np.ndarray) -> torch.Tensor:
        return _windows(super()._inputs(poses), self.window)

    def _input_one(self, pose: np.ndarray) -> torch.Tensor:
        self.history.append(pose)
        return self._inputs(np.array(self.history))[-1:]
