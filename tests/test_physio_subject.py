"""The simulated subject: the recording's model, streamed sample by sample, and the subject_model operator in a
real pipeline (deterministic: two runs, one recording)."""

from __future__ import annotations

import numpy as np
import orjson
import pytest

from conftest import load_text, run
from flowcore.recording import read
from flowcore.testing import OperatorHarness
from operators.physio.subject import SimulatedSubject, StreamingImitation
from operators.physio.subject_model_op import SubjectModelOperator, SubjectModelParams


def _wave(phase):
    phase = np.asarray(phase)
    return np.column_stack([np.sin(2 * np.pi * phase), 0.5 * np.cos(2 * np.pi * phase) + 0.3])


def _subject(seed=4):
    return SimulatedSubject(lag=0.03, gain=0.95, offsets=[0.01, -0.02], skill=1.0, seed=seed)


def test_streamed_the_subject_imitates_as_it_does_a_known_reference_after_one_cycle():
    """Once it has seen a cycle, the streamed subject is the batch one on the analytic reference (the same random
    signals), up to the linear interpolation between reference samples."""
    times = np.arange(180) * 2.0 / 60
    reference = _wave(times / 2.0)
    imitation = StreamingImitation(_subject(), cycle_samples=60, normal_range=[2.0, 1.0])
    streamed = np.array([imitation.update(t, r) for t, r in zip(times, reference)])
    subject = _subject()
    noise = subject.draw_noise()
    batch = np.array(
        [subject.imitate(_wave, [t], [t / 2.0], 1.0, 1.0, [0.0, 0.3], [2.0, 1.0], noise)[0] for t in times]
    )
    assert np.abs(streamed[60:] - batch[60:]).max() < 2e-3
    assert np.abs(streamed - reference).max() > 0.05  # it does not just copy


def test_slow_motion_is_imitated_worse_than_fast():
    errors = {}
    for speed in (0.7, 1.3):
        times = np.arange(600) * 2.0 / speed / 60
        reference = _wave(times * speed / 2.0)
        imitation = StreamingImitation(_subject(), cycle_samples=60)
        angles = np.array([imitation.update(t, r) for t, r in zip(times, reference)])
        errors[speed] = np.sqrt(np.mean((angles - reference)[60:] ** 2))
    assert errors[0.7] > 1.5 * errors[1.3]


@pytest.mark.parametrize(
    "make, says",
    [
        (lambda: SimulatedSubject(0.1, 1.0, [], 1.0), "offsets must be one posture offset per joint"),
        (lambda: SimulatedSubject(0.1, 1.0, [0.0], -1.0), "skill must be >= 0"),
        (lambda: StreamingImitation(_subject(), cycle_samples=1), "cycle_samples must be >= 2"),
        (lambda: StreamingImitation(_subject(), normal_period_s=0), "normal_period_s must be > 0"),
        (lambda: StreamingImitation(_subject(), normal_range=[1.0]), "normal_range must be 2 ranges"),
        (lambda: StreamingImitation(_subject()).update(0.0, [1.0]), "must be 2 finite joint angles"),
        (lambda: _subject().imitate(_wave, [0.0], [0.0], 0.0, 1.0, [0, 0], [1, 1]), "speed must be > 0"),
        (lambda: SubjectModelParams(offsets=[0.0]), "offsets has 1 values; zeno_arm needs 4"),
        (lambda: SubjectModelParams(normal_range=[1.0, 2.0]), "normal_range has 2 values"),
    ],
)
def test_bad_parameters_are_refused_with_what_would_be_right(make, says):
    with pytest.raises(ValueError, match=says):
        make()


def test_the_operator_refuses_and_counts_samples_it_cannot_answer():
    op = OperatorHarness(SubjectModelOperator)
    names = ["shoulder_alpha", "shoulder_beta", "elbow_theta", "elbow_gamma"]
    for time_ns, data in (
        (5, {"name": names[:3], "position": [0.0] * 3}),
        (6, {"name": names, "position": [0.0, 0.0, float("nan"), 0.0]}),
        (7, {"name": names, "position": [0.0] * 4}),
        (7, {"name": names, "position": [0.0] * 4}),
    ):
        op.feed("reference", data, time_ns, as_is=True)  # a NaN among them: past the runtime's check
    assert op.times("subject") == [7 + 1_000_000]
    assert op.counters == {"refused_reference": 2, "refused_out_of_order": 1}


def _pipeline_text(namespace: str, out) -> str:
    """The recording's first trial (hammer, slow, low range: 3 cycles) -> the subject's DFT features per cycle ->
    rnn_reference's next cycle -> the simulated subject."""
    return f"""
name: subject
namespace: {namespace}
record: {{path: '{out}', keys: [robot/reference, robot/subject]}}
operators:
  - name: trials
    type: replay
    params: {{path: recordings/physio.mcap, rate: max, end_s: 8.6, keys: ["physio/hammer/reference",
              "physio/hammer/subject"], remap: {{"physio/hammer/reference": reference,
                                                 "physio/hammer/subject": subject}}}}
  - name: features
    type: dft_features
    inputs: {{reference: reference, subject: subject}}
    outputs: {{features: features}}
  - name: robot
    type: rnn_reference
    params: {{centres: [0.35, 0.2, 0.1, 1.0]}}
    inputs: {{features: features}}
    outputs: {{target: robot/reference}}
  - name: subject
    type: subject_model
    params: {{seed: 3}}
    inputs: {{reference: robot/reference}}
    outputs: {{subject: robot/subject}}
"""


def test_in_a_pipeline_the_subject_answers_each_reference_sample_and_two_runs_record_the_same(tmp_path, namespace):
    recorded = []
    for attempt in range(2):
        out = tmp_path / f"run{attempt}.mcap"
        code, _, runtime = run(load_text(tmp_path, _pipeline_text(f"{namespace}x{attempt}", out), f"p{attempt}.yaml"))
        assert code == 0, runtime.faults
        recorded.append([(m.key.split("/", 1)[1], m.time_ns, m.payload) for m in read(out)])
    assert recorded[0] == recorded[1]
    reference = [(t, orjson.loads(p)["position"]) for key, t, p in recorded[0] if key == "robot/reference"]
    subject = [(t, orjson.loads(p)["position"]) for key, t, p in recorded[0] if key == "robot/subject"]
    assert len(reference) == len(subject) == 3 * 60
    assert [t for t, _ in subject] == [t + 1_000_000 for t, _ in reference]
    gamma = np.array([[r[3], s[3]] for (_, r), (_, s) in zip(reference, subject)])
    assert np.corrcoef(gamma.T)[0, 1] > 0.75  # the subject (slow: unsteady) follows the robot's dominant joint
