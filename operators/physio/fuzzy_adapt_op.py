"""The ``fuzzy_adapt`` operator: per cycle, the amplitude and frequency scaling of the exercise from its SODTW cost
and the subject's relative range (the method: :class:`operators.physio.fuzzy_adapt.FuzzyAdapter`)."""

from __future__ import annotations

from pydantic import field_validator

from flowcore import Field, Operator, Params, Sample
from operators.physio.fuzzy_adapt import PAPER_COST_ANCHORS, RANGE_ANCHORS, Adaptation, FuzzyAdapter


class FuzzyAdaptParams(Params):
    cost_anchors: list[float] = Field(list(PAPER_COST_ANCHORS), description="easy, typical and hard SODTW costs "
                                      "(the cost's low/medium/high sets; default: Ashary et al.'s Table 2 fast, normal, "
                                      "slow means; derive ours with `python -m operators.physio.fuzzy_adapt anchors`)")
    range_anchors: list[float] = Field(list(RANGE_ANCHORS), description="low, normal and high relative ranges")
    amplitude_scales: list[float] = Field([0.7, 1.0, 1.3], description="amplitude scaling of down, keep, up")
    frequency_scales: list[float] = Field([0.7, 1.0, 1.3], description="frequency scaling of down, keep, up")

    @field_validator("cost_anchors", "range_anchors", "amplitude_scales", "frequency_scales")
    @classmethod
    def _three(cls, values: list[float]) -> list[float]:
        if len(values) != 3 or not all(a < b for a, b in zip(values, values[1:])):
            raise ValueError(f"give three increasing numbers (low, middle, high), got {values}")
        return values


class FuzzyAdapt(Operator):
    """Adapts the exercise to the subject once a cycle: the SODTW ``cost`` (``sodtw``) and the subject's
    ``relative_range`` (``dft_features``: its range over the robot's) of a cycle go through the papers' Mamdani
    engine, whose amplitude and frequency scaling go out as ``adaptation`` (a Vector named ``amplitude``,
    ``frequency``: what ``rnn_reference`` scales the next cycle's range and speed factor by) and ``decision`` (an
    Event of kind ``adaptation``: the decision in words, and in its data the inputs, their memberships, the scaling
    and whether it makes the exercise harder, easier or keeps it).

    The two inputs of a cycle carry one event time (``sodtw`` and ``dft_features`` cut the same cycles); the
    operator decides once both of a time have come, and emits at that time. An input of a time whose other never
    comes is dropped when a later time is complete (counted ``unpaired``); a negative cost or range is counted
    (``refused``) and dropped with its cycle. The run summary counts the decisions by direction.

    Parameters
    ----------
    cost_anchors, range_anchors, amplitude_scales, frequency_scales
        The engine's (:class:`operators.physio.fuzzy_adapt.FuzzyAdapter`).

    Examples
    --------
    >>> out = []
    >>> op = FuzzyAdapt(FuzzyAdaptParams(), emit=lambda port, data, t: out.append((port, data)))
    >>> op.setup()
    >>> op.on_sample("cost", Sample("c", "cost", 5, {"value": 21.0}, b""))
    >>> op.on_sample("relative_range", Sample("r", "relative_range", 5, {"value": 1.0}, b""))
    >>> [round(value, 3) for value in out[0][1]["values"]], out[1][1]["text"]
    ([1.3, 0.7], 'cost 21 (low), range x1 (normal): amplitude x1.3, frequency x0.7, harder')

    References
    ----------
    See :class:`operators.physio.fuzzy_adapt.FuzzyAdapter`.
    """

    inputs = {"cost": "Scalar", "relative_range": "Scalar"}
    outputs = {"adaptation": "Vector", "decision": "Event"}
    Params = FuzzyAdaptParams

    def setup(self) -> None:
        p = self.params
        self.engine = FuzzyAdapter(p.cost_anchors, p.range_anchors, p.amplitude_scales, p.frequency_scales)
        self.pending: dict[int, dict] = {}

    def on_sample(self, port: str, sample: Sample) -> None:
        inputs = self.pending.setdefault(sample.time_ns, {})
        inputs[port] = sample.data["value"]
        if len(inputs) < len(self.inputs):
            return
        del self.pending[sample.time_ns]
        for time_ns in [t for t in self.pending if t < sample.time_ns]:
            del self.pending[time_ns]
            self.count("unpaired")
        if min(inputs.values()) < 0:
            self.count("refused")
            return
        decision = self.engine.adapt(inputs["cost"], inputs["relative_range"])
        self.emit("adaptation", {"values": [decision.amplitude, decision.frequency],
                                 "name": ["amplitude", "frequency"]}, sample.time_ns)
        self.emit("decision", {"kind": "adaptation", "text": _in_words(decision), "data": _as_data(decision)},
                  sample.time_ns)
        self.count(decision.direction)


def _strongest(memberships: dict) -> str:
    return max(memberships, key=memberships.get)


def _in_words(decision: Adaptation) -> str:
    return (f"cost {decision.cost:.3g} ({_strongest(decision.cost_memberships)}), range "
            f"x{decision.relative_range:.3g} ({_strongest(decision.range_memberships)}): amplitude "
            f"x{decision.amplitude:.3g}, frequency x{decision.frequency:.3g}, {decision.direction}")


def _as_data(decision: Adaptation) -> dict:
    return {"cost": decision.cost, "relative_range": decision.relative_range, "amplitude": decision.amplitude,
            "frequency": decision.frequency, "direction": decision.direction,
            "cost_memberships": decision.cost_memberships, "range_memberships": decision.range_memberships}
