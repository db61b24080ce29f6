"""The fuzzy adaptation: the papers' example, the blend of rules between the anchors (both directions of the
amplitude), outputs that move the right way, anchors from a cost distribution, and the operator's pairing, scaling,
events and refusals."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from conftest import load_text
from flowcore.pipeline import PipelineError
from flowcore.testing import OperatorHarness
from operators.physio.fuzzy_adapt import FuzzyAdapter, anchors_from_costs
from operators.physio.fuzzy_adapt_op import FuzzyAdaptOperator, FuzzyAdaptParams

NAMES = ["g/shape_1", "g/shape_2", "g/speed", "g/range"]


def test_the_papers_example_cost_21_gives_amplitude_1_3_and_frequency_0_7():
    decision = FuzzyAdapter().adapt(21.0, 1.0)
    assert (decision.amplitude, decision.frequency) == (pytest.approx(1.3, abs=1e-6), pytest.approx(0.7, abs=1e-6))
    assert decision.direction == "harder"


def triangle(x, centre, width):
    return np.clip(1 - np.abs(x - centre) / width, 0, None)


def mamdani(strengths: dict[float, float]) -> float:
    """The centroid of the union of triangles (centre -> firing strength), each 0.3 wide, each cut at its
    strength: a Mamdani engine's output, computed here apart from scikit-fuzzy."""
    x = np.linspace(0.0, 2.0, 200001)
    union = np.max([np.minimum(strength, triangle(x, centre, 0.3)) for centre, strength in strengths.items()], axis=0)
    return float((x * union).sum() / union.sum())


@pytest.mark.parametrize("cost", [27.0, 30.325, 44.0])
def test_between_the_anchors_the_rules_blend_by_membership_as_the_anchors_say(cost):
    # The paper's anchors 10.9, 36.8, 65: "low" is full up to 23.85 and gone at 36.8, "medium" a triangle 23.85 ->
    # 36.8 -> 50.9, "high" rises from 36.8 to full at 50.9. Between two anchors two rules fire at once, and the
    # output is the centroid of their cut sets: the example at 21 (low alone) cannot tell any of that apart.
    low = float(np.clip((36.8 - cost) / (36.8 - 23.85), 0, 1))
    high = float(np.clip((cost - 36.8) / (50.9 - 36.8), 0, 1))
    medium = float(np.clip(min((cost - 23.85) / (36.8 - 23.85), (50.9 - cost) / (50.9 - 36.8)), 0, 1))
    for harder, up, down in (("up", 1.3, 0.7), ("down", 0.7, 1.3)):
        decision = FuzzyAdapter(harder_amplitude=harder).adapt(cost, 1.0)
        assert decision.cost_memberships == pytest.approx({"low": low, "medium": medium, "high": high}, abs=1e-6)
        # rule 1 (low: amplitude to the harder side), 4 (medium: keep), 5 (high: amplitude to the easier side)
        assert decision.amplitude == pytest.approx(mamdani({up: low, 1.0: medium, down: high}), abs=2e-3), harder
        assert decision.frequency == pytest.approx(mamdani({0.7: low, 1.0: medium, 1.3: high}), abs=2e-3), harder
    assert cost != 30.325 or FuzzyAdapter().adapt(cost, 1.0).amplitude == pytest.approx(1.15, abs=2e-3)


def test_a_higher_cost_makes_it_easier_step_by_step_and_a_short_range_is_not_asked_for_more():
    engine = FuzzyAdapter()
    costs = np.linspace(0, 130, 27)
    decisions = [engine.adapt(cost, 1.0) for cost in costs]
    amplitudes, frequencies = [d.amplitude for d in decisions], [d.frequency for d in decisions]
    assert np.all(np.diff(amplitudes) <= 1e-9) and np.all(np.diff(frequencies) >= -1e-9)
    assert amplitudes[0] > 1.25 and frequencies[0] < 0.75  # low cost: larger and slower
    assert amplitudes[-1] < 0.75 and frequencies[-1] > 1.25  # high cost: smaller and faster
    assert engine.adapt(36.8, 1.0).direction == "same"
    short = engine.adapt(21.0, 0.85)
    assert short.amplitude == pytest.approx(1.0, abs=1e-6) and short.frequency == pytest.approx(0.7, abs=1e-6)


def test_anchors_scale_the_engine_to_another_cost_unit():
    paper = FuzzyAdapter().adapt(21.0, 1.0)
    ours = FuzzyAdapter(cost_anchors=(0.0109, 0.0368, 0.065)).adapt(0.021, 1.0)
    assert ours.amplitude == pytest.approx(paper.amplitude, abs=1e-6)
    assert anchors_from_costs([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]) == pytest.approx((2.0, 4.0, 6.0))
    with pytest.raises(ValueError, match="do not increase"):
        anchors_from_costs([1.0, 1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="three increasing numbers"):
        FuzzyAdapter(cost_anchors=(3.0, 2.0, 1.0))
    with pytest.raises(ValueError, match=r"FuzzyAdapter: cost_anchors\[0\] is -1.0: .* finite and >= 0"):
        FuzzyAdapter(cost_anchors=(-1.0, 2.0, 3.0))
    with pytest.raises(ValueError, match=r"FuzzyAdapter: frequency_scales\[2\] is nan: .* finite and > 0"):
        FuzzyAdapter(frequency_scales=(0.7, 1.0, float("nan")))
    with pytest.raises(ValueError, match="finite and >= 0"):
        FuzzyAdapter().adapt(float("nan"), 1.0)


def feed(op, time_ns: int, cost: float, relative_range: float, values) -> None:
    op.feed("cost", {"value": cost}, time_ns)
    op.feed("relative_range", {"value": relative_range}, time_ns)
    op.feed("features", {"values": values, "name": NAMES}, time_ns)


def test_the_operator_scales_range_and_speed_once_a_cycle_within_its_limits_and_says_so():
    op = OperatorHarness(FuzzyAdaptOperator, range_limits=[0.5, 1.4])
    out = op.emitted
    feed(op, 10, 21.0, 1.0, [1.0, 0.2, 1.0, 0.5])
    feed(op, 20, 21.0, 1.0, [1.0, 0.2, 1.0, 0.55])
    feed(op, 30, 80.0, 1.0, [1.0, 0.2, 1.0, 0.5])
    adapted = [(data["values"], t) for port, data, t in out if port == "adapted"]
    assert [t for _, t in adapted] == [10, 20, 30]
    assert adapted[0][0] == pytest.approx([1.0, 0.2, 0.7, 0.65])
    assert adapted[1][0][3] == pytest.approx(0.7)  # 0.55 x 1.3, held at 1.4 x the first range
    assert adapted[2][0] == pytest.approx([1.0, 0.2, 1.3, 0.35])
    events = [data for port, data, _ in out if port == "decision"]
    assert [event["data"]["direction"] for event in events] == ["harder", "harder", "easier"]
    assert events[2]["text"] == "cost 80 (high), range x1 (normal): amplitude x0.7, frequency x1.3, easier"
    assert (op.counters["harder"], op.counters["easier"]) == (2, 1)


def test_the_operator_drops_what_cannot_be_paired_or_used_and_refuses_bad_parameters():
    op = OperatorHarness(FuzzyAdaptOperator)
    op.feed("cost", {"value": 21.0}, 5)  # its cycle's other inputs never come
    feed(op, 10, 21.0, 1.0, [1.0, 0.2, 1.0, 0.5])
    op.feed("cost", {"value": 21.0}, 20)
    op.feed("relative_range", {"value": 1.0}, 20)
    op.feed("features", {"values": [1.0, 2.0]}, 20)  # no names
    assert op.counters["unpaired"] == 1 and op.counters["refused"] == 1 and len(op.output("adapted")) == 1
    for bad, words in (
        ({"cost_anchors": [1.0, 1.0, 2.0]}, "three increasing numbers"),
        ({"speed_limits": [2.0, 1.0]}, "0 < least <= most"),
        ({"amplitude_scales": [1.0, 1.3]}, "three increasing numbers"),
    ):
        with pytest.raises(ValidationError, match=words):
            FuzzyAdaptParams(**bad)


def test_a_pipeline_with_a_negative_anchor_or_a_zero_scale_is_refused_naming_the_parameter_and_value(tmp_path):
    text = """\
name: bad
operators:
  - name: adapt
    type: fuzzy_adapt
    params: {cost_anchors: [-1.0, 2.0, 3.0], amplitude_scales: [0.0, 1.0, 1.3]}
    inputs: {cost: c, relative_range: r, features: f}
"""
    with pytest.raises(PipelineError) as caught:
        load_text(tmp_path, text)
    problems = [str(problem) for problem in caught.value.problems]
    assert len(problems) == 2, problems
    assert ":5: operator 'adapt' (fuzzy_adapt): parameter 'cost_anchors'" in problems[0]
    assert "cost_anchors[0] is -1.0: each of cost_anchors must be finite and >= 0" in problems[0]
    assert "parameter 'amplitude_scales'" in problems[1] and "amplitude_scales[0] is 0.0" in problems[1]
    assert "must be finite and > 0" in problems[1]
