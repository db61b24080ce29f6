"""Segment online DTW: per-segment costs against offline DTW for either local cost, the open beginning, eq. 2's
weights, a cost ordering the test decides (amplitude) that survives a time warp it applies, costs that grow with lag
and noise, and the operator's outputs and refusals."""

from __future__ import annotations

import re

import numpy as np
import pytest
from dtaidistance import dtw as dtaidistance
from pydantic import ValidationError

from flowcore.testing import OperatorHarness
from operators.physio.segments import ZENO_JOINTS
from operators.physio.sodtw import SegmentOnlineDTW, range_weights, segment_costs
from operators.physio.sodtw_op import SODTWOperator, SODTWParams
from operators.physio.trials import trials


def first_trial(task: str, speed: str = "normal", range_name: str = "normal", subject: int = 1):
    return next(
        t
        for t in trials(task=task)
        if (t.truth["speed"], t.truth["range"], t.truth["subject"]) == (speed, range_name, subject)
    )


def score(cycle, segment, lead=None, local_cost: str = "norm") -> np.ndarray:
    method = SegmentOnlineDTW(cycle.shape[1], local_cost=local_cost)
    method.begin(cycle, lead)
    for sample in segment:
        method.update(sample)
    return method.end()


def offline(x, y, local_cost: str) -> float:
    """dtaidistance's DTW of two one-channel sequences: with ``inner_dist="euclidean"`` the sum of ``|x_i - y_j|``
    along the best path (eq. 1 of the papers), by default the square root of the sum of squares."""
    x, y = np.ascontiguousarray(x), np.ascontiguousarray(y)
    if local_cost == "norm":
        return dtaidistance.distance(x, y, use_c=True, inner_dist="euclidean")
    return dtaidistance.distance(x, y, use_c=True) ** 2


@pytest.mark.parametrize("local_cost", ["norm", "squared"])
def test_each_joints_segment_cost_is_offline_dtw_of_the_segment_and_with_a_lead_the_best_start(local_cost):
    rng = np.random.default_rng(5)
    cycle, segment, lead = rng.normal(size=(40, 3)), rng.normal(size=(37, 3)), rng.normal(size=(6, 3))
    plain = score(cycle, segment, local_cost=local_cost)
    for joint in range(3):
        assert plain.joints[joint] == pytest.approx(offline(cycle[:, joint], segment[:, joint], local_cost), rel=1e-10)
    opened = score(cycle, segment, lead, local_cost)
    full = np.concatenate([lead, cycle])
    for joint in range(3):
        starts = [offline(full[i:, joint], segment[:, joint], local_cost) for i in range(len(full))]
        assert opened.joints[joint] == pytest.approx(min(starts), rel=1e-10)
        assert opened.delays[joint] == len(lead) - int(np.argmin(starts))


def test_weights_over_identical_joints_give_the_single_joint_cost():
    trial = first_trial("hammer")
    gamma = ZENO_JOINTS.index("elbow_gamma")
    single = score(trial.reference[:60, [gamma]], trial.subject[:60, [gamma]])
    same = score(np.repeat(trial.reference[:60, [gamma]], 4, axis=1), np.repeat(trial.subject[:60, [gamma]], 4, axis=1))
    assert same.weights.tolist() == [0.25] * 4
    assert same.combined == pytest.approx(single.combined, rel=1e-12)


def test_the_weights_are_each_joints_share_of_the_peak_to_peak_range_of_cycles_the_test_builds():
    # Four joints of different shapes (harmonics, phases) over ranges the test sets: their standard deviations are
    # not in the ranges' proportions, so only the peak-to-peak gives the shares back.
    rng = np.random.default_rng(2)
    phase = np.arange(600) / 600
    ranges = np.array([0.073, 0.056, 0.101, 0.770])
    shapes = [
        np.cos(2 * np.pi * phase + rng.uniform(0, 6)) + k * 0.6 * np.cos(4 * np.pi * phase + rng.uniform(0, 6))
        for k in range(4)
    ]
    cycle = np.column_stack([r * (s - s.min()) / np.ptp(s) + rng.normal() for r, s in zip(ranges, shapes)])
    assert range_weights(cycle) == pytest.approx(ranges / ranges.sum(), rel=1e-9)
    chosen = [True, True, True, False]
    assert range_weights(cycle, chosen) == pytest.approx(np.append(ranges[:3], 0) / ranges[:3].sum(), rel=1e-9)
    assert range_weights(np.zeros((5, 4)), chosen).tolist() == [1 / 3, 1 / 3, 1 / 3, 0.0]


def wave(phase) -> np.ndarray:
    return np.cos(2 * np.pi * phase) + 0.35 * np.cos(4 * np.pi * phase + 0.8)


@pytest.mark.parametrize("local_cost", ["norm", "squared"])
def test_the_cost_orders_subjects_by_the_amplitude_the_test_sets_whatever_time_warp_it_applies(local_cost):
    # A one-joint exercise of the test's own (not the recording's): "subjects" copy it at 1.0, 1.1, 1.2 and 1.3
    # times its amplitude, each through time warps phase + eps sin(2 pi phase) / (2 pi), eps 0, 0.2, 0.4 (the
    # same cycle, sped up and slowed down within it). The ordering by amplitude is the test's, and it holds only
    # if SODTW recovers the warp: compared sample by sample, the warp outweighs a 20 % difference in amplitude.
    phase = np.arange(60) / 60
    reference = wave(phase)[:, None]
    amplitudes, warps = (1.0, 1.1, 1.2, 1.3), (0.0, 0.2, 0.4)
    costs, lockstep = np.empty((4, 3)), np.empty((4, 3))
    for i, amplitude in enumerate(amplitudes):
        for j, eps in enumerate(warps):
            subject = amplitude * wave(phase + eps * np.sin(2 * np.pi * phase) / (2 * np.pi))[:, None]
            costs[i, j] = score(reference, subject, local_cost=local_cost).combined
            difference = np.abs(subject - reference)
            lockstep[i, j] = (difference if local_cost == "norm" else difference**2).sum()
    assert np.all(costs.max(axis=1)[:-1] < costs.min(axis=1)[1:]), costs  # every warp of a below every one of a + 0.1
    assert costs[0, 0] == 0.0 and np.all(costs[0, 1:] < 0.3 * lockstep[0, 1:]), (costs, lockstep)
    assert lockstep[1, 2] > lockstep[3, 0]  # without the warping the ordering would not hold


def lagged(cycle: np.ndarray, lag_samples: float, noise: float, rng) -> np.ndarray:
    """Three cycles of a periodic reference, delayed by ``lag_samples`` (interpolated) with white noise added."""
    index = np.arange(3 * len(cycle)) - lag_samples
    periodic = np.vstack([cycle, cycle[:1]])
    phase = np.mod(index, len(cycle))
    below = np.floor(phase).astype(int)
    weight = (phase - below)[:, None]
    return (1 - weight) * periodic[below] + weight * periodic[below + 1] + rng.normal(0, noise, (len(index), 4))


@pytest.mark.parametrize("lead", [0, 10])
def test_more_lag_or_more_noise_costs_more(lead):
    cycle = first_trial("diagonal_lift").reference[:60]
    reference = np.tile(cycle, (3, 1))

    def mean_cost(lag, noise):
        subject = lagged(cycle, lag, noise, np.random.default_rng(1))
        return np.mean([r.combined for r in segment_costs(reference, subject, lead_samples=lead)[1:]])

    by_lag = [mean_cost(lag, 0.005) for lag in (0, 2, 5, 9)]
    by_noise = [mean_cost(1, noise) for noise in (0.0, 0.01, 0.03, 0.06)]
    assert by_lag == sorted(by_lag) and by_lag[0] < by_lag[-1] / 3, by_lag
    assert by_noise == sorted(by_noise) and by_noise[0] < by_noise[-1] / 3, by_noise


def test_a_late_start_is_absorbed_by_the_open_beginning():
    cycle = first_trial("hammer").reference[:60]
    late = lagged(cycle, 4, 0.0, np.random.default_rng(0))[:60]
    closed, opened = score(cycle, late), score(cycle, late, cycle[-10:])
    assert opened.combined < closed.combined
    assert opened.delay == pytest.approx(4, abs=1)


def test_the_operator_scores_each_cycle_at_its_last_sample_with_one_output_per_joint():
    trial = first_trial("hammer", speed="slow")
    op = OperatorHarness(SODTWOperator)
    out = op.emitted
    for time_ns, reference, subject in zip(trial.times, trial.reference, trial.subject):
        for port, position in (("reference", reference), ("subject", subject)):
            op.feed(port, {"name": list(ZENO_JOINTS), "position": position.tolist()}, int(time_ns))
    costs = [(data["value"], t) for port, data, t in out if port == "cost"]
    wanted = segment_costs(trial.reference, trial.subject)
    assert [t for _, t in costs] == [int(trial.times[k]) for k in (59, 119, 179)]
    assert [c for c, _ in costs] == pytest.approx([r.combined for r in wanted], rel=1e-12)
    gamma = [data["value"] for port, data, _ in out if port == "elbow_gamma"]
    assert gamma == pytest.approx([r.joints[3] for r in wanted], rel=1e-12)
    assert SODTWOperator.ports(SODTWParams())[1] == {
        "cost": "Scalar",
        "delay": "Scalar",
        "weights": "Vector",
        **{joint: "Scalar" for joint in ZENO_JOINTS},
    }
    assert op.counters["segments"] == 3


def test_bad_samples_are_counted_and_bad_parameters_refused_by_name():
    op = OperatorHarness(SODTWOperator, joints=["elbow_gamma"])
    op.feed("subject", {"name": ["elbow_gamma"], "position": [0.1]}, 0)
    op.feed("reference", {"name": ["elbow_theta"], "position": [0.1]}, 1)
    op.feed("reference", {"name": ["elbow_gamma"], "position": [0.1]}, 2)
    assert (op.counters["unplaced_subject"], op.counters["refused_reference"]) == (1, 1)  # before the reference
    for bad, words in (
        ({"lead_samples": 61}, "lead_samples (61) must be at most cycle_samples (60)"),
        ({"joints": ["cost"]}, "clash with the outputs"),
        ({"scored_joints": ["wrist"]}, "scored_joints must be some of joints"),
        ({"weights": [1.0, 0.0]}, "weights must be 4 numbers"),
    ):
        with pytest.raises(ValidationError, match=re.escape(words)):
            SODTWParams(**bad)
    method = SegmentOnlineDTW(2)
    with pytest.raises(RuntimeError, match="call begin"):
        method.update([0.0, 0.0])
    method.begin(np.zeros((5, 2)))
    with pytest.raises(ValueError, match="a sample must have 2 values"):
        method.update([0.0])
