"""The plumbing shared by the operators that work per cycle of the robot's reference (``sodtw``, ``dft_features``):
their parameters of the joints and the cycles, and the cutting of the two input streams into segments
(:class:`operators.physio.segments.Segmenter`)."""

from __future__ import annotations

from pydantic import field_validator

from flowcore import Field, Operator, Params, Sample
from operators.physio.segments import ZENO_JOINTS, Segment, Segmenter, joint_positions


class CycleParams(Params):
    joints: list[str] = Field(list(ZENO_JOINTS), min_length=1, description="joints to use, by name, in this order")
    cycle_samples: int = Field(
        60, ge=2, description="reference samples per cycle (the recording's trial events' cycle_samples)"
    )
    trial_gap_s: float = Field(
        0.5,
        gt=0,
        description="a pause in the reference longer than this (s) starts a new "
        "trial, whose cycles count from its first sample",
    )

    @field_validator("joints")
    @classmethod
    def _distinct(cls, joints: list[str]) -> list[str]:
        if len(set(joints)) != len(joints):
            raise ValueError(f"joints must be distinct, got {joints}")
        return joints


class CycleOperator(Operator):
    """Takes the robot's ``reference`` and the ``subject``'s JointStates, cuts them into segments (one per
    reference cycle) and hands each to :meth:`on_segment` with the event time to emit its results at: the
    segment's last subject sample, or the sample that closed it when later. A sample that lacks a joint or holds
    NaN is counted (``refused_reference``, ``refused_subject``) and dropped; subject samples that no segment takes
    are counted (``unplaced_subject``, :class:`operators.physio.segments.Segmenter` says which). The segments
    depend on the samples' times only, so the operator may take its inputs as they arrive (``order: arrival``: in
    a closed loop, where the reference's next cycle waits for this cycle's result)."""

    inputs = {"reference": "JointState", "subject": "JointState"}
    counts = {
        "refused_reference": "reference samples refused: a joint missing, names and positions of unequal length, or "
        "a position NaN or infinite: dropped",
        "refused_subject": "subject samples refused: a joint missing, names and positions of unequal length, or a "
        "position NaN or infinite: dropped",
        "unplaced_subject": "subject samples no segment took (before the first reference sample or the cycle under "
        "way, past a cycle's samples, or in a cycle a trial left unfinished): not used",
        "segments": "segments (a reference cycle and the subject's samples over it) cut, each given one set of outputs",
    }

    def setup(self) -> None:
        self.joints = tuple(self.params.joints)
        self.segmenter = Segmenter(self.params.cycle_samples, self.params.trial_gap_s, self.lead_samples())

    def lead_samples(self) -> int:
        """Reference samples before each cycle that a segment keeps as its lead."""
        return 0

    def on_sample(self, port: str, sample: Sample) -> None:
        try:
            position = joint_positions(sample.data, self.joints, f"{self.name}.{port}")
        except ValueError:
            self.count(f"refused_{port}")
            return
        before = self.segmenter.unplaced
        add = self.segmenter.add_reference if port == "reference" else self.segmenter.add_subject
        closed = add(sample.time_ns, position)
        self.count("unplaced_subject", self.segmenter.unplaced - before)
        for segment in closed:
            self.on_segment(segment, max(segment.end_ns, sample.time_ns))
            self.count("segments")

    def on_segment(self, segment: Segment, time_ns: int) -> None:
        raise NotImplementedError
