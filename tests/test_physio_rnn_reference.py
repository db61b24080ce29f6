"""The recurrent reference generator: eq. 4's loss, the requested cycle, seeded training to the same bytes, the
shipped weights, and the rnn_reference operator's cycles and refusals."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from flowcore import Sample
from flowcore.files import WriteRefused
from operators.physio.rnn_reference import (
    RNNReference,
    main,
    normalised,
    shape_speed_loss,
    subject_cycles,
    weights_path,
)
from operators.physio.rnn_reference_op import RNNReferenceOperator, RNNReferenceParams
from operators.physio.trials import trials

TINY = dict(hidden=6, layers=2, dense_layers=2, epochs=3, batch_size=8)
HAMMER_CENTRES = [0.35, 0.2, 0.1, 1.0]


@pytest.fixture(scope="module")
def hammer():
    """The test subjects' hammer cycles at normal speed and range, and some training ones: (features, cycles)."""
    chosen = [trial for trial in trials(task="hammer") if trial.truth["speed"] == trial.truth["range"] == "normal"]
    features, cycles, truths = subject_cycles(chosen)
    test = np.array([truth["split"] == "test" for truth in truths])
    return (features[~test], cycles[~test]), (features[test], cycles[test])


def test_a_deviating_subjects_cycles_are_its_own_periods_and_its_speed_input_is_measured():
    deviating = [trial for trial in trials(task="hammer", deviation=True) if trial.truth["subject"] == 11]
    features, cycles, truths = subject_cycles(deviating)
    assert len(cycles) == 3 * len(deviating) and cycles.shape[1:] == (60, 4)
    gamma = normalised(cycles)[:, :, 3].reshape(len(deviating), 3, 60)
    for trial, own in zip(deviating, gamma):
        # cut at the subject's own period, one cycle is like the next (cut at the robot's 2 s, a 0.7x subject's
        # windows would hold 0.7 of a cycle each, starting at a different phase every time: RMSE 0.7-1.2 here)
        assert np.sqrt(np.mean(np.diff(own, axis=0) ** 2, axis=1)).max() < 0.45, trial.truth["variation"]
    speeds = features[::3, 3, 2]  # gamma's speed factor, one per trial: measured, the robot's being 1.0
    labels = [truth["subject_speed_factor"] for truth in truths[::3]]
    assert speeds == pytest.approx(labels, rel=0.05)
    # not the label: a cycle cut at the true period would give it exactly (its window's first bin)
    assert np.abs(np.array(speeds) - labels).min() > 1e-4
    assert [truth["variation"] for truth in truths[::3]][:2] == ["slower speed", "faster speed"]


def test_eq_4_is_the_squared_error_of_the_samples_plus_that_of_their_differences():
    target = torch.randn(2, 5, 3, generator=torch.Generator().manual_seed(0))
    assert shape_speed_loss(target, target).item() == 0.0
    shifted = target + 0.5  # the same motion moved: a shape error only
    assert shape_speed_loss(shifted, target).item() == pytest.approx(5 * 3 * 0.25)
    ramp = target + torch.arange(5.0)[None, :, None] * 0.1  # a drift: its speed error is 4 steps of 0.1 per joint
    expected = ((torch.arange(5.0) * 0.1) ** 2).sum().item() * 3 + 4 * 3 * 0.01
    assert shape_speed_loss(ramp, target).item() == pytest.approx(expected)
    assert shape_speed_loss(ramp, target, speed_weight=0.0).item() == pytest.approx(expected - 4 * 3 * 0.01)


def test_a_generated_cycle_has_60_samples_and_the_requested_range(hammer):
    (features, _), _ = hammer
    model = RNNReference.load(weights_path("lstm"))
    ranges = np.array([0.05, 0.1, 0.2, 1.3])
    cycle = model.generate(features[0], HAMMER_CENTRES, ranges)
    assert cycle.shape == (60, 4)
    assert np.allclose(np.ptp(cycle, axis=0), ranges, rtol=1e-12)
    assert np.allclose((cycle.max(axis=0) + cycle.min(axis=0)) / 2, HAMMER_CENTRES)


@pytest.mark.parametrize("cell", ["lstm", "gru"])
def test_the_shipped_weights_load_and_give_the_test_subjects_cycles(cell, hammer):
    """Papers' architecture (five recurrent, five dense layers), small files, and cycles much closer to the unseen
    subjects' than a still arm (normalised RMSE under 0.35, where a still arm's is over 0.5)."""
    path = weights_path(cell)
    assert path.stat().st_size < 300_000
    model = RNNReference.load(path)
    assert (model.cell, model.layers, model.dense_layers, model.cycle_samples, model.shape) == (cell, 5, 5, 60, (4, 4))
    _, (features, cycles) = hammer
    rmse = np.sqrt(np.mean((model.predict_many(features) - normalised(cycles)) ** 2))
    still = np.sqrt(np.mean(normalised(cycles) ** 2))
    assert rmse < 0.35 < 0.5 < still


def test_training_is_seeded_the_same_seed_gives_the_same_bytes(hammer, tmp_path):
    (features, cycles), _ = hammer
    for name, seed in (("a", 1), ("b", 1), ("c", 2)):
        model = RNNReference("gru", seed=seed, **TINY)
        model.learn_many(features[:16], cycles[:16])
        model.save(tmp_path / f"{name}.pt")
    assert (tmp_path / "a.pt").read_bytes() == (tmp_path / "b.pt").read_bytes()
    assert (tmp_path / "a.pt").read_bytes() != (tmp_path / "c.pt").read_bytes()
    loaded = RNNReference.load(tmp_path / "a.pt")
    assert np.array_equal(
        loaded.generate(features[0], HAMMER_CENTRES, [0.1] * 4),
        RNNReference.load(tmp_path / "b.pt").generate(features[0], HAMMER_CENTRES, [0.1] * 4),
    )


@pytest.mark.parametrize(
    "make, says",
    [
        (lambda: RNNReference("rnn"), "cell must be 'lstm' or 'gru'"),
        (lambda: RNNReference(hidden=0), "hidden must be an integer >= 1"),
        (lambda: RNNReference(lr=0), "lr must be > 0"),
        (
            lambda: RNNReference(**TINY).learn_many(np.zeros((3, 4, 4)), np.zeros((3, 50, 4))),
            "cycles \\(n, 60, joints\\)",
        ),
        (lambda: RNNReference().predict_many(np.zeros((1, 4, 4))), "not trained"),
        (lambda: RNNReference.load(weights_path("lstm")).predict_many(np.zeros((1, 4, 3))), "4 joints, 4 per joint"),
        (
            lambda: RNNReference.load(weights_path("lstm")).generate(np.ones((4, 4)), [0.0] * 3, [0.1] * 4),
            "centres and ranges must be 4 values",
        ),
        (lambda: RNNReferenceParams(centres=[0.0]), "centres has 1 values; joints names 4"),
        (lambda: RNNReferenceParams(centres=HAMMER_CENTRES, cell="rnn"), "cell"),
        (
            lambda: RNNReferenceParams(centres=HAMMER_CENTRES, weights="/missing.pt"),
            "weights\n.*/missing.pt: no such file; .* leave weights out for the shipped weights",
        ),
        (
            lambda: RNNReferenceParams(centres=HAMMER_CENTRES, weights=__file__),
            "weights\n.*test_physio_rnn_reference.py: not a model saved by RNNReference.save \\(not torch.save's "
            "archive\\), or leave weights out",
        ),
        (
            lambda: RNNReference.load(Path(__file__).parents[1] / "operators/swivel/weights/in_dcnn.pt"),
            "in_dcnn.pt: not a model saved by RNNReference.save \\(it has no settings, feature_mean, feature_std",
        ),
        (lambda: RNNReferenceParams(centres=HAMMER_CENTRES, initial_features=[1.0] * 5), "not a whole number of rows"),
        (lambda: _operator(initial_features=[1.0, 1.0, -1.0, 0.1] * 4), "speed factors > 0"),
    ],
)
def test_bad_parameters_are_refused_with_what_would_be_right(make, says):
    with pytest.raises((ValueError, RuntimeError), match=says):
        make()


def _operator(**params):
    out = []
    op = RNNReferenceOperator(
        RNNReferenceParams(centres=HAMMER_CENTRES, **params), emit=lambda port, data, t: out.append((port, data, t))
    )
    op.setup()
    return op, out


def _features(speed: float, range_factor: float) -> list[float]:
    return [
        0.88,
        0.31,
        speed,
        0.073 * range_factor,
        0.88,
        0.31,
        speed,
        0.056 * range_factor,
        0.88,
        0.31,
        speed,
        0.1 * range_factor,
        0.88,
        0.31,
        speed,
        0.77 * range_factor,
    ]


def test_the_operator_plays_cycles_back_to_back_at_the_adapted_speed_and_generates_only_on_change():
    op, out = _operator(initial_features=_features(1.0, 1.0), start_time_s=1.0)
    for time_s, features in ((1.5, _features(0.7, 1.3)), (2.0, _features(0.7, 1.3)), (12.0, _features(1.3, 0.9))):
        op.on_sample("features", Sample("f", "features", round(time_s * 1e9), {"values": features}, b""))
    op.on_sample("features", Sample("f", "features", 13 * 10**9, {"values": [1.0] * 15}, b""))
    op.on_sample("clock", Sample("c", "clock", 14 * 10**9, {"value": 0.0}, b""))
    assert op.counters == {"generated": 3, "repeated": 1, "refused_features": 1}
    times = np.array([t for port, _, t in out if port == "target"]) / 1e9
    cycles = times.reshape(4, 60)
    periods = [(cycle[-1] - cycle[0]) * 60 / 59 for cycle in cycles]
    assert [round(period, 6) for period in periods] == [2.0, round(2 / 0.7, 6), round(2 / 0.7, 6), round(2 / 1.3, 6)]
    assert cycles[0, 0] == 1.0
    assert cycles[1, 0] == pytest.approx(cycles[0, -1] + 2.0 / 60)  # after the first cycle, not at 1.5 s
    assert cycles[3, 0] == pytest.approx(12.0 + 2 / 1.3 / 60)  # one sample period after its features
    gamma = np.array([data["position"][3] for port, data, _ in out if port == "target"]).reshape(4, 60)
    assert np.ptp(gamma, axis=1) == pytest.approx([0.77, 0.77 * 1.3, 0.77 * 1.3, 0.77 * 0.9])
    generated = [data["values"] for port, data, _ in out if port == "generated"]
    assert generated[1] == pytest.approx(_features(0.7, 1.3))


def test_training_writes_over_neither_its_recording_nor_a_file_it_did_not_make_and_replaces_earlier_weights(tmp_path):
    recording = tmp_path / "physio.mcap"
    recording.write_bytes(b"\x89MCAP0\r\n a recording")
    mine = tmp_path / "rnn_reference_gru.pt"
    mine.write_text("mine")
    for folder in (recording, tmp_path):  # the recording as the folder; a folder holding a file it did not make
        with pytest.raises(SystemExit) as refused:  # refused at once, before any training
            main(["train", str(recording), str(folder)])
        assert refused.value.code == 2
    weights = tmp_path / "weights"
    weights.mkdir()
    shutil.copy(weights_path("gru"), weights / "rnn_reference_gru.pt")
    with pytest.raises(SystemExit):  # the recording given is the weights file it would write
        main(["train", str(weights / "rnn_reference_gru.pt"), str(weights)])
    model = RNNReference.load(weights_path("lstm"))
    with pytest.raises(WriteRefused, match="is not a PyTorch weights file"):
        model.save(mine)
    model.save(weights / "rnn_reference_gru.pt")  # earlier weights are replaced
    assert RNNReference.load(weights / "rnn_reference_gru.pt").cell == "lstm"
    assert recording.read_bytes() == b"\x89MCAP0\r\n a recording" and mine.read_text() == "mine"
    assert sorted(path.name for path in tmp_path.rglob("*")) == [
        "physio.mcap",
        "rnn_reference_gru.pt",
        "rnn_reference_gru.pt",
        "weights",
    ]
