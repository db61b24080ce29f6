"""IN-DCNN, the method: the elbow swivel angle of a human-like arm from the 6-D hand pose, by a CNN whose fully
connected layer learns incrementally from the stream (Su et al.), under the paper's update rule or under ours
(:class:`GuardedHead`).

:class:`INDCNN` is the method; :class:`NoUpdateCNN` is the same network trained once and never updated, the
start of every update; :class:`QueryStrategy` says when an update is due. :class:`SwivelModel` is what every
model of the comparison shares (the baselines, :mod:`operators.swivel.in_dcnn.baselines`, build on it), with the
river-like verbs: ``learn_many(X, y)`` trains it on a batch of hand poses ``X`` (n x 6: ``[x, y, z, theta_x,
theta_y, theta_z]``, m and rad) and swivel angles ``y`` (rad), ``predict_one(pose)`` gives one swivel angle, and
``update(pose, measured_swivel)`` tells it the measured angle of a pose it has predicted. The classes know nothing
of flowcore; the ``in_dcnn`` operator (:mod:`operators.swivel.in_dcnn_op`) adapts :class:`INDCNN` to a stream.
"""

from __future__ import annotations

import copy
import inspect

import numpy as np
import torch
from river import drift, stats
from torch import nn

from operators.swivel.in_dcnn_settings import Expansion, Trigger, Update
from operators.weights_file import save_weights


def seeded(seed: int) -> torch.Generator:
    """Make the training that follows reproducible, bit for bit, and return a generator for its shuffling.

    This is the one place where the models seed: it seeds torch's global generator (dropout masks, initial
    weights) and numpy's, and sets torch to one intra-op thread, since a reduction split over threads sums in an
    order that changes from run to run. The small networks here gain nothing from more threads. Both settings are
    process-wide: a training thread is the only user of torch's global generator while it trains (predictions run
    in eval mode and draw nothing).

    >>> a = torch.randn(3, generator=seeded(7)); b = torch.randn(3, generator=seeded(7))
    >>> bool(torch.equal(a, b)), torch.get_num_threads()
    (True, 1)
    """
    torch.set_num_threads(1)
    torch.manual_seed(seed)
    np.random.seed(seed % 2**32)
    return torch.Generator().manual_seed(seed)


def fit(
    module: nn.Module,
    inputs: torch.Tensor,
    targets: torch.Tensor,
    *,
    epochs: int,
    batch_size: int,
    lr: float,
    seed: int,
    masked: tuple[torch.Tensor, torch.Tensor] | None = None,
) -> None:
    """Train ``module`` in place on (inputs, targets) with Adam and the squared error, in shuffled mini-batches.

    A last batch of one sample is skipped: batch normalisation cannot take it. ``masked``, a parameter of
    ``module`` and the probability of each of its elements, keeps each step's increment of that parameter only where
    a Bernoulli draw of that probability says so (Su et al., eq. 16: ``W + Delta W * M``).
    """
    generator = seeded(seed)
    optimizer = torch.optim.Adam(module.parameters(), lr=lr)
    module.train()
    for _ in range(epochs):
        order = torch.randperm(len(inputs), generator=generator)
        for batch in order.split(batch_size):
            if len(batch) < 2:
                continue
            optimizer.zero_grad()
            nn.functional.mse_loss(module(inputs[batch]), targets[batch]).backward()
            before = None if masked is None else masked[0].detach().clone()
            optimizer.step()
            if masked is not None:
                with torch.no_grad():
                    keep = torch.bernoulli(masked[1], generator=generator)
                    masked[0].copy_(before + (masked[0] - before) * keep)
    module.eval()


def expand(
    poses: np.ndarray, expansion: Expansion = "sample", mean: np.ndarray | None = None, std: np.ndarray | None = None
) -> np.ndarray:
    """The 6 x 3 matrix ``[x; x - mean; (x - mean) / std]`` of each 6-D pose (Su et al., eq. 1).

    The paper calls the mean and standard deviation those "of x" without saying over what. ``expansion="sample"``
    (the literal reading, and the default) takes them over the six components of each pose: the matrix then
    depends on that pose alone, so a prediction needs no history, and its second and third columns carry the
    pose's shape apart from its offset and scale. ``expansion="training"`` takes them per component over the
    training set (``mean`` and ``std``, each of six); after the per-element normalisation of
    :class:`NoUpdateCNN` the three columns are then the same standardised pose, which is why it is not the default.

    >>> expand(np.array([[1.0, 2, 3, 4, 5, 6]])).shape
    (1, 6, 3)
    """
    poses = np.asarray(poses, dtype=np.float64)
    if expansion == "sample":
        mean, std = poses.mean(axis=1, keepdims=True), poses.std(axis=1, keepdims=True)
    centred = poses - mean
    return np.stack([poses, centred, centred / np.maximum(std, 1e-12)], axis=-1)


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
        trigger: Trigger = "paper",
        xi: float = 0.4,
        zeta: int = 500,
        quantile: float = 0.99,
        drift_window: int = 150,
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


class GuardedHead:
    """A linear output layer over fixed features, recalibrated online under a guard, with a pool of earlier layers
    to return to: the update rule of ``INDCNN(update="guarded")``.

    Every layer of the pool (weights over the features with a constant 1 last) is scored prequentially: each sample
    is predicted by every layer before any learns from it, and a layer's score is the exponentially weighted mean
    of its squared errors over about ``span`` samples. The layer served is replaced by the best scorer of the pool
    only when that one scores below ``1 - margin`` times the served one, so when an earlier concept comes back, its
    layer does within a few samples.

    :meth:`challenge` (called when a drift is detected) starts a challenger from the served layer. It learns each
    sample after it has predicted it, by recursive least squares from its start ``w0`` with prior precision
    ``prior``: after n samples it is the exact minimiser of ``prior / 2 |w - w0|^2 + 1/2 sum (phi_i w - psi_i)^2``,
    our reading of Su et al.'s incremental loss (eqs. 9-11: a preservation term on the change of the parameters
    plus the squared error on the new samples) solved as eq. 12 asks, ``dL/dw = 0``, for the FC layer. It joins the
    pool and is served once it has learnt ``min_samples`` samples and its squared errors since it started sum to
    less than ``1 - margin`` times those of the layers served meanwhile, on samples it had not yet learnt when it
    predicted them (held back: test, then train); it then goes on learning, served or not, until the next
    challenge. A challenger not served after ``max_samples`` is dropped:
    a false alarm costs arithmetic, never accuracy. When the pool is full the layer served least recently leaves it
    (never the first, the trained one).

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

    Examples
    --------
    Features ``[u, 1]``; the target is ``u`` and then ``1 - u``: the challenger takes over, then the trained layer
    comes back with the old concept.

    >>> rng = np.random.default_rng(0)
    >>> head = GuardedHead(np.array([1.0, 0.0]))
    >>> events = []
    >>> for i, u in enumerate(rng.uniform(-1, 1, 600)):
    ...     if i == 200:
    ...         head.challenge()
    ...     events.append(head.learn(np.array([u, 1.0]), 1 - u if 200 <= i < 400 else u))
    >>> [(i, event) for i, event in enumerate(events) if event]
    [(219, 'took_over'), (401, 'returned')]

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
        prior: float = 1.0,
        span: int = 5,
        margin: float = 0.1,
        min_samples: int = 20,
        max_samples: int = 400,
        pool_size: int = 8,
    ):
        if (
            prior <= 0
            or span < 1
            or not 0 <= margin < 1
            or min_samples < 1
            or max_samples < min_samples
            or pool_size < 2
        ):
            raise ValueError(
                f"prior must be > 0, span >= 1, margin in [0, 1), 1 <= min_samples <= max_samples and "
                f"pool_size >= 2 (got {prior}, {span}, {margin}, {min_samples}, {max_samples}, "
                f"{pool_size})"
            )
        self.prior, self.alpha, self.margin = prior, 2.0 / (span + 1), margin
        self.min_samples, self.max_samples, self.pool_size = min_samples, max_samples, pool_size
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
        gain = P @ features / (1.0 + features @ P @ features)
        weights -= gain * error  # recursive least squares: the minimiser of the loss over the samples so far
        learning["P"] = P - np.outer(gain, features @ P)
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


class SwivelModel:
    """What every model of the comparison shares: normalisation by the training set's statistics, seeded
    training, one prediction at a time, and no learning from the stream (:meth:`update` returns False). A subclass
    gives its network (:meth:`_network`) and its input from raw poses (:meth:`_encode`); one that learns from the
    stream overrides :meth:`update`.

    Parameters
    ----------
    epochs, batch_size, lr, seed
        Passes over the training set, samples per Adam step, Adam's learning rate, and the seed of the initial
        weights, the shuffling and dropout (:func:`seeded`).
    """

    def __init__(self, *, epochs: int, batch_size: int, lr: float, seed: int):
        if epochs < 1 or batch_size < 2 or lr <= 0:
            raise ValueError(f"epochs must be >= 1, batch_size >= 2 and lr > 0 (got {epochs}, {batch_size}, {lr})")
        self.epochs, self.batch_size, self.lr, self.seed = epochs, batch_size, lr, seed
        self.net: nn.Module | None = None

    def _network(self) -> nn.Module:
        raise NotImplementedError

    def _encode(self, poses: np.ndarray) -> np.ndarray:
        return poses

    def _inputs(self, poses: np.ndarray) -> torch.Tensor:
        features = self._encode(np.asarray(poses, dtype=np.float64))
        return torch.as_tensor((features - self.x_mean) / self.x_std, dtype=torch.float32)

    def learn_many(self, X, y) -> None:
        """Train from scratch on hand poses ``X`` (n x 6) and swivel angles ``y`` (n, rad), seeded by ``seed``:
        inputs and targets are normalised with this set's mean and standard deviation, kept with the weights."""
        X, y = np.asarray(X, dtype=np.float64), np.asarray(y, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != 6 or y.shape != (len(X),):
            raise ValueError(f"X must be n x 6 and y of n, not {X.shape} and {y.shape}")
        self.pose_mean, self.pose_std = X.mean(axis=0), X.std(axis=0)
        features = self._encode(X)
        self.x_mean, self.x_std = features.mean(axis=0), np.maximum(features.std(axis=0), 1e-12)
        self.y_mean, self.y_std = float(y.mean()), float(max(y.std(), 1e-12))
        seeded(self.seed)
        self.net = self._network()
        self._train(self.net, X, y)
        self._net_changed()

    def _train(self, module: nn.Module, X: np.ndarray, y: np.ndarray) -> None:
        targets = torch.as_tensor((np.asarray(y) - self.y_mean) / self.y_std, dtype=torch.float32)
        fit(
            module, self._inputs(X), targets, epochs=self.epochs, batch_size=self.batch_size, lr=self.lr, seed=self.seed
        )

    def _net_changed(self) -> None:
        """Called whenever the network's weights are set or changed (a subclass may prepare its predictions)."""

    def predict_one(self, pose) -> float:
        """The swivel angle (rad) of one 6-D hand pose."""
        if self.net is None:
            raise RuntimeError(f"{type(self).__name__} has not learnt yet: call learn_many first")
        with torch.no_grad():
            return float(self.net(self._input_one(np.asarray(pose, dtype=np.float64)))[0]) * self.y_std + self.y_mean

    def _input_one(self, pose: np.ndarray) -> torch.Tensor:
        return self._inputs(pose[None])

    def update(self, pose, measured_swivel: float) -> bool:
        """Tell the model the measured swivel angle of ``pose``; True when it has learnt from it (never, here)."""
        return False


class Squeezed(nn.Module):
    """``module`` with its output's last axis, of length one, dropped: a network of one output as a regressor,
    whose predictions for a batch of n inputs are n numbers, as the squared error against n targets wants."""

    def __init__(self, module: nn.Module):
        super().__init__()
        self.module = module

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.module(x).squeeze(-1)


class _CNN(nn.Module):
    """The DCNN of Su et al. (Sec. II-C, Fig. 5): two modules of a 2-D convolution with eight 2 x 2 kernels,
    batch normalisation and ReLU over the 6 x 3 input, dropout, one fully connected output."""

    def __init__(self, dropout: float = 0.3):
        super().__init__()
        self.features = nn.Sequential(
            nn.Conv2d(1, 8, 2),
            nn.BatchNorm2d(8),
            nn.ReLU(),
            nn.Conv2d(8, 8, 2),
            nn.BatchNorm2d(8),
            nn.ReLU(),
            nn.Flatten(),
        )
        self.head = nn.Sequential(nn.Dropout(dropout), nn.Linear(8 * 4 * 1, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(x)).squeeze(-1)

    def affine_layers(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """The network in evaluation mode as three affine maps ``(W, b)`` on the flattened 6 x 3 input, a ReLU
        after the first two: each convolution with its batch norm is affine, dropout is the identity. Taken from
        the modules themselves (in float64), by mapping zero and each unit input, so they are what torch computes.
        """
        conv1, conv2 = self.features[0:2], self.features[3:5]
        shapes = [(1, 6, 3), (8, 5, 2), (8 * 4 * 1,)]
        layers = []
        with torch.no_grad():
            for stage, shape in zip((conv1, conv2, self.head[1]), shapes):
                stage = copy.deepcopy(stage).double().eval()
                size = int(np.prod(shape))
                inputs = torch.cat([torch.zeros(1, size), torch.eye(size)]).double().reshape(-1, *shape)
                outputs = stage(inputs).reshape(size + 1, -1).numpy()
                layers.append(((outputs[1:] - outputs[0]).T.copy(), outputs[0].copy()))
        return layers


class NoUpdateCNN(SwivelModel):
    """The DCNN of Su et al., trained once and never updated: the reference an update has to beat.

    The 6-D pose is expanded to 6 x 3 (eq. 1, see :func:`expand`), each of the 18 elements normalised with the
    training set's statistics, and fed to two convolution modules (eight 2 x 2 kernels, batch normalisation,
    ReLU), dropout 0.3 and a fully connected output, the swivel angle (normalised by the training set's). Adam
    with the paper's learning rate of 0.001; the paper's step decay of the rate is left out (a few epochs here).

    Parameters
    ----------
    expansion
        Over what eq. 1's mean and standard deviation are taken: ``"sample"`` or ``"training"`` (:func:`expand`).
    epochs
        Passes over the training set.
    batch_size
        Samples per Adam step.
    lr
        Adam's learning rate.
    seed
        Seeds the initial weights, the shuffling and dropout (:func:`seeded`).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> X = rng.uniform(-1, 1, (200, 6)); y = 0.3 * X[:, 2] - 0.2 * X[:, 3]
    >>> model = NoUpdateCNN(epochs=20)
    >>> model.learn_many(X, y)
    >>> error = np.sqrt(np.mean([(model.predict_one(x) - t) ** 2 for x, t in zip(X, y)]))
    >>> bool(error < y.std())
    True

    References
    ----------
    Su et al., "An Incremental Learning Framework for Human-like Redundancy Optimization of Anthropomorphic
    Manipulators", IEEE: eq. 1 (6 x 3 expansion), Sec. II-C and Fig. 5 (the DCNN), eqs. 2-6.
    """

    def __init__(
        self, expansion: Expansion = "sample", epochs: int = 30, batch_size: int = 32, lr: float = 1e-3, seed: int = 0
    ):
        if expansion not in ("sample", "training"):
            raise ValueError(f"expansion must be 'sample' or 'training', not {expansion!r}")
        super().__init__(epochs=epochs, batch_size=batch_size, lr=lr, seed=seed)
        self.expansion = expansion

    def _network(self) -> nn.Module:
        return _CNN()

    def _encode(self, poses: np.ndarray) -> np.ndarray:
        return expand(poses, self.expansion, self.pose_mean, self.pose_std)

    def _inputs(self, poses: np.ndarray) -> torch.Tensor:
        return super()._inputs(poses)[:, None]  # one channel

    def _net_changed(self) -> None:
        # A prediction through torch's modules is mostly per-call overhead; the same network as three float64
        # matrix products (:meth:`_CNN.affine_layers`, the input normalisation folded into the first) gives the
        # network's prediction for a fraction of it (docs/performance.md has the numbers).
        (first, first_bias), second, third = self.net.affine_layers()
        scale = 1.0 / self.x_std.reshape(-1)
        weights = first * scale
        self._layers = [(weights, first_bias - weights @ self.x_mean.reshape(-1)), second, third]

    def _hidden(self, pose) -> np.ndarray:
        """The input of the FC layer for one pose: the 32 features after the second convolution module."""
        if self.net is None:
            raise RuntimeError(f"{type(self).__name__} has not learnt yet: call learn_many first")
        hidden = self._encode(np.asarray(pose, dtype=np.float64)[None]).reshape(-1)
        (first, first_bias), (second, second_bias), _ = self._layers
        hidden = np.maximum(first @ hidden + first_bias, 0.0)
        return np.maximum(second @ hidden + second_bias, 0.0)

    def predict_one(self, pose) -> float:
        third, third_bias = self._layers[2]
        return float((third @ self._hidden(pose) + third_bias)[0]) * self.y_std + self.y_mean

    _STATS = ("pose_mean", "pose_std", "x_mean", "x_std", "y_mean", "y_std")

    def save(self, path) -> None:
        """Write the network and the training set's statistics to ``path``, the same bytes for the same model.
        Earlier weights there are replaced; any other file is refused (:func:`operators.weights_file.save_weights`)."""
        state = {
            "expansion": self.expansion,
            "net": self.net.state_dict(),
            **{name: torch.as_tensor(getattr(self, name), dtype=torch.float64) for name in self._STATS},
        }
        save_weights(state, path)

    def load(self, path) -> None:
        """Read what :meth:`save` wrote; its ``expansion`` must be this model's."""
        state = torch.load(path, weights_only=True)
        if state["expansion"] != self.expansion:
            raise ValueError(f"expansion is {self.expansion!r} but {path} was trained with {state['expansion']!r}")
        for name in self._STATS:
            value = state[name].numpy().astype(np.float64)
            setattr(self, name, float(value) if value.ndim == 0 else value)
        self.net = self._network()
        self.net.load_state_dict(state["net"])
        self.net.eval()
        self._net_changed()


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
        Keywords, each passed to the part it names, whose defaults are that part's own: ``trigger``, ``xi``,
        ``zeta``, ``quantile`` and ``drift_window`` to the query strategy (:class:`QueryStrategy`); ``prior``,
        ``span``, ``margin``, ``min_samples``, ``max_samples`` and ``pool_size`` to the guarded update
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
        update: Update = "paper",
        fc_epochs: int = 30,
        incremental_loss: bool = False,
        subset_dropout: tuple[float, float, float] | None = None,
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
