"""The ``fuzzy_adapt`` operator: per cycle, the amplitude and frequency scaling of the exercise from its SODTW cost
and the subject's relative range, applied to the cycle's DFT features (the method:
:class:`operators.physio.fuzzy_adapt.FuzzyAdapter`)."""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import ValidationInfo, field_validator

from flowcore import Field, Operator, Params, Sample
from operators.physio.fuzzy_adapt import (
    PAPER_COST_ANCHORS,
    RANGE_ANCHORS,
    Adaptation,
    FuzzyAdapter,
    three_sets_problem,
)

INPUTS = ("cost", "relative_range", "features")


class FuzzyAdaptParams(Params):
    cost_anchors: list[float] = Field(
        list(PAPER_COST_ANCHORS),
        description="easy, typical and hard SODTW costs "
        "(the cost's low/medium/high sets; default: Ashary et al.'s Table 2 fast, normal, "
        "slow means; derive ours with `python -m operators.physio.fuzzy_adapt anchors`)",
    )
    range_anchors: list[float] = Field(list(RANGE_ANCHORS), description="low, normal and high relative ranges")
    amplitude_scales: list[float] = Field([0.7, 1.0, 1.3], description="amplitude scaling of down, keep, up")
    frequency_scales: list[float] = Field([0.7, 1.0, 1.3], description="frequency scaling of down, keep, up")
    harder_amplitude: Literal["up", "down"] = Field(
        "up",
        description="which way the amplitude goes to make the "
        "exercise harder: up (Ashary et al.'s example, MIRA) or down "
        "(Ashary et al.'s text after Table 2)",
    )
    speed_limits: list[float] = Field([0.5, 2.0], description="least and most adapted speed factor")
    range_limits: list[float] = Field(
        [0.5, 1.5],
        description="least and most adapted range of a joint, as a factor of its range in the first features taken",
    )

    @field_validator("cost_anchors", "range_anchors", "amplitude_scales", "frequency_scales")
    @classmethod
    def _three(cls, values: list[float], info: ValidationInfo) -> list[float]:
        problem = three_sets_problem(info.field_name, values)
        if problem:
            raise ValueError(problem)
        return values

    @field_validator("speed_limits", "range_limits")
    @classmethod
    def _limits(cls, limits: list[float]) -> list[float]:
        if len(limits) != 2 or not 0 < limits[0] <= limits[1]:
            raise ValueError(f"give the least and the most, 0 < least <= most, got {limits}")
        return limits


class FuzzyAdaptOperator(Operator):
    """Adapts the exercise to the subject once a cycle: the SODTW ``cost`` and the subject's ``relative_range``
    (``dft_features``) of a cycle go through the papers' Mamdani engine, and its amplitude and frequency scaling
    multiply the cycle's ``features`` (``dft_features``' Vector; each ``<joint>/range`` by the amplitude
    scaling, each ``<joint>/speed`` by the frequency scaling, the range-normalised shape factors unchanged) into
    the ``adapted`` features, the reference generator's next inputs.

    The three inputs of a cycle carry one event time (``sodtw`` and ``dft_features`` cut the same cycles); the
    operator decides once all three of a time have come, and emits at that time: ``adapted`` (Vector, the
    features' names), ``amplitude`` and ``frequency`` (Scalars) and ``decision`` (an Event of kind
    ``adaptation``: its text in words, its data the inputs, memberships and scaling). Wire ``features`` to the
    subject's features (the papers: the network is fed the subject's coefficients, scaled) or to the robot's
    ``reference_features`` (the robot's own exercise, scaled from cycle to cycle). Scaling that repeats from cycle
    to cycle is bounded: the adapted speed factor stays within ``speed_limits``, each joint's adapted range
    within ``range_limits`` times its range in the first features taken.

    Pairing by event time, the operator may take its inputs as they arrive (``order: arrival``): in a closed loop,
    where the cycle's inputs come at one event time from two producers that go no further until the cycle is
    answered, an event-time merge would wait on them for a later time that never comes.

    An input of a time whose others never come is dropped when a later time is complete (counted
    ``unpaired``); features without ``name`` or without ``/range`` and ``/speed`` entries, and a cost or a range
    that is negative, are counted (``refused``) and dropped with their cycle.

    Parameters
    ----------
    cost_anchors, range_anchors, amplitude_scales, frequency_scales, harder_amplitude
        The engine's (:class:`operators.physio.fuzzy_adapt.FuzzyAdapter`).
    speed_limits, range_limits
        Bounds of the adapted features.

    Examples
    --------
    >>> from flowcore.testing import OperatorHarness
    >>> op = OperatorHarness(FuzzyAdaptOperator)
    >>> op.feed("cost", {"value": 21.0}, time_ns=5)
    >>> op.feed("relative_range", {"value": 1.0}, time_ns=5)
    >>> features = {"values": [1.0, 0.2, 1.0, 0.77], "name": ["g/shape_1", "g/shape_2", "g/speed", "g/range"]}
    >>> op.feed("features", features, time_ns=5)
    >>> [round(value, 3) for value in op.emitted[0].data["values"]], op.emitted[-1].data["text"]
    ([1.0, 0.2, 0.7, 1.001], 'cost 21 (low), range x1 (normal): amplitude x1.3, frequency x0.7, harder')

    References
    ----------
    See :class:`operators.physio.fuzzy_adapt.FuzzyAdapter`.
    """

    inputs = {"cost": "Scalar", "relative_range": "Scalar", "features": "Vector"}
    outputs = {"adapted": "Vector", "amplitude": "Scalar", "frequency": "Scalar", "decision": "Event"}
    Params = FuzzyAdaptParams
    counts = {
        "unpaired": "cycles dropped: not all three inputs of their event time came before a later time's did",
        "refused": "cycles refused: features without names, or without /range and /speed entries, or names and "
        "values of unequal length, or a negative cost or range",
        "harder": "cycles adapted to a harder exercise: a frequency scaling below 1 (slower)",
        "easier": "cycles adapted to an easier exercise: a frequency scaling above 1 (faster)",
        "same": "cycles whose frequency scaling was 1: the exercise's speed kept",
    }

    def setup(self) -> None:
        p = self.params
        self.engine = FuzzyAdapter(
            p.cost_anchors, p.range_anchors, p.amplitude_scales, p.frequency_scales, p.harder_amplitude
        )
        self.pending: dict[int, dict] = {}
        self.first_ranges: np.ndarray | None = None

    def on_sample(self, port: str, sample: Sample) -> None:
        inputs = self.pending.setdefault(sample.time_ns, {})
        inputs[port] = sample.data
        if len(inputs) < len(INPUTS):
            return
        del self.pending[sample.time_ns]
        for time_ns in [t for t in self.pending if t < sample.time_ns]:
            del self.pending[time_ns]
            self.count("unpaired")
        self._decide(inputs, sample.time_ns)

    def _decide(self, inputs: dict, time_ns: int) -> None:
        names = inputs["features"].get("name") or []
        values = np.array(inputs["features"]["values"], dtype=float)
        ranges = np.array([name.endswith("/range") for name in names])
        speeds = np.array([name.endswith("/speed") for name in names])
        cost, relative_range = inputs["cost"]["value"], inputs["relative_range"]["value"]
        if len(names) != len(values) or not ranges.any() or not speeds.any() or min(cost, relative_range) < 0:
            self.count("refused")
            return
        decision = self.engine.adapt(cost, relative_range)
        if self.first_ranges is None:
            self.first_ranges = values[ranges].copy()
        adapted = values.copy()
        low, high = self.params.range_limits
        adapted[ranges] = np.clip(
            values[ranges] * decision.amplitude, low * self.first_ranges, high * self.first_ranges
        )
        adapted[speeds] = np.clip(values[speeds] * decision.frequency, *self.params.speed_limits)
        self.emit("adapted", {"values": adapted.tolist(), "name": list(names)}, time_ns)
        self.emit("amplitude", {"value": decision.amplitude}, time_ns)
        self.emit("frequency", {"value": decision.frequency}, time_ns)
        self.emit("decision", {"kind": "adaptation", "text": _in_words(decision), "data": _as_data(decision)}, time_ns)
        self.count(decision.direction)


def _strongest(memberships: dict) -> str:
    return max(memberships, key=memberships.get)


def _in_words(decision: Adaptation) -> str:
    return (
        f"cost {decision.cost:.3g} ({_strongest(decision.cost_memberships)}), range "
        f"x{decision.relative_range:.3g} ({_strongest(decision.range_memberships)}): amplitude "
        f"x{decision.amplitude:.3g}, frequency x{decision.frequency:.3g}, {decision.direction}"
    )


def _as_data(decision: Adaptation) -> dict:
    return {
        "cost": decision.cost,
        "relative_range": decision.relative_range,
        "amplitude": decision.amplitude,
        "frequency": decision.frequency,
        "direction": decision.direction,
        "cost_memberships": decision.cost_memberships,
        "range_memberships": decision.range_memberships,
    }
