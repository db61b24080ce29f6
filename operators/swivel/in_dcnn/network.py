"""The network IN-DCNN starts from, trained once and never updated (:class:`NoUpdateCNN`), and what every model of
Su et al.'s comparison shares (:class:`SwivelModel`), with the river-like verbs: ``learn_many(X, y)`` trains a model
on a batch of hand poses ``X`` (n x 6: ``[x, y, z, theta_x, theta_y, theta_z]``, m and rad) and swivel angles ``y``
(rad), ``predict_one(pose)`` gives one swivel angle, and ``update(pose, measured_swivel)`` tells it the measured angle
of a pose it has predicted. Beside them the pieces of their training: eq. 1's expansion of a pose (:func:`expand`),
the one seeding (:func:`seeded`), Adam in mini-batches (:func:`fit`) and :class:`Squeezed`.
"""

from __future__ import annotations

import copy

import numpy as np
import torch
from torch import nn

from flowcore import InputError
from operators.swivel.in_dcnn_settings import DEFAULTS, Expansion
from operators.weights_file import load_weights, save_weights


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

    Examples
    --------
    A linear regressor of the pose: its network and nothing else.

    >>> class Linear(SwivelModel):
    ...     def _network(self):
    ...         return Squeezed(nn.Linear(6, 1))
    >>> rng = np.random.default_rng(0)
    >>> X = rng.uniform(-1, 1, (200, 6)); y = 0.3 * X[:, 2] - 0.2 * X[:, 3]
    >>> model = Linear(epochs=100, batch_size=32, lr=1e-2, seed=0)
    >>> model.learn_many(X, y)
    >>> bool(abs(model.predict_one(X[0]) - y[0]) < 0.01), model.update(X[0], y[0])
    (True, False)

    References
    ----------
    The verbs are river's (``learn_many``, ``predict_one``); M. Montiel et al., "River: machine learning for
    streaming data in Python", JMLR 22, 2021.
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
    whose predictions for a batch of n inputs are n numbers, as the squared error against n targets wants.

    >>> Squeezed(nn.Linear(6, 1))(torch.zeros(4, 6)).shape
    torch.Size([4])
    """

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
        self,
        expansion: Expansion = DEFAULTS.expansion,
        epochs: int = DEFAULTS.epochs,
        batch_size: int = DEFAULTS.batch_size,
        lr: float = DEFAULTS.lr,
        seed: int = DEFAULTS.seed,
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
        state = load_weights(path, "INDCNN.save", ("expansion", "net", *self._STATS))
        if state["expansion"] != self.expansion:
            raise InputError(
                f"{path}: trained with expansion {state['expansion']!r}, and this model's is {self.expansion!r}; give "
                f"weights trained with it, or set expansion: {state['expansion']}"
            )
        for name in self._STATS:
            value = state[name].numpy().astype(np.float64)
            setattr(self, name, float(value) if value.ndim == 0 else value)
        self.net = self._network()
        self.net.load_state_dict(state["net"])
        self.net.eval()
        self._net_changed()
