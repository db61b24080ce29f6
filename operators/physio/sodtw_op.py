"""The ``sodtw`` operator: the segment online DTW cost of each cycle of a subject's imitation of the robot, per joint
and combined over the joints (the method: :class:`operators.physio.sodtw.SegmentOnlineDTW`)."""

from __future__ import annotations

from typing import Literal

from pydantic import model_validator

from flowcore import Field
from operators.physio.cycles_op import CycleOperator, CycleParams
from operators.physio.segments import Segment

FIXED_OUTPUTS = {"cost": "Scalar", "delay": "Scalar", "weights": "Vector"}


class SODTWParams(CycleParams):
    lead_samples: int = Field(
        10,
        ge=0,
        description="reference samples before each cycle that the subject's first "
        "sample may match for free (the open beginning); 0: none",
    )
    scored_joints: list[str] | None = Field(
        None,
        description="joints in the combined cost (default: all joints); "
        "Ashary et al. score the hammer on elbow_gamma alone",
    )
    weights: list[float] | None = Field(
        None, description="fixed eq. 2 weights, one per joint (normalised to sum 1); default: each cycle's range shares"
    )
    local_cost: Literal["norm", "squared"] = Field(
        "norm",
        description="eq. 1's local cost: the norm of the difference (the papers', costs in rad) or its square (rad^2)",
    )

    @model_validator(mode="after")
    def _consistent(self) -> "SODTWParams":
        if self.lead_samples > self.cycle_samples:
            raise ValueError(f"lead_samples ({self.lead_samples}) must be at most cycle_samples ({self.cycle_samples})")
        clashing = sorted(set(self.joints) & set(FIXED_OUTPUTS))
        if clashing:
            raise ValueError(f"joints {clashing} clash with the outputs {sorted(FIXED_OUTPUTS)}: rename them")
        unknown = sorted(set(self.scored_joints or ()) - set(self.joints))
        if unknown or self.scored_joints == []:
            raise ValueError(f"scored_joints must be some of joints {self.joints}, got {self.scored_joints}")
        if self.weights is not None and (
            len(self.weights) != len(self.joints) or min(self.weights) < 0 or not sum(self.weights) > 0
        ):
            raise ValueError(
                f"weights must be {len(self.joints)} numbers >= 0 (one per joint), not all 0, got {self.weights}"
            )
        return self


class SODTWOperator(CycleOperator):
    """Scores how closely the ``subject`` imitates the robot's ``reference``, once a cycle: the segment online DTW
    cost (Ashary et al. eq. 1, MIRA eqs. 1-2) per joint and over the joints.

    **Segments** are the cycles of the reference: ``cycle_samples`` reference samples from the start of each trial
    (its first sample, or the first after a pause longer than ``trial_gap_s``); a segment is the subject's samples
    from the cycle's first sample time to the next cycle's (:class:`operators.physio.segments.Segmenter`, shared
    with ``dft_features``). Each subject sample adds one column of eq. 1 per joint against its segment's
    reference cycle (:class:`operators.physio.sodtw.SegmentOnlineDTW`: a :class:`operators.dtw.ChannelOnlineDTW`
    over the joints), preceded by ``lead_samples`` of the reference before it with an open beginning (the
    subject's start delay costs nothing). The online DTW needs its whole reference, and a reference cycle is
    whole at its last sample, which in an event-time merge comes with the segment's last subject sample: the
    operator holds the segment's subject samples until then and runs their columns there.

    **Outputs**, one each per segment, at the event time of its last subject sample (or, should the subject have
    fewer samples than the cycle, at the next cycle's first reference sample): ``cost`` (Scalar, eq. 2's
    convex combination: rad with the norm, rad^2 with ``local_cost: squared``), one Scalar per joint on the port
    named after it (its single-joint cost),
    ``delay`` (Scalar, s: how late the subject began the segment, range-weighted over the joints) and ``weights``
    (Vector, eq. 2's kappa per joint, named; from the reference cycle's ranges, or ``weights``; joints not in
    ``scored_joints`` weigh 0). Bad samples are counted as :class:`operators.physio.cycles_op.CycleOperator` says.

    Parameters
    ----------
    joints, cycle_samples, trial_gap_s
        The joints (by name; one output port each) and how cycles are cut.
    lead_samples
        The open beginning's length (reference samples).
    scored_joints, weights
        Eq. 2's joints and weights.
    local_cost
        ``norm`` (eq. 1, the default) or ``squared`` (:class:`operators.physio.sodtw.SegmentOnlineDTW`).

    Examples
    --------
    >>> from flowcore.testing import OperatorHarness
    >>> op = OperatorHarness(SODTWOperator, joints=["elbow_gamma"], cycle_samples=4, lead_samples=0)
    >>> for k, (robot, human) in enumerate(zip([0.0, 1.0, 0.0, -1.0], [0.0, 0.5, 0.0, -1.0])):
    ...     op.feed("reference", {"name": ["elbow_gamma"], "position": [robot]}, time_ns=k)
    ...     op.feed("subject", {"name": ["elbow_gamma"], "position": [human]}, time_ns=k)
    >>> [(e.port, e.data.get("value"), e.time_ns) for e in op.emitted]
    [('cost', 0.5, 3), ('elbow_gamma', 0.5, 3), ('delay', 0.0, 3), ('weights', None, 3)]

    References
    ----------
    See :class:`operators.physio.sodtw.SegmentOnlineDTW`.
    """

    outputs = dict(FIXED_OUTPUTS)
    Params = SODTWParams
    counts = {**CycleOperator.counts, "samples": "subject samples scored, summed over the segments"}

    @classmethod
    def ports(cls, params: SODTWParams):
        return dict(cls.inputs), {**FIXED_OUTPUTS, **{joint: "Scalar" for joint in params.joints}}

    def setup(self) -> None:
        from operators.physio.sodtw import SegmentOnlineDTW  # numba-compiled: imported to run, not to check

        super().setup()
        p = self.params
        selected = None if p.scored_joints is None else [joint in p.scored_joints for joint in self.joints]
        self.method = SegmentOnlineDTW(len(self.joints), p.weights, selected, p.local_cost)

    def lead_samples(self) -> int:
        return self.params.lead_samples

    def on_segment(self, segment: Segment, time_ns: int) -> None:
        result = self.method.score(segment)
        self.emit("cost", {"value": result.combined}, time_ns)
        for joint, cost in zip(self.joints, result.joints):
            self.emit(joint, {"value": float(cost)}, time_ns)
        self.emit("delay", {"value": result.delay * segment.sample_period_s}, time_ns)
        self.emit("weights", {"values": result.weights.tolist(), "name": list(self.joints)}, time_ns)
        self.count("samples", len(segment.subject))
