"""The ``dft_features`` operator: the DFT shape factor, speed factor and range of each cycle of a subject's motion
and of the robot's reference (the method: :class:`operators.physio.dft_features.DFTFeatures`)."""

from __future__ import annotations

from flowcore import Field
from operators.physio.cycles_op import CycleOperator, CycleParams
from operators.physio.dft_features import DFTFeatures, feature_names
from operators.physio.segments import Segment


class DFTFeaturesParams(CycleParams):
    components: int = Field(2, ge=1, le=29, description="DFT amplitudes in the shape factor (the papers: 2)")
    normal_period_s: float = Field(2.0, gt=0, description="period of the normal speed (s): speed factor 1")
    normalise: bool = Field(True, description="shape factor divided by half the range (dimensionless); false: rad")


class DFTFeaturesOperator(CycleOperator):
    """Per cycle of the robot's ``reference``, the DFT features of the ``subject``'s samples over that cycle and of
    the cycle itself: the inputs of the reference generator.

    Cycles: ``cycle_samples`` reference samples from the start of each trial (its first sample, or the first after
    a pause longer than ``trial_gap_s``); the subject's samples from a cycle's first sample time to the next
    cycle's are its segment (:class:`operators.physio.segments.Segmenter`, shared with ``sodtw``, so the two give
    their outputs of a cycle at the same event time: the segment's last subject sample, or the next cycle's first
    reference sample when the subject has fewer samples than the cycle). The reference's own cycle length is the
    operator's parameter, not read from the trial events, so the operator works on any periodic reference stream
    (the closed loop's too).

    Outputs, per segment: ``features`` (Vector: the subject's ``[shape_1 .. shape_c, speed, range]`` per joint,
    named by :func:`operators.physio.dft_features.feature_names`), ``reference_features`` (the same of the robot's
    cycle) and ``relative_range`` (Scalar: the subject's summed range over the robot's, 1 when it moves as far).
    Bad samples are counted as :class:`operators.physio.cycles_op.CycleOperator` says.

    Parameters
    ----------
    joints, cycle_samples, trial_gap_s
        The joints (names, their order in the features) and how cycles are cut.
    components, normal_period_s, normalise
        The method's (:class:`operators.physio.dft_features.DFTFeatures`).

    Examples
    --------
    >>> from flowcore.testing import OperatorHarness
    >>> op = OperatorHarness(DFTFeaturesOperator, joints=["elbow_gamma"], cycle_samples=4)
    >>> for k in range(4):
    ...     state = {"name": ["elbow_gamma"], "position": [[0.0, 1.0, 0.0, -1.0][k]]}
    ...     op.feed("reference", state, time_ns=k)
    ...     op.feed("subject", state, time_ns=k)
    >>> [(emitted.port, emitted.time_ns) for emitted in op.emitted]
    [('features', 3), ('reference_features', 3), ('relative_range', 3)]

    References
    ----------
    See :class:`operators.physio.dft_features.DFTFeatures`.
    """

    outputs = {"features": "Vector", "reference_features": "Vector", "relative_range": "Scalar"}
    Params = DFTFeaturesParams

    def setup(self) -> None:
        super().setup()
        p = self.params
        self.method = DFTFeatures(p.components, p.normal_period_s, p.normalise)
        self.names = feature_names(self.joints, p.components)

    def on_segment(self, segment: Segment, time_ns: int) -> None:
        subject = self.method.extract(segment.subject, segment.sample_period_s)
        reference = self.method.extract(segment.reference, segment.sample_period_s)
        self.emit("features", {"values": subject.vector().tolist(), "name": self.names}, time_ns)
        self.emit("reference_features", {"values": reference.vector().tolist(), "name": self.names}, time_ns)
        total = float(reference.range.sum())
        self.emit("relative_range", {"value": float(subject.range.sum()) / total if total > 0 else 1.0}, time_ns)
