"""Kalman fusion (operators/teaching/kalman_fusion*.py): equal to filterpy per joint on the teaching recording, the
bias state, dropouts, the operator in a pipeline against the truth, and bad parameters."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import orjson
import pytest
from pydantic import ValidationError

from conftest import load_text, run
from flowcore.recording import read
from flowcore.testing import OperatorHarness
from operators.teaching.kalman_fusion import FilterpyFusion, KalmanFusion, fuse
from operators.teaching.kalman_fusion_op import KINECT_ANGLE_VARIANCE, KalmanFusionOperator, KalmanFusionParams
from operators.teaching.streams import read_fusion_streams

RECORDING = Path(__file__).resolve().parent.parent / "recordings" / "teaching.mcap"
Q, QB, P_BIAS = 1e-4, 1e-5, 1e-3


@pytest.fixture(scope="module")
def streams():
    return read_fusion_streams(RECORDING)


@pytest.mark.parametrize("with_bias", [False, True])
def test_fusion_equals_one_filterpy_filter_per_joint_on_the_recording(streams, with_bias):
    args = (streams["kinect_s"], streams["kinect"], streams["myo_s"], streams["myo"])
    params = (KINECT_ANGLE_VARIANCE, Q, QB if with_bias else None, P_BIAS)
    baseline = FilterpyFusion(*params)
    assert len(baseline.filters) == 5  # one filterpy KalmanFilter per joint
    ours, theirs = fuse(KalmanFusion(*params), *args), fuse(baseline, *args)
    for name in ("angle", "rate", "variance"):
        np.testing.assert_allclose(ours[name], theirs[name], rtol=0, atol=1e-12)


def test_a_bias_state_removes_a_constant_gyro_bias():
    rng = np.random.default_rng(1)
    velocity_times, angle_times = np.arange(0, 60, 0.02), np.arange(0.007, 60, 1 / 30)
    true_rate = lambda t: 0.8 * np.cos(0.8 * t)  # noqa: E731
    velocities = (true_rate(velocity_times) + 0.05 + rng.normal(0, 0.05, velocity_times.size))[:, None]
    angles = (np.sin(0.8 * angle_times) + rng.normal(0, 0.1, angle_times.size))[:, None]
    errors = {}
    for bias_noise in (None, 1e-6):
        fusion = KalmanFusion(0.01, 1e-4, bias_noise, joints=1)
        fused = fuse(fusion, angle_times, angles, velocity_times, velocities)["angle"][:, 0]
        errors[bias_noise] = fused[angle_times > 20] - np.sin(0.8 * angle_times[angle_times > 20])
        if bias_noise is not None:
            assert fusion.bias[0] == pytest.approx(0.05, abs=0.01)
    assert abs(np.mean(errors[1e-6])) < 0.1 * abs(np.mean(errors[None]))
    assert np.sqrt(np.mean(errors[1e-6] ** 2)) < np.sqrt(np.mean(errors[None] ** 2))


def test_a_dropped_angle_is_prediction_only_for_its_joint():
    fusion = KalmanFusion([0.01, 0.02], 1e-4, 1e-5)
    fusion.predict(0.0, velocity=[0.3, -0.2])
    fusion.update(0.01, [0.1, 0.2])
    fusion.update(0.05, [0.12, 0.19])
    predicted_only = KalmanFusion([0.01, 0.02], 1e-4, 1e-5)
    predicted_only.state = fusion.state.copy()
    predicted_only.time_s = fusion.time_s
    fusion.update(0.08, [0.14, np.nan])
    predicted_only.predict(0.08)
    assert fusion.state[:, 1].tolist() == predicted_only.state[:, 1].tolist()
    assert fusion.angle[0] != predicted_only.angle[0] and fusion.variance[0] < predicted_only.variance[0]
    before = fusion.variance[1]
    fusion.predict(0.5)
    assert fusion.variance[1] > before
    assert fusion.angle[1] == pytest.approx(predicted_only.angle[1] + 0.42 * fusion.rate[1], rel=1e-12)


def test_the_operator_predicts_through_a_message_that_lacks_a_joint():
    op = OperatorHarness(KalmanFusionOperator, joints=["a", "b"], measurement_noise=[0.01, 0.02], emit_on="velocity")
    op.feed("velocity", {"name": ["b", "a"], "velocity": [1.0, 0.0]}, 0)
    assert op.counters["before_first_angle"] == 1 and not op.emitted
    op.feed("angles", {"name": ["a", "b"], "position": [0.1, 0.2]}, 0)
    op.feed("angles", {"name": ["a"], "position": [0.1]}, 100_000_000)
    op.feed("velocity", {"name": ["a", "b"], "velocity": [0.0, 0.0]}, 200_000_000)
    (state,) = op.data("fused")
    assert state["name"] == ["a", "b"]
    assert state["position"][1] == pytest.approx(0.2 + 0.2 * 1.0, rel=1e-9)  # b only predicted, at 1 rad/s
    assert state["effort"][1] > state["effort"][0]
    assert op.counters["joints_missing"] == 1


def test_the_operator_counts_and_drops_a_sample_earlier_than_the_last():
    op = OperatorHarness(KalmanFusionOperator, joints=["a"], measurement_noise=0.01)
    op.feed("angles", {"name": ["a"], "position": [0.1]}, 1_000_000_000)
    op.feed("velocity", {"name": ["a"], "velocity": [5.0]}, 500_000_000)
    op.feed("angles", {"name": ["a"], "velocity": [0.1]}, 1_000_000_000)
    assert op.counters["late_velocity"] == 1 and op.counters["refused_position"] == 1
    assert op.operator.fusion.rate.tolist() == [0.0]


def test_the_pipeline_fuses_the_recording_well_below_the_kinect_error(tmp_path, namespace, streams):
    out = tmp_path / "fused.mcap"
    text = f"""
name: fusion
namespace: {namespace}
record: {{path: '{out}', keys: [fused/joint_angles]}}
operators:
  - name: demonstration
    type: replay
    params: {{path: '{RECORDING}', rate: max, keys: [teaching/kinect/joint_angles, teaching/myo/joint_velocity]}}
    outputs: {{teaching/kinect/joint_angles: kinect/joint_angles, teaching/myo/joint_velocity: myo/joint_velocity}}
  - name: fusion
    type: kalman_fusion
    inputs: {{angles: kinect/joint_angles, velocity: myo/joint_velocity}}
    outputs: {{fused: fused/joint_angles}}
"""
    code, _, runtime = run(load_text(tmp_path, text))
    assert code == 0, runtime.faults
    fused = [(m.time_ns, orjson.loads(m.payload)) for m in read(out)]
    assert len(fused) == len(streams["kinect"])  # one estimate per angle sample, at its time
    times = np.array([t for t, _ in fused])
    assert np.allclose((times - times[0]) * 1e-9, streams["kinect_s"], rtol=0, atol=1e-9)
    positions = np.array([data["position"] for _, data in fused])
    fused_rmse = np.sqrt(np.mean((positions - streams["truth"]) ** 2, axis=0))
    kinect_rmse = np.sqrt(np.mean((streams["kinect"] - streams["truth"]) ** 2, axis=0))
    assert np.all(fused_rmse < 0.35 * kinect_rmse), (np.degrees(fused_rmse), np.degrees(kinect_rmse))
    assert all(min(data["effort"]) > 0 for _, data in fused)


@pytest.mark.parametrize(
    "params, message",
    [
        ({"measurement_noise": [0.1, 0.2]}, r"measurement_noise must be one number or 5 \(one per joint\)"),
        ({"process_noise": -1.0}, "process_noise must be finite and >= 0"),
        ({"measurement_noise": 0.0}, "measurement_noise must be > 0"),
        ({"bias_noise": [1e-5] * 4}, r"bias_noise must be one number or 5"),
        ({"joints": []}, "joints"),
        ({"emit_on": "kinect"}, "emit_on"),
    ],
)
def test_bad_params_name_the_parameter(params, message):
    with pytest.raises(ValidationError, match=message):
        KalmanFusionParams(**params)


def test_bad_method_input_is_refused():
    fusion = KalmanFusion(0.01, 1e-4, joints=2)
    with pytest.raises(ValueError, match=r"angles must have shape \(2,\) \(one per joint\), got \(3,\)"):
        fusion.update(0.0, [0.0, 0.0, 0.0])
    fusion.update(1.0, [0.0, 0.0])
    with pytest.raises(ValueError, match="time goes back from 1.0 s to 0.5 s"):
        fusion.predict(0.5, velocity=[0.0, 0.0])
    with pytest.raises(ValueError, match="give joints, or one value per joint"):
        KalmanFusion(0.01, 1e-4)
