"""The ``dft_features`` operator: the DFT shape factor, speed factor and range of each cycle of a subject's motion
and of the robot's reference (the method: :class:`operators.physio.dft_features.DFTFeatures`)."""

from __future__ import annotations

from pydantic import field_validator

from flowcore import Field, Operator, Params, Sample
from operators.physio.dft_features import DFTFeatures as Method
from operators.physio.dft_features import feature_names
from operators.physio.segments import ZENO_JOINTS, Segment, Segmenter, joint_positions


class CycleParams(Params):
    """The parameters of the operators that cut a subject's motion into the reference's cycles
    (:class:`operators.physio.segments.Segmenter`)."""

    joints: list[str] = Field(list(ZENO_JOINTS), min_length=1, description="joints to use, by name, in this order")
    cycle_samples: int = Field(60, ge=2, description="reference samples per cycle (the recording's trial events' "
                                                     "cycle_samples)")
    trial_gap_s: float = Field(0.5, gt=0, description="a pause in the reference longer than this (s) starts a new "
                                                      "trial, whose cycles count from its first sample")

    @field_validator("joints")
    @classmethod
    def _distinct(cls, joints: list[str]) -> list[str]:
        if len(set(joints)) != len(joints):
            raise ValueError(f"joints must be distinct, got {joints}")
        return joints


class DFTFeaturesParams(CycleParams):
    components: int = Field(2, ge=1, le=29, description="DFT amplitudes in the shape factor (the papers: 2)")
    normal_period_s: float = Field(2.0, gt=0, description="period of the normal speed (s): speed factor 1")
    normalise: bool = Field(True, description="shape factor divided by half the range (dimensionless); false: rad")


class DFTFeatures(Operator):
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
    A sample that lacks a joint or holds NaN is counted (``refused_reference``, ``refused_subject``) and dropped.

    Parameters
    ----------
    joints, cycle_samples, trial_gap_s
        The joints (names, their order in the features) and how cycles are cut.
    components, normal_period_s, normalise
        The method's (:class:`operators.physio.dft_features.DFTFeatures`).

    Examples
    --------
    >>> out = []
    >>> op = DFTFeatures(DFTFeaturesParams(joints=["elbow_gamma"], cycle_samples=4),
    ...                  emit=lambda port, data, t: out.append((port, t)))
    >>> op.setup()
    >>> for k in range(4):
    ...     state = {"name": ["elbow_gamma"], "position": [[0.0, 1.0, 0.0, -1.0][k]]}
    ...     op.on_sample("reference", Sample("r", "reference", k, state, b""))
    ...     op.on_sample("subject", Sample("s", "subject", k, state, b""))
    >>> out
    [('features', 3), ('reference_features', 3), ('relative_range', 3)]

    References
    ----------
    See :class:`operators.physio.dft_features.DFTFeatures`.
    """

    inputs = {"reference": "JointState", "subject": "JointState"}
    outputs = {"features": "Vector", "reference_features": "Vector", "relative_range": "Scalar"}
    Params = DFTFeaturesParams

    def setup(self) -> None:
        p = self.params
        self.method = Method(p.components, p.normal_period_s, p.normalise)
        self.segmenter = Segmenter(p.cycle_samples, p.trial_gap_s)
        self.joints = tuple(p.joints)
        self.names = feature_names(self.joints, p.components)

    def on_sample(self, port: str, sample: Sample) -> None:
        try:
            position = joint_positions(sample.data, self.joints, f"{self.name}.{port}")
        except ValueError:
            self.count(f"refused_{port}")
            return
        add = self.segmenter.add_reference if port == "reference" else self.segmenter.add_subject
        for segment in add(sample.time_ns, position):
            self._emit_features(segment, max(segment.end_ns, sample.time_ns))

    def _emit_features(self, segment: Segment, time_ns: int) -> None:
        subject = self.method.extract(segment.subject, segment.sample_period_s)
        reference = self.method.extract(segment.reference, segment.sample_period_s)
        self.emit("features", {"values": subject.vector().tolist(), "name": self.names}, time_ns)
        self.emit("reference_features", {"values": reference.vector().tolist(), "name": self.names}, time_ns)
        total = float(reference.range.sum())
        self.emit("relative_range", {"value": float(subject.range.sum()) / total if total > 0 else 1.0}, time_ns)
        self.count("segments")
