"""IN-DCNN, the method: the elbow swivel angle of a human-like arm from the 6-D hand pose, by a CNN whose fully
connected layer learns incrementally from the stream (Su et al.), under the paper's update rule or under ours
(:class:`~operators.swivel.in_dcnn.guarded.GuardedHead`).

:class:`INDCNN` is the method. Its parts have modules of their own in this package: the network it starts from,
trained once (:class:`~operators.swivel.in_dcnn.network.NoUpdateCNN`, in :mod:`~operators.swivel.in_dcnn.network`
with what every model of the comparison shares), the query strategy that says when an update is due
(:mod:`~operators.swivel.in_dcnn.query`) and the guarded update (:mod:`~operators.swivel.in_dcnn.guarded`); their
names are importable from here as well. The classes know nothing of flowcore; the ``in_dcnn`` operator
(:mod:`operators.swivel.in_dcnn_op`) adapts :class:`INDCNN` to a stream.
"""

from __future__ import annotations

import copy
import inspect

import numpy as np
import torch

from operators.swivel.in_dcnn.guarded import GuardedHead
from operators.swivel.in_dcnn.network import NoUpdateCNN, Squeezed, SwivelModel, expand, fit, seeded
from operators.swivel.in_dcnn.query import QueryStrategy
from operators.swivel.in_dcnn_settings import DEFAULTS, Update

__all__ = [
    "INDCNN",
    "GuardedHead",
    "NoUpdateCNN",
    "QueryStrategy",
    "Squeezed",
    "SwivelModel",
    "expand",
    "fit",
    "seeded",
]


def _taken(settings: dict, part) -> dict:
    """The entries of ``settings`` that name parameters of ``part`` (a class), taken out of ``settings``."""
    names = inspect.signature(part).parameters
    return {name: settings.pop(name) for name in list(settings) if name in names}


class INDCNN(NoUpdateCNN):
    """The incremental DCNN of Su et al.: the convolutions and batch norm stay as trained and only the fully
    connected (FC) layer learns from the stream, by one of two rules (``update``).

    ``update="paper"``, the paper's: when eq. 13's query strategy says so, the FC layer is trained again, on the hard
    samples stored since the last update (or, with a detector as ``trigger``, on the samples after its detection).
    The three steps of such an update are apart, so that a caller can train beside a stream: :meth:`query` takes
    each measured sample and returns the training set when an update is due; :meth:`retrain` trains a copy of the
    FC layer on it and returns its weights, touching nothing of the model (it may run on another thread while
    :meth:`predict_one` goes on with the old weights); :meth:`install` puts them in. :meth:`update` does the three
    in a row. The FC layer is trained from its current weights (incremental: what it knew is its start), on the
    frozen features of the training set, with Adam and dropout as in training; or, with ``incremental_loss``, set
    to the exact minimiser of our reading of eqs. 9-11 (``prior / 2 |w - w_t|^2`` plus the squared error, the
    closed form eq. 12 asks for); and with ``subset_dropout`` each Adam step changes each weight only with the
    probability of its subset (eqs. 14-16): the FC weights are split by their squares at the tertiles (eq. 15's
    thresholds eta_1, eta_2, which the paper does not give) into small, middle and large, and
    ``subset_dropout = (p_1, p_2, p_3)`` are those subsets' probabilities (the paper gives none either; it says the
    new knowledge goes to the idle, small weights, so p_1 should be the largest).

    ``update="guarded"``, ours: the FC layer is a :class:`GuardedHead`. Each measured sample scores the pool of
    layers and teaches the challenger (in :meth:`query`, synchronously: a few microseconds); a drift detected by
    the query strategy starts a challenger, which is served only when it predicts better than the served layer on
    samples it had not learnt; an earlier layer is served again when the stream's recent samples say so. No
    training set is ever returned and nothing runs on another thread.

    Parameters
    ----------
    update
        ``"paper"`` or ``"guarded"``.
    fc_epochs
        ``update="paper"``: passes over the training set when the FC layer is retrained with Adam.
    incremental_loss
        ``update="paper"``: the FC layer minimises eq. 11 in closed form (eq. 12) instead of Adam's passes.
    subset_dropout
        ``update="paper"`` with Adam: the probabilities ``(p_1, p_2, p_3)`` that a step changes a weight of the
        small, middle and large third (eqs. 14-16); None: every weight every step.
    settings
        Keywords, each passed to the part it names, whose defaults are that part's own (all of them written once,
        in :data:`operators.swivel.in_dcnn_settings.DEFAULTS`): ``trigger``, ``xi``,
        ``zeta``, ``quantile`` and ``drift_window`` to the query strategy (:class:`QueryStrategy`); ``prior``,
        ``span``, ``margin``, ``min_samples``, ``max_samples``, ``pool_size`` and ``challenger`` to the guarded update
        (:class:`GuardedHead`; ``prior`` is also ``incremental_loss``'s); ``expansion``, ``epochs``,
        ``batch_size``, ``lr`` and ``seed`` to the network (:class:`NoUpdateCNN`).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> X = rng.uniform(-1, 1, (300, 6)); y = 0.3 * X[:, 2]
    >>> model = INDCNN(zeta=20, epochs=5, fc_epochs=5)
    >>> model.learn_many(X[:200], y[:200])
    >>> updates = sum(model.update(x, t + 0.5) for x, t in zip(X[200:], y[200:]))
    >>> updates > 0, model.updates == updates
    (True, True)
    >>> guarded = INDCNN(update="guarded", trigger="page_hinkley", epochs=5)
    >>> guarded.learn_many(X[:200], y[:200])
    >>> sum(guarded.update(x, t + 0.5) for x, t in zip(X[200:], y[200:])) > 0
    True

    References
    ----------
    Su et al., "An Incremental Learning Framework for Human-like Redundancy Optimization of Anthropomorphic
    Manipulators", IEEE: Sec. III-B, eqs. 9-16, Fig. 6; Table I.
    """

    def __init__(
        self,
        update: Update = DEFAULTS.update,
        fc_epochs: int = DEFAULTS.fc_epochs,
        incremental_loss: bool = DEFAULTS.incremental_loss,
        subset_dropout: tuple[float, float, float] | None = DEFAULTS.subset_dropout,
        **settings,
    ):
        if update not in ("paper", "guarded"):
            raise ValueError(f"update must be 'paper' or 'guarded', not {update!r}")
        if fc_epochs < 1:
            raise ValueError(f"fc_epochs must be >= 1, not {fc_epochs}")
        if subset_dropout is not None and (len(subset_dropout) != 3 or not all(0 <= p <= 1 for p in subset_dropout)):
            raise ValueError(f"subset_dropout must be three probabilities in [0, 1] or None, not {subset_dropout}")
        self.strategy = QueryStrategy(**_taken(settings, QueryStrategy))
        self.guard_params = _taken(settings, GuardedHead)
        self.prior = GuardedHead(
            [0.0], **self.guard_params
        ).prior  # refuses bad values now, not at the first learn_many
        network = _taken(settings, NoUpdateCNN)
        if settings:
            raise TypeError(
                f"{type(self).__name__} takes no setting {', '.join(sorted(settings))}: the settings are those of "
                "QueryStrategy, GuardedHead and NoUpdateCNN"
            )
        super().__init__(**network)
        self.rule, self.fc_epochs, self.incremental_loss = update, fc_epochs, incremental_loss
        self.subset_dropout = subset_dropout
        self.guard: GuardedHead | None = None
        self.event: str | None = None
        """``update="guarded"``: what the last :meth:`query` did to the FC layer (:meth:`GuardedHead.learn`)."""
        self.updates = 0

    def _net_changed(self) -> None:
        super()._net_changed()
        if self.rule == "guarded":
            third, third_bias = self._layers[2]
            self.guard = GuardedHead(np.r_[third[0], third_bias], **self.guard_params)

    def predict_one(self, pose) -> float:
        if self.rule == "paper":
            return super().predict_one(pose)
        return self.guard.predict(np.r_[self._hidden(pose), 1.0]) * self.y_std + self.y_mean

    def query(self, pose, measured_swivel: float, predicted: float | None = None):
        """Take a measured sample (``predicted``: the model's prediction for ``pose``, if already made); return
        the training set ``(X, y)`` when an update is due, else None (always, with ``update="guarded"``)."""
        if predicted is None:
            predicted = self.predict_one(pose)
        if self.rule == "guarded":
            self.event = self.guard.learn(np.r_[self._hidden(pose), 1.0], (measured_swivel - self.y_mean) / self.y_std)
            self.strategy.observe(predicted - measured_swivel, None)
            if self.strategy.detected:
                self.guard.challenge()
            return None
        samples = self.strategy.observe(predicted - measured_swivel, (np.asarray(pose, float), measured_swivel))
        return None if samples is None else self._training_set(samples)

    def _training_set(self, samples: list) -> tuple[np.ndarray, np.ndarray]:
        return np.array([pose for pose, _ in samples]), np.array([angle for _, angle in samples])

    def retrain(self, X, y) -> dict[str, torch.Tensor]:
        """New weights of the FC layer (the ``head.1.*`` entries of the network's state dict) trained on (X, y);
        the model itself is not changed."""
        with torch.no_grad():
            features = self.net.features(self._inputs(X))
        head = copy.deepcopy(self.net.head)
        layer = head[1]
        targets = torch.as_tensor((np.asarray(y) - self.y_mean) / self.y_std, dtype=torch.float32)
        if self.incremental_loss:
            design = np.c_[features.double().numpy(), np.ones(len(features))]
            start = np.r_[layer.weight.detach().double().numpy()[0], layer.bias.detach().double().numpy()]
            change = np.linalg.solve(
                design.T @ design + self.prior * np.eye(len(start)),
                design.T @ (targets.double().numpy() - design @ start),
            )
            with torch.no_grad():
                layer.weight.copy_(torch.as_tensor(start[:-1] + change[:-1])[None])
                layer.bias.copy_(torch.as_tensor(start[-1:] + change[-1:]))
        else:
            masked = None
            if self.subset_dropout is not None:
                squares = layer.weight.detach()[0] ** 2
                eta_1, eta_2 = torch.quantile(squares, torch.tensor([1 / 3, 2 / 3]))
                subset = (squares >= eta_1).long() + (squares >= eta_2).long()  # eq. 15: W_1, W_2, W_3
                masked = (layer.weight, torch.tensor(self.subset_dropout, dtype=torch.float32)[subset][None])
            fit(
                Squeezed(head),
                features,
                targets,
                epochs=self.fc_epochs,
                batch_size=self.batch_size,
                lr=self.lr,
                seed=self.seed + self.updates + 1,
                masked=masked,
            )
        return {f"head.{name}": value.detach().clone() for name, value in head.state_dict().items()}

    def install(self, weights: dict[str, torch.Tensor]) -> None:
        """Put weights from :meth:`retrain` into the network."""
        self.net.load_state_dict(weights, strict=False)
        self.net.eval()
        self._net_changed()
        self.updates += 1

    def update(self, pose, measured_swivel: float) -> bool:
        """:meth:`query`, and when an update is due, :meth:`retrain` and :meth:`install` at once; True when the
        layer that predicts changed."""
        training_set = self.query(pose, measured_swivel)
        if self.rule == "guarded":
            changed = self.event in ("took_over", "returned")
            self.updates += changed
            return changed
        if training_set is not None:
            self.install(self.retrain(*training_set))
        return training_set is not None
