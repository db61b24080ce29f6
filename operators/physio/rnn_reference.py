"""Recurrent reference generation: the robot's next exercise cycle from DFT shape factors, speed and range, by the
five-layer LSTM generator of Ashary et al. and the GRU it is compared with in MIRA (Table 2).

:class:`RNNReference` is the method (torch, CPU), with river-like verbs: ``learn_many(features, cycles)`` trains it
on subjects' cycles, ``generate(features, centres, ranges)`` gives one cycle. It knows nothing of flowcore; the
``rnn_reference`` operator (``operators.physio.rnn_reference_op``) adapts it to a stream.

The shipped weights (``operators/physio/weights/rnn_reference_lstm.pt`` and ``rnn_reference_gru.pt``) are
regenerated, byte for byte, with::

    python -m operators.physio.rnn_reference train recordings/physio.mcap operators/physio/weights

(the train subjects 1-10 of both tasks, seed 0), and ``python -m benchmarks.physio_rnn`` gives MIRA's Table 2.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
from torch import nn

from flowcore.errors import RecordingError
from flowcore.files import WriteRefused
from operators.physio.dft_features import DFTFeatures, fundamental_frequency
from operators.physio.rnn_cells import Cell, weights_path
from operators.physio.trials import trials
from operators.swivel.in_dcnn import seeded
from operators.weights_file import check_weights, load_weights, save_weights


def normalised(cycles: np.ndarray) -> np.ndarray:
    """Cycles (..., samples, joints) in units of half their range about their middle, per joint: each joint then
    swings over [-1, 1] (a joint that does not move stays at 0). The shape the network learns, apart from where and
    how wide the motion is."""
    low, high = cycles.min(axis=-2, keepdims=True), cycles.max(axis=-2, keepdims=True)
    half = (high - low) / 2
    return np.divide(cycles - (low + high) / 2, half, out=np.zeros_like(cycles), where=half > 0)


class _Network(nn.Module):
    """The paper's generator: the inputs, held over the cycle's samples, through stacked recurrent layers, then
    dense layers at every sample (Ashary et al. Fig. 5: five LSTM layers, five dense layers)."""

    def __init__(self, cell: Cell, inputs: int, joints: int, hidden: int, layers: int, dense_layers: int):
        super().__init__()
        recurrent = nn.LSTM if cell == "lstm" else nn.GRU
        self.recurrent = recurrent(inputs, hidden, num_layers=layers, batch_first=True)
        dense: list[nn.Module] = []
        for _ in range(dense_layers - 1):
            dense += [nn.Linear(hidden, hidden), nn.Tanh()]
        self.dense = nn.Sequential(*dense, nn.Linear(hidden, joints))

    def forward(self, inputs: torch.Tensor, samples: int) -> torch.Tensor:
        held = inputs[:, None, :].expand(-1, samples, -1)
        return self.dense(self.recurrent(held)[0])


def shape_speed_loss(output: torch.Tensor, target: torch.Tensor, speed_weight: float = 1.0) -> torch.Tensor:
    """Eq. 4 of Ashary et al., averaged over a batch of cycles (batch, samples, joints): the squared error of the
    samples (shape) plus ``speed_weight`` times that of their differences (speed), summed over each cycle."""
    shape = ((output - target) ** 2).sum(dim=(1, 2))
    speed = ((output.diff(dim=1) - target.diff(dim=1)) ** 2).sum(dim=(1, 2))
    return (shape + speed_weight * speed).mean()


class RNNReference:
    """A recurrent network that generates a periodic exercise cycle from its DFT features: Ashary et al.'s LSTM
    generator, or MIRA's GRU.

    For each joint the features of a cycle (:class:`operators.physio.dft_features.DFTFeatures`: shape factors,
    speed factor, range; one row per joint, as ``CycleFeatures.vector`` lays them out) go in, normalised by the
    training set's mean and deviation and held over the cycle's ``cycle_samples`` samples, through ``layers``
    recurrent layers (LSTM: MIRA eqs. 3-8; GRU: eqs. 9-12, torch's cells) and ``dense_layers`` dense layers at each
    sample; out comes the cycle's shape per joint, in units of half
    its range about its middle (:func:`normalised`). :meth:`generate` scales it to the requested range about the
    requested centre, so a cycle always spans exactly the range asked for (the papers' network gives angles
    directly; a range the adaptation asks for should be the robot's, so the range is set, not learnt, here). The
    loss is eq. 4's shape + speed loss (:func:`shape_speed_loss`), trained with Adam in shuffled mini-batches.

    A cycle here is one period of the motion in ``cycle_samples`` samples, whatever its speed: the speed factor sets
    the period the robot plays it over, not the number of cycles in a window (the papers resample to a fixed rate,
    so a 60-sample window of a fast motion holds more than a cycle, and consecutive windows do not join up).

    Parameters
    ----------
    cell
        ``"lstm"`` (Ashary et al.) or ``"gru"`` (MIRA's alternative).
    hidden
        Units of each recurrent and dense layer (the papers do not give them).
    layers, dense_layers
        Recurrent and dense layers (the papers' five and five).
    cycle_samples
        Samples a generated cycle (the papers' 60).
    epochs, batch_size, lr
        Adam's training (the papers give none of them).
    speed_weight
        Weight of eq. 4's speed term (the paper's is 1).
    seed
        Seeds the initial weights and the shuffling (:func:`operators.swivel.in_dcnn.seeded`: one torch thread, for
        the same weights on every run).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> phase = np.arange(60) / 60
    >>> cycles = np.stack([np.column_stack([a * np.cos(2 * np.pi * phase), a * np.sin(2 * np.pi * phase)])
    ...                    for a in rng.uniform(0.5, 1.5, 8)])
    >>> features = np.stack([DFTFeatures().extract(cycle, 2.0 / 60).vector().reshape(2, -1) for cycle in cycles])
    >>> model = RNNReference(hidden=8, layers=2, dense_layers=2, epochs=2)
    >>> model.learn_many(features, cycles)
    >>> cycle = model.generate(features[0], centres=[0.0, 1.0], ranges=[0.4, 0.2])
    >>> cycle.shape, np.ptp(cycle, axis=0).round(6).tolist()
    ((60, 2), [0.4, 0.2])

    References
    ----------
    A. Ashary, M. M. Rayguru, J. Dowdy, N. Taghavi, D. O. Popa, "Adaptive Motion Imitation for Robot Assisted
    Physiotherapy Using Dynamic Time Warping and Recurrent Neural Network", PETRA 2024: eqs. 2 (LSTM), 3 (DFT), 4
    (shape + speed loss), Fig. 5 (five LSTM and five dense layers), 60-sample cycles. "MIRA: Multi-Joint Imitation
    with Recurrent Adaptation for Robot-Assisted Rehabilitation", 2024: eqs. 3-8 (LSTM), 9-12 (GRU), Table 2.
    """

    def __init__(
        self,
        cell: Cell = "lstm",
        *,
        hidden: int = 32,
        layers: int = 5,
        dense_layers: int = 5,
        cycle_samples: int = 60,
        epochs: int = 60,
        batch_size: int = 32,
        lr: float = 3e-3,
        speed_weight: float = 1.0,
        seed: int = 0,
    ):
        if cell not in ("lstm", "gru"):
            raise ValueError(f"RNNReference: cell must be 'lstm' or 'gru', got {cell!r}")
        for name, value, least in (
            ("hidden", hidden, 1),
            ("layers", layers, 1),
            ("dense_layers", dense_layers, 1),
            ("cycle_samples", cycle_samples, 2),
            ("epochs", epochs, 0),
            ("batch_size", batch_size, 1),
        ):
            if not isinstance(value, int) or value < least:
                raise ValueError(f"RNNReference: {name} must be an integer >= {least}, got {value!r}")
        if not lr > 0 or not speed_weight >= 0:
            raise ValueError(f"RNNReference: lr must be > 0 and speed_weight >= 0, got {lr!r} and {speed_weight!r}")
        self.cell, self.hidden, self.layers, self.dense_layers = cell, hidden, layers, dense_layers
        self.cycle_samples, self.epochs, self.batch_size, self.lr = cycle_samples, epochs, batch_size, lr
        self.speed_weight, self.seed = speed_weight, seed
        self.net: _Network | None = None
        self.feature_mean = self.feature_std = None

    @property
    def shape(self) -> tuple[int, int] | None:
        """(joints, features per joint) the model was trained on, or None before training."""
        return None if self.feature_mean is None else self.feature_mean.shape

    def _network(self, joints: int, per_joint: int) -> _Network:
        return _Network(self.cell, joints * per_joint, joints, self.hidden, self.layers, self.dense_layers)

    def learn_many(self, features, cycles) -> None:
        """Train on ``features`` (n, joints, per joint) of ``cycles`` (n, cycle_samples, joints) from scratch."""
        features, cycles = np.asarray(features, dtype=float), np.asarray(cycles, dtype=float)
        if features.ndim != 3 or cycles.shape != (len(features), self.cycle_samples, features.shape[1]):
            raise ValueError(
                f"RNNReference.learn_many: features must be (n, joints, per joint) and cycles (n, "
                f"{self.cycle_samples}, joints), got {features.shape} and {cycles.shape}"
            )
        self.feature_mean = features.mean(axis=0)
        self.feature_std = np.where(features.std(axis=0) > 1e-12, features.std(axis=0), 1.0)
        generator = seeded(self.seed)
        self.net = self._network(*features.shape[1:])
        inputs = torch.from_numpy(self._inputs(features)).float()
        targets = torch.from_numpy(normalised(cycles)).float()
        optimizer = torch.optim.Adam(self.net.parameters(), lr=self.lr)
        self.net.train()
        for _ in range(self.epochs):
            for batch in torch.randperm(len(inputs), generator=generator).split(self.batch_size):
                optimizer.zero_grad()
                loss = shape_speed_loss(self.net(inputs[batch], self.cycle_samples), targets[batch], self.speed_weight)
                loss.backward()
                optimizer.step()
        self.net.eval()

    def _inputs(self, features: np.ndarray) -> np.ndarray:
        return ((features - self.feature_mean) / self.feature_std).reshape(len(features), -1)

    def predict_many(self, features) -> np.ndarray:
        """Normalised cycles (n, cycle_samples, joints) for ``features`` (n, joints, per joint)."""
        if self.net is None:
            raise RuntimeError("RNNReference: not trained; call learn_many(features, cycles) or load(path) first")
        features = np.asarray(features, dtype=float)
        if features.shape[1:] != self.shape:
            raise ValueError(
                f"RNNReference: features must be (n, {self.shape[0]} joints, {self.shape[1]} per "
                f"joint) as trained, got {features.shape}"
            )
        with torch.no_grad():
            return self.net(torch.from_numpy(self._inputs(features)).float(), self.cycle_samples).double().numpy()

    def generate(self, features, centres, ranges) -> np.ndarray:
        """One cycle (cycle_samples, joints), rad: the shape for ``features`` (joints, per joint) scaled to span
        ``ranges`` (peak to peak, per joint) about ``centres`` (the middle of each joint's swing)."""
        shape = self.predict_many(np.asarray(features, dtype=float)[None])[0]
        centres, ranges = np.asarray(centres, dtype=float), np.asarray(ranges, dtype=float)
        if centres.shape != (shape.shape[1],) or ranges.shape != centres.shape or not np.all(ranges >= 0):
            raise ValueError(
                f"RNNReference.generate: centres and ranges must be {shape.shape[1]} values, one per "
                f"joint (ranges >= 0), got {centres.tolist()} and {ranges.tolist()}"
            )
        return centres + ranges / 2 * normalised(shape)

    _SETTINGS = ("cell", "hidden", "layers", "dense_layers", "cycle_samples")

    def save(self, path) -> None:
        """Write the network, its settings and the feature statistics to ``path``: the same bytes for the same
        model. Earlier weights there are replaced; any other file is refused
        (:func:`operators.weights_file.save_weights`)."""
        state = {
            "settings": {name: getattr(self, name) for name in self._SETTINGS},
            "net": self.net.state_dict(),
            "feature_mean": torch.from_numpy(self.feature_mean),
            "feature_std": torch.from_numpy(self.feature_std),
        }
        save_weights(state, path)

    @classmethod
    def load(cls, path) -> RNNReference:
        """A model as :meth:`save` wrote it."""
        state = load_weights(path, "RNNReference.save", ("settings", "feature_mean", "feature_std", "net"))
        model = cls(**state["settings"])
        model.feature_mean, model.feature_std = state["feature_mean"].numpy(), state["feature_std"].numpy()
        model.net = model._network(*model.feature_mean.shape)
        model.net.load_state_dict(state["net"])
        model.net.eval()
        return model


def subject_cycles(
    trials, extractor: DFTFeatures | None = None, max_cycles: int = 3
) -> tuple[np.ndarray, np.ndarray, list[dict]]:
    """The subjects' cycles of ``trials`` (:func:`operators.physio.trials.trials`) as training or test data:
    features (n, joints, per joint: ``CycleFeatures.vector``'s entries of a joint), cycles (n, samples, joints,
    rad) and each cycle's trial ground truth (n dicts).

    A cycle is one period of the subject's own motion in ``cycle_samples`` samples: in a trial where the subject
    follows the robot, a cycle of the robot's (the samples as recorded); in a deviation trial, where the subject
    moves at its own speed, the subject's period from the trial's truth (``subject_period_s``), the samples
    linearly interpolated at ``cycle_samples`` points a period. The first ``max_cycles`` whole cycles of each
    trial are taken. The truth says only where a cycle is cut, what a generator should reproduce; the inputs are
    measured: the shape factors and range of each cycle by ``extractor`` (default :class:`DFTFeatures`' defaults),
    and the speed factor from the subject's fundamental frequency over the whole trial
    (:func:`operators.physio.dft_features.fundamental_frequency`), not from the period the truth gives."""
    extractor = extractor or DFTFeatures()
    features, cycles, truths = [], [], []
    for trial in trials:
        truth = trial.truth
        size = truth["cycle_samples"]
        step = truth["period_s"] / size  # the recording's sample spacing (s)
        fundamental = fundamental_frequency(trial.subject, step)
        period = truth.get("subject_period_s", truth["period_s"])
        spacing = period / size / step  # recorded samples between two of a cycle's
        whole = min(max_cycles, int(((len(trial.subject) - 1) / spacing + 1 + 1e-9) // size))
        positions = np.arange(whole * size) * spacing
        index = np.arange(len(trial.subject))
        own = np.column_stack([np.interp(positions, index, joint) for joint in trial.subject.T])
        for cycle in own.reshape(whole, size, -1):
            joints = cycle.shape[1]
            features.append(extractor.extract(cycle, period / size, fundamental).vector().reshape(joints, -1))
            cycles.append(cycle)
            truths.append(truth)
    return np.array(features), np.array(cycles), truths


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m operators.physio.rnn_reference", description=__doc__.split("\n")[0]
    )
    commands = parser.add_subparsers(dest="command", required=True)
    train = commands.add_parser("train", help="train the LSTM and the GRU (defaults, seed 0) on the train subjects")
    train.add_argument("recording")
    train.add_argument("folder", help="where rnn_reference_lstm.pt and rnn_reference_gru.pt go")
    args = parser.parse_args(argv)
    folder = Path(args.folder)
    if folder.exists() and not folder.is_dir():
        parser.error(f"{folder}: is a file, not a folder; give the folder the weights go to")
    try:  # refused before training, not after it
        targets = {
            cell: check_weights(folder / weights_path(cell).name, {args.recording: "the recording trained on"})
            for cell in ("lstm", "gru")
        }
    except WriteRefused as error:
        parser.error(str(error))
    try:
        training = [trial for trial in trials(args.recording) if trial.truth["split"] == "train"]
    except RecordingError as error:  # not there, not MCAP: one line, not a traceback
        parser.error(str(error))
    if not training:
        parser.error(f"{args.recording}: holds no trial of the train split; give recordings/physio.mcap or one like it")
    features, cycles, _ = subject_cycles(training)
    for cell, target in targets.items():
        model = RNNReference(cell)
        model.learn_many(features, cycles)
        try:
            model.save(target)
        except WriteRefused as error:  # a file put there during the training
            parser.error(str(error))
        except OSError as error:  # a full disk: one line, not a traceback
            parser.error(f"{target}: cannot write the weights: {error.strerror}")


if __name__ == "__main__":
    main()
