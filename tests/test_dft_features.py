"""DFT features (shape factor, speed factor, range) of cycles: the method on known signals and the recording's
cycles, the cutting into the reference's cycles, and the operator's refusals."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from flowcore.testing import OperatorHarness
from operators.physio.dft_features import CycleFeatures, DFTFeatures, fundamental_frequency
from operators.physio.dft_features_op import DFTFeaturesOperator, DFTFeaturesParams
from operators.physio.segments import ZENO_JOINTS, Segmenter
from operators.physio.trials import trials


def test_shape_is_the_largest_amplitudes_over_half_the_range_and_speed_the_fundamental():
    t = np.arange(60) / 60
    cycle = np.column_stack(
        [np.sin(2 * np.pi * t), 0.3 * np.sin(2 * np.pi * t) + 0.9 * np.cos(4 * np.pi * t), np.zeros(60)]
    )
    features = DFTFeatures().extract(cycle, sample_period_s=1.0 / 60)
    assert features.shape[0] == pytest.approx([1.0, 0.0], abs=1e-9)
    spread = np.ptp(cycle[:, 1])
    assert features.shape[1] == pytest.approx([0.9 / (spread / 2), 0.3 / (spread / 2)], abs=1e-9)
    assert features.shape[2].tolist() == [0.0, 0.0]  # no motion, no shape
    assert features.speed[1] == pytest.approx(2 * 2.0)  # its largest component is the second harmonic: 2 Hz
    assert DFTFeatures(normalise=False).extract(cycle, 1.0 / 60).shape[1] == pytest.approx([0.9, 0.3], abs=1e-9)


def test_on_the_recording_speed_factors_are_the_variations_and_ranges_table_1_times_the_range_factor():
    table_1 = {
        "hammer": [0.073008, 0.055848, 0.100867, 0.770278],
        "diagonal_lift": [0.685548, 0.592682, 0.741227, 0.042458],
    }
    method = DFTFeatures()
    for trial in [t for t in trials() if t.truth["subject"] == 1]:
        period = trial.truth["period_s"] / 60
        reference = method.extract(trial.reference[:60], period)
        subject = method.extract(trial.subject[:60], period)
        assert reference.speed == pytest.approx(trial.truth["speed_factor"], rel=1e-5)
        assert subject.speed[3 if trial.truth["task"] == "hammer" else 2] == pytest.approx(
            trial.truth["speed_factor"], rel=1e-5
        )
        wanted = np.array(table_1[trial.truth["task"]]) * trial.truth["range_factor"]
        assert reference.range == pytest.approx(wanted, rel=2e-3)


@pytest.mark.parametrize("hz", [0.35, 0.43, 0.5, 0.65])
def test_the_fundamental_over_a_window_of_any_length_is_found_between_the_bins(hz):
    # 300 samples at 30 Hz: the DFT's bins are 0.1 Hz apart, and none of 0.35, 0.43 or 0.65 Hz is on one
    rng = np.random.default_rng(0)
    t = np.arange(300) / 30
    signal = np.column_stack(
        [np.cos(2 * np.pi * hz * t + 1) + 0.35 * np.cos(4 * np.pi * hz * t + 0.8) + 5, 0.2 * np.sin(2 * np.pi * hz * t)]
    ) + rng.normal(0, 0.01, (300, 2))
    assert fundamental_frequency(signal, 1 / 30) == pytest.approx(hz, rel=2e-3)


def test_over_a_deviation_trial_the_speed_measured_is_the_subjects_where_a_robot_cycle_says_the_robots():
    for trial in trials(task="hammer", deviation=True):
        truth, step = trial.truth, trial.truth["period_s"] / 60
        measured = fundamental_frequency(trial.subject, step) * 2.0
        assert measured == pytest.approx(truth["subject_speed_factor"], rel=0.05), truth
        if truth["subject_speed_factor"] != 1.0:  # one robot cycle's window cannot tell: its bins are whole speeds
            window = DFTFeatures().extract(trial.subject[:60], step).speed[3]
            assert window == round(window) and abs(window - truth["subject_speed_factor"]) > 0.25
            assert DFTFeatures().extract(trial.subject[:60], step, measured / 2.0).speed[3] == measured


def test_features_round_trip_through_their_vector():
    features = DFTFeatures(components=3).extract(np.random.default_rng(0).normal(size=(60, 4)), 0.03)
    back = CycleFeatures.from_vector(features.vector(), 4)
    assert all(np.array_equal(a, b) for a, b in zip(features, back))


def test_the_segmenter_closes_a_short_segment_at_the_next_cycle_and_starts_a_trial_after_a_pause():
    segmenter = Segmenter(cycle_samples=3, trial_gap_s=0.5)
    closed = []
    for k in range(6):  # the subject misses sample 1
        closed += segmenter.add_reference(k * 100_000_000, [k])
        if k != 1:
            closed += segmenter.add_subject(k * 100_000_000, [k])
    closed += segmenter.add_reference(2_000_000_000, [9])  # a new trial
    assert [(s.trial, s.cycle, s.subject[:, 0].tolist()) for s in closed] == [(0, 0, [0, 2]), (0, 1, [3, 4, 5])]
    assert (segmenter.trial, segmenter.cycle) == (1, 0)


def test_the_segments_are_the_same_whichever_way_the_two_streams_interleave():
    trial = next(trials(task="hammer"))
    times = [int(t) for t in trial.times]

    def segments(order):
        segmenter, closed = Segmenter(cycle_samples=60, lead_samples=10), []
        for port, k in order:
            if port == "reference":
                closed += segmenter.add_reference(times[k], trial.reference[k])
            else:
                closed += segmenter.add_subject(times[k] + 1_000_000, trial.subject[k])  # answered 1 ms later
        return [(s.cycle, s.subject.tolist(), s.reference.tolist(), s.lead.tolist()) for s in closed]

    interleaved = [(port, k) for k in range(180) for port in ("reference", "subject")]
    by_cycle = [
        (port, k)
        for cycle in range(3)
        for port in ("subject", "reference")  # subjects first, causality kept
        for k in range(60 * cycle, 60 * cycle + 60)
    ]
    assert segments(interleaved) == segments(by_cycle) and len(segments(interleaved)) == 3


def test_the_operator_gives_the_features_of_each_cycle_of_subject_and_reference():
    op = OperatorHarness(DFTFeaturesOperator)
    out = op.emitted
    trial = next(trials(task="hammer"))
    for time_ns, reference, subject in zip(trial.times, trial.reference, trial.subject):
        op.feed("reference", {"name": list(ZENO_JOINTS), "position": reference.tolist()}, int(time_ns))
        op.feed("subject", {"name": list(ZENO_JOINTS), "position": subject.tolist()}, int(time_ns))
    assert [port for port, _, _ in out] == ["features", "reference_features", "relative_range"] * 3
    assert [t for _, _, t in out][::3] == [int(trial.times[k]) for k in (59, 119, 179)]
    first = DFTFeatures().extract(trial.subject[:60], trial.truth["period_s"] / 60).vector()
    assert out[0][1]["values"] == pytest.approx(first.tolist())
    assert out[2][1]["value"] == pytest.approx(
        np.ptp(trial.subject[:60], axis=0).sum() / np.ptp(trial.reference[:60], axis=0).sum()
    )


def test_a_sample_without_the_joints_is_counted_and_bad_parameters_are_refused_by_name():
    op = OperatorHarness(DFTFeaturesOperator, joints=["elbow_gamma"])
    op.feed("subject", {"name": ["shoulder_alpha"], "position": [0.1]}, 0)
    op.feed(
        "reference", {"name": ["elbow_gamma"], "position": [float("nan")]}, 0, as_is=True
    )  # past the runtime's check
    assert (op.counters["refused_subject"], op.counters["refused_reference"]) == (1, 1)
    for bad, word in (
        ({"joints": ["a", "a"]}, "joints must be distinct"),
        ({"cycle_samples": 1}, "cycle_samples"),
        ({"components": 0}, "components"),
        ({"normal_period_s": 0}, "normal_period_s"),
    ):
        with pytest.raises(ValidationError, match=word):
            DFTFeaturesParams(**bad)
    with pytest.raises(ValueError, match="at least 4 samples for 2 components"):
        DFTFeatures().extract(np.zeros((3, 1)), 0.1)
