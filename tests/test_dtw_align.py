"""DTW alignment of demonstrations (operators/teaching/dtw_align*.py): the method, the operator's segmentation and
outputs, the fused teaching recording aligned in a pipeline, and bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import orjson
import pytest
from pydantic import ValidationError

from conftest import load_text, run
from flowcore.recording import read
from flowcore.testing import OperatorHarness
from operators.dtw import dtw
from operators.teaching.dtw_align import align_demonstrations, align_to, choose_reference
from operators.teaching.dtw_align_op import DTWAlignOperator, DTWAlignParams
from operators.teaching.streams import read_events

RECORDING = Path(__file__).resolve().parent.parent / "recordings" / "teaching.mcap"


def move(samples: int, warp: float = 0.0, gain: float = 1.0) -> np.ndarray:
    """A 2-joint move over ``samples`` samples with a speed profile warped by ``warp`` (as the recording's)."""
    tau = np.linspace(0, 1, samples)
    phase = tau + warp * np.sin(2 * np.pi * tau) / (2 * np.pi)
    return gain * np.stack([np.sin(np.pi * phase), 1 - np.cos(np.pi * phase)], axis=1)


def test_a_stretched_copy_aligns_back_onto_its_original_exactly():
    reference = move(40)
    stretched = np.repeat(reference, np.random.default_rng(0).integers(1, 4, 40), axis=0)
    aligned, cost = align_to(reference, stretched)
    assert cost == 0.0
    np.testing.assert_allclose(aligned, reference, rtol=1e-15, atol=0)


def test_demonstrations_come_out_of_the_reference_length_and_closer_to_it_than_resampled_in_time():
    demos = [move(n, warp) for n, warp in [(50, 0.4), (61, -0.3), (45, 0.0), (70, 0.45)]] + [move(55, 0.0, 1.6)]
    alignment = align_demonstrations(demos)
    assert alignment.reference == 2  # the unwarped one; the fifth, of larger amplitude, is the outlier
    assert np.allclose(alignment.costs, alignment.costs.T) and not np.isnan(alignment.costs).any()
    reference = demos[alignment.reference]
    np.testing.assert_array_equal(alignment.aligned[alignment.reference], reference)
    for demo, aligned in zip(demos[:4], alignment.aligned[:4]):
        assert aligned.shape == reference.shape
        by_time = np.stack(
            [np.interp(np.linspace(0, 1, len(reference)), np.linspace(0, 1, len(demo)), demo[:, j]) for j in range(2)],
            axis=1,
        )
        assert np.abs(aligned - reference).max() <= np.abs(by_time - reference).max()
    assert np.abs(alignment.aligned[0] - reference).max() < 0.1


def test_the_reference_rules():
    demos = [move(30), move(50, 0.3), move(40, -0.2)]
    assert choose_reference(demos, "longest")[0] == 1
    index, costs = choose_reference(demos, "first")
    assert index == 0 and np.isnan(costs[0, 1])
    index, costs = choose_reference(demos, "medoid")
    assert index == int(np.argmin([sum(dtw(a, b) for b in demos) for a in demos]))


def test_along_the_path_two_demonstrations_come_out_as_their_warping_path():
    reference, other = move(40, -0.4), move(55, 0.4)
    alignment = align_demonstrations([reference, other], rule="first", time_base="path")
    _, path = dtw(reference, other, return_path=True)
    assert len(path) > len(other)  # longer than either demonstration
    np.testing.assert_array_equal(alignment.reference_index, path[:, 0])
    np.testing.assert_array_equal(alignment.aligned[0], reference[path[:, 0]])
    np.testing.assert_array_equal(alignment.aligned[1], other[path[:, 1]])


def test_along_the_paths_each_reference_sample_gets_the_most_steps_any_demonstration_matches_with_it():
    demos = [move(n, warp) for n, warp in [(30, 0.45), (61, -0.45), (45, 0.0), (90, 0.45)]]
    alignment = align_demonstrations(demos, time_base="path")
    counts = np.array([np.bincount(path[:, 0], minlength=len(demos[alignment.reference])) for path in alignment.paths])
    slots = counts.max(axis=0)
    np.testing.assert_array_equal(np.bincount(alignment.reference_index), slots)
    assert len(alignment.reference_index) > max(len(path) for path in alignment.paths)
    for demo, path, count, aligned in zip(demos, alignment.paths, counts, alignment.aligned):
        assert aligned.shape == (slots.sum(), 2)
        for i in np.flatnonzero(count == slots):  # as many steps as matched samples: those samples, in order
            np.testing.assert_array_equal(aligned[alignment.reference_index == i], demo[path[path[:, 0] == i, 1]])
        for i in np.flatnonzero(count == 1):  # one matched sample fills all the steps
            assert np.all(aligned[alignment.reference_index == i] == demo[path[path[:, 0] == i, 1]])
        for i in np.flatnonzero((count > 1) & (count < slots)):  # spread over the steps, linearly in path order
            matched = demo[path[path[:, 0] == i, 1]]
            at = np.linspace(0, len(matched) - 1, slots[i])
            spread = np.stack([np.interp(at, np.arange(len(matched)), matched[:, j]) for j in range(2)], axis=1)
            np.testing.assert_allclose(aligned[alignment.reference_index == i], spread, rtol=0, atol=1e-15)
    assert any(((count > 1) & (count < slots)).any() for count in counts)
    for applied, aligned in zip(alignment.apply(demos), alignment.aligned):
        np.testing.assert_array_equal(applied, aligned)


def feed(op: OperatorHarness, samples, events=()):
    """Samples ``(t, positions)`` and events ``(t, kind)`` in time order, events first at equal times (their port
    comes first)."""
    merged = sorted([(t, 0, kind) for t, kind in events] + [(t, 1, p) for t, p in samples], key=lambda x: x[:2])
    for t, is_joint, what in merged:
        if is_joint:
            op.feed("joints", {"name": ["a", "b"], "position": list(what)}, t)
        else:
            op.feed("events", {"kind": what}, t)


def collected(**params):
    op = OperatorHarness(DTWAlignOperator, **params)
    return op, op.emitted


def test_events_cut_the_demonstrations_and_the_outputs_follow_the_last_sample():
    op, out = collected()
    first, second = move(20), move(30, 0.3)
    samples = [(100 + k, p) for k, p in enumerate(first)] + [(200 + k, p) for k, p in enumerate(second)]
    samples += [(90, (9.0, 9.0)), (300, (9.0, 9.0))]  # before and after the demonstrations
    feed(
        op,
        sorted(samples, key=lambda s: s[0]),
        [
            (100, "demonstration_start"),
            (120, "demonstration_end"),
            (200, "demonstration_start"),
            (230, "demonstration_end"),
        ],
    )
    op.end()
    events = [(data, t) for port, data, t in out if port == "demonstrations"]
    assert [data["data"]["index"] for data, _ in events] == [0, 1]
    reference = events[0][0]["data"]["reference"]
    steps = (20, 30)[reference]
    assert [data["data"]["samples"] for data, _ in events] == [steps, steps]
    assert [
        (data["data"]["start_ns"], data["data"]["end_ns"], data["data"]["source_samples"]) for data, _ in events
    ] == [(100, 119, 20), (200, 229, 30)]
    aligned = [(data, t) for port, data, t in out if port == "aligned"]
    assert len(aligned) == 2 * steps and all(data["name"] == ["a", "b"] for data, _ in aligned)
    times = [t for _, _, t in out]
    assert times[0] == 300 and times == sorted(times) and events[1][1] == aligned[steps][1]
    assert op.counters["outside"] == 2 and op.counters["demonstrations"] == 2


def test_the_path_time_base_sends_the_expanded_demonstrations_over_the_reference_duration():
    op, out = collected(time_base="path")
    first, second = move(20), move(30, 0.3)
    samples = [(100 + k, p) for k, p in enumerate(first)] + [(200 + 2 * k, p) for k, p in enumerate(second)]
    feed(
        op,
        samples,
        [
            (100, "demonstration_start"),
            (120, "demonstration_end"),
            (200, "demonstration_start"),
            (260, "demonstration_end"),
        ],
    )
    op.end()
    events = [data["data"] for port, data, _ in out if port == "demonstrations"]
    reference = events[0]["reference"]
    _, path = dtw((first, second)[reference], (second, first)[reference], return_path=True)
    assert [event["samples"] for event in events] == [len(path)] * 2
    assert events[reference]["reference_index"] == path[:, 0].tolist()
    assert "reference_index" not in events[1 - reference]
    times = [t for port, _, t in out if port == "aligned"]
    assert len(times) == 2 * len(path)
    duration = (19, 58)[reference]
    assert times[len(path) - 1] - times[0] == (len(path) - 1) * (duration // (len(path) - 1))


def test_gaps_cut_the_demonstrations_and_a_count_aligns_before_the_end():
    op, out = collected(segment_by="gaps", gap_s=1e-6, demonstrations=2, min_samples=3)
    runs = [move(10), move(2), move(12, 0.2), move(11, -0.2)]
    start, samples = 0, []
    for demo in runs:
        samples += [(start + 1000 * k, p) for k, p in enumerate(demo)]
        start += 1000 * len(demo) + 10_000
    feed(op, samples)
    assert (
        op.counters["too_short"] == 1 and op.operator.aligned
    )  # the third run's first sample closed the second complete one
    assert [data["data"]["source_samples"] for port, data, _ in out if port == "demonstrations"] == [10, 12]
    assert op.counters["after_alignment"] == 11
    emitted = len(out)
    op.end()
    assert len(out) == emitted


def test_the_fused_recording_aligns_into_18_demonstrations_of_equal_length(tmp_path, namespace):
    out = tmp_path / "aligned.mcap"
    text = f"""
name: align
namespace: {namespace}
record: {{path: '{out}', keys: [fused/joint_angles, aligned/joint_angles, aligned/demonstrations]}}
operators:
  - name: demonstration
    type: replay
    params: {{path: '{RECORDING}', rate: max,
              keys: [teaching/kinect/joint_angles, teaching/myo/joint_velocity, teaching/events]}}
    outputs: {{teaching/kinect/joint_angles: kinect/joint_angles, teaching/myo/joint_velocity: myo/joint_velocity,
               teaching/events: events}}
  - name: fusion
    type: kalman_fusion
    inputs: {{angles: kinect/joint_angles, velocity: myo/joint_velocity}}
    outputs: {{fused: fused/joint_angles}}
  - name: align
    type: dtw_align
    inputs: {{joints: fused/joint_angles, events: events}}
    outputs: {{aligned: aligned/joint_angles, demonstrations: aligned/demonstrations}}
"""
    code, _, runtime = run(load_text(tmp_path, text))
    assert code == 0, runtime.faults
    channels: dict[str, list] = {}
    for message in read(out):
        channels.setdefault(message.key.split("/", 1)[1], []).append((message.time_ns, orjson.loads(message.payload)))
    events = [data for _, data in channels["aligned/demonstrations"]]
    recorded = [data for _, data in read_events(RECORDING, "teaching/events") if data["kind"] == "demonstration_start"]
    assert [event["data"]["index"] for event in events] == list(range(18)) == [e["data"]["index"] for e in recorded]
    steps = events[0]["data"]["samples"]
    assert {event["data"]["samples"] for event in events} == {steps}
    assert len(channels["aligned/joint_angles"]) == 18 * steps
    aligned = np.array([data["position"] for _, data in channels["aligned/joint_angles"]]).reshape(18, steps, 5)
    reference = aligned[events[0]["data"]["reference"]]
    fused_times = np.array([t for t, _ in channels["fused/joint_angles"]])
    fused = np.array([data["position"] for _, data in channels["fused/joint_angles"]])
    by_time = []  # each fused demonstration resampled linearly in time onto the reference's length
    for event in events:
        demo = fused[(fused_times >= event["data"]["start_ns"]) & (fused_times <= event["data"]["end_ns"])]
        assert len(demo) == event["data"]["source_samples"]
        grid, own = np.linspace(0, 1, steps), np.linspace(0, 1, len(demo))
        by_time.append(np.stack([np.interp(grid, own, demo[:, j]) for j in range(5)], axis=1))
    spread = {
        name: np.sqrt(np.mean((np.array(demos) - reference) ** 2))
        for name, demos in (("aligned", aligned), ("by_time", by_time))
    }
    assert spread["aligned"] < 0.6 * spread["by_time"], spread


@pytest.mark.parametrize(
    "params, name",
    [
        ({"window": 0}, "window"),
        ({"min_samples": 1}, "min_samples"),
        ({"segment_by": "pauses"}, "segment_by"),
        ({"reference": "median"}, "reference"),
        ({"demonstrations": 0}, "demonstrations"),
        ({"gap_s": 0}, "gap_s"),
        ({"time_base": "medoid"}, "time_base"),
    ],
)
def test_bad_params_name_the_parameter(params, name):
    with pytest.raises(ValidationError, match=name):
        DTWAlignParams(**params)


def test_bad_demonstrations_are_refused():
    with pytest.raises(ValueError, match="no demonstrations to align"):
        align_demonstrations([])
    with pytest.raises(ValueError, match=r"different numbers of channels \[2, 3\]"):
        align_demonstrations([np.zeros((4, 2)), np.zeros((5, 3))])
    with pytest.raises(ValueError, match="rule must be one of medoid, longest, first"):
        choose_reference([np.zeros((4, 2))], "median")
    with pytest.raises(ValueError, match="time_base must be reference or path; got 'medoid'"):
        align_demonstrations([np.zeros((4, 2))], time_base="medoid")
    with pytest.raises(ValueError, match=r"the sequences have \[3\] samples, the demonstrations \[4\]"):
        align_demonstrations([np.zeros((4, 2))]).apply([np.zeros((3, 2))])
    op, out = collected(segment_by="gaps")
    op.feed("joints", {"name": ["a"], "position": [0.0]}, 0)
    op.feed("joints", {"name": ["b"], "position": [0.0]}, 1)
    op.feed("joints", {"name": ["a"], "velocity": [0.0]}, 2)
    op.end()
    assert op.counters["refused"] == 2 and op.counters["too_short"] == 1 and op.counters["no_demonstrations"] == 1
    assert out == []
