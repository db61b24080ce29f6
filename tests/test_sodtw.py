"""Segment online DTW: per-segment costs against offline DTW, the open beginning, eq. 2's weights (and the
recording's Table 1), costs that grow with lag and noise, and the operator's outputs and refusals."""

from __future__ import annotations

import re

import numpy as np
import pytest
from pydantic import ValidationError

from flowcore import Sample
from operators.dtw import dtw
from operators.physio.segments import ZENO_JOINTS
from operators.physio.sodtw import SegmentOnlineDTW, range_weights, segment_costs
from operators.physio.sodtw_op import SODTW, SODTWParams
from operators.physio.trials import trials

TABLE_1_HAMMER = [0.073008126, 0.055847682, 0.100866647, 0.770277546]  # Ashary et al., alpha, beta, theta, gamma
TABLE_1_DIAGONAL = [0.685548411, 0.592682412, 0.741227326, 0.042457816]  # MIRA, alpha, beta, theta, gamma


def first_trial(task: str, speed: str = "normal", range_name: str = "normal", subject: int = 1):
    return next(t for t in trials(task=task) if (t.truth["speed"], t.truth["range"], t.truth["subject"])
                == (speed, range_name, subject))


def score(cycle, segment, lead=None) -> np.ndarray:
    method = SegmentOnlineDTW(cycle.shape[1])
    method.begin(cycle, lead)
    for sample in segment:
        method.update(sample)
    return method.end()


def test_each_joints_segment_cost_is_offline_dtw_of_the_segment_and_with_a_lead_the_best_start():
    rng = np.random.default_rng(5)
    cycle, segment, lead = rng.normal(size=(40, 3)), rng.normal(size=(37, 3)), rng.normal(size=(6, 3))
    plain = score(cycle, segment)
    for joint in range(3):
        assert plain.joints[joint] == pytest.approx(dtw(cycle[:, joint], segment[:, joint]), rel=1e-10)
    opened = score(cycle, segment, lead)
    full = np.concatenate([lead, cycle])
    for joint in range(3):
        starts = [dtw(full[i:, joint], segment[:, joint]) for i in range(len(full))]
        assert opened.joints[joint] == pytest.approx(min(starts), rel=1e-10)
        assert opened.delays[joint] == len(lead) - int(np.argmin(starts))


def test_weights_over_identical_joints_give_the_single_joint_cost():
    trial = first_trial("hammer")
    gamma = ZENO_JOINTS.index("elbow_gamma")
    single = score(trial.reference[:60, [gamma]], trial.subject[:60, [gamma]])
    same = score(np.repeat(trial.reference[:60, [gamma]], 4, axis=1), np.repeat(trial.subject[:60, [gamma]], 4, axis=1))
    assert same.weights.tolist() == [0.25] * 4
    assert same.combined == pytest.approx(single.combined, rel=1e-12)


def test_the_recordings_reference_ranges_give_table_1_back():
    hammer = range_weights(first_trial("hammer").reference[:60])
    assert hammer == pytest.approx(TABLE_1_HAMMER, abs=1e-3)
    diagonal = first_trial("diagonal_lift").reference[:60]
    # MIRA's Table 1 lists each joint's range (rad), summing to 2.06: eq. 2's convex weights are their shares
    assert np.ptp(diagonal, axis=0) == pytest.approx(TABLE_1_DIAGONAL, rel=2e-3)
    assert range_weights(diagonal) == pytest.approx(np.array(TABLE_1_DIAGONAL) / sum(TABLE_1_DIAGONAL), abs=1e-3)
    assert range_weights(diagonal, [True, True, True, False])[3] == 0.0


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
    out = []
    op = SODTW(SODTWParams(), emit=lambda port, data, t: out.append((port, data, t)))
    op.setup()
    for time_ns, reference, subject in zip(trial.times, trial.reference, trial.subject):
        for port, position in (("reference", reference), ("subject", subject)):
            op.on_sample(port, Sample(port, port, int(time_ns), {"name": list(ZENO_JOINTS),
                                                                  "position": position.tolist()}, b""))
    costs = [(data["value"], t) for port, data, t in out if port == "cost"]
    wanted = segment_costs(trial.reference, trial.subject)
    assert [t for _, t in costs] == [int(trial.times[k]) for k in (59, 119, 179)]
    assert [c for c, _ in costs] == pytest.approx([r.combined for r in wanted], rel=1e-12)
    gamma = [data["value"] for port, data, _ in out if port == "elbow_gamma"]
    assert gamma == pytest.approx([r.joints[3] for r in wanted], rel=1e-12)
    assert SODTW.ports(SODTWParams())[1] == {"cost": "Scalar", "delay": "Scalar", "weights": "Vector",
                                             **{joint: "Scalar" for joint in ZENO_JOINTS}}
    assert op.counters["segments"] == 3


def test_bad_samples_are_counted_and_bad_parameters_refused_by_name():
    op = SODTW(SODTWParams(joints=["elbow_gamma"]))
    op.setup()
    op.on_sample("subject", Sample("s", "subject", 0, {"name": ["elbow_gamma"], "position": [0.1]}, b""))
    op.on_sample("reference", Sample("r", "reference", 1, {"name": ["elbow_theta"], "position": [0.1]}, b""))
    op.on_sample("reference", Sample("r", "reference", 2, {"name": ["elbow_gamma"], "position": [0.1]}, b""))
    assert (op.counters["unplaced_subject"], op.counters["refused_reference"]) == (1, 1)  # before the reference
    for bad, words in (({"lead_samples": 61}, "lead_samples (61) must be at most cycle_samples (60)"),
                       ({"joints": ["cost"]}, "clash with the outputs"),
                       ({"scored_joints": ["wrist"]}, "scored_joints must be some of joints"),
                       ({"weights": [1.0, 0.0]}, "weights must be 4 numbers")):
        with pytest.raises(ValidationError, match=re.escape(words)):
            SODTWParams(**bad)
    method = SegmentOnlineDTW(2)
    with pytest.raises(RuntimeError, match="call begin"):
        method.update([0.0, 0.0])
    method.begin(np.zeros((5, 2)))
    with pytest.raises(ValueError, match="a sample must have 2 values"):
        method.update([0.0])
