"""The ``dtw_align`` operator: demonstrations collected from a joint-angle stream and aligned by DTW onto one
reference demonstration (the method: :func:`operators.teaching.dtw_align.align_demonstrations`)."""

from __future__ import annotations

from typing import Literal

import numpy as np

from flowcore import Field, Operator, Params, Sample
from operators.teaching.dtw_align import ReferenceRule, TimeBase, align_demonstrations


class DTWAlignParams(Params):
    segment_by: Literal["events", "gaps"] = Field(
        "events",
        description="events: demonstrations between start and "
        "end events (input 'events'); gaps: a pause in the joints starts one",
    )
    start_kind: str = Field("demonstration_start", min_length=1, description="the Event kind that starts one")
    end_kind: str = Field("demonstration_end", min_length=1, description="the Event kind that ends one")
    gap_s: float = Field(0.5, gt=0, description="gaps: a pause longer than this (s) between samples ends one")
    min_samples: int = Field(2, ge=2, description="shorter demonstrations are dropped (counted: too_short)")
    reference: ReferenceRule = Field(
        "medoid",
        description="the reference demonstration: medoid (least total DTW cost to the others), longest or first",
    )
    window: int | None = Field(None, ge=1, description="DTW band (samples beyond the length difference); null: none")
    time_base: TimeBase = Field(
        "reference",
        description="reference: every demonstration warped onto the "
        "reference's samples; path: the reference expanded along all the warping paths",
    )
    demonstrations: int | None = Field(
        None, ge=1, description="align once this many are complete; null: when the input ends"
    )


class DTWAlignOperator(Operator):
    """Collects demonstrations from a stream of joint angles (``joints``: a JointState's ``position``) and, once all
    are in, aligns each onto a reference demonstration by DTW (multi-dimensional over the joints), so that all have
    the reference's length; after Li et al.'s eqs. 8-9 and Fig. 9.

    A demonstration is the joint samples from a ``start_kind`` Event up to the next ``end_kind`` Event (input
    ``events``, ``segment_by: events``; at equal times the event comes first, so a sample at the start's time is in
    and one at the end's time is out; samples outside one are counted as ``outside``), or, with ``segment_by:
    gaps`` (no ``events`` input), a run of samples with no pause longer than ``gap_s``. Samples whose joint names
    differ from the first sample's are refused and counted. All are aligned when the input ends, or as soon as
    ``demonstrations`` are complete (later ones are counted as ``after_alignment``).

    The reference is chosen by ``reference`` (the medoid by default), and every demonstration, the reference
    included, is aligned onto one time base by its DTW path to the reference (``time_base``): the reference's own
    (``reference``, :func:`operators.teaching.dtw_align.align_to`: each reference step takes the mean of the
    samples its DTW path matches), or the reference expanded along all the paths (``path``,
    :func:`operators.teaching.dtw_align.expand_along_paths`). The aligned demonstrations go out one after another
    on ``aligned`` (wire it to ``aligned/joint_angles``): L JointStates each (L the time base's length, the
    reference's m on its own; ``name`` and ``position``), spread evenly over the reference's duration (at its
    mean sample period when L = m), the first at the time of the last sample taken, so that no output is earlier than
    what the operator has handled. Before the samples of each, an Event on ``demonstrations`` at the time of its
    first sample says which it is: ``kind: aligned_demonstration``, ``data: {index, samples, source_samples,
    reference, dtw_cost, start_ns, end_ns}`` (index counts from 0 in the input's order; samples: L; start/end: its
    original time span; dtw_cost: against the reference, 0 for the reference itself); the reference's own Event
    also holds ``reference_index``, the reference sample each of the L steps stands for.

    Parameters
    ----------
    segment_by, start_kind, end_kind, gap_s, min_samples
        How the stream is cut into demonstrations.
    reference, window, time_base
        The method's (:func:`operators.teaching.dtw_align.align_demonstrations`).
    demonstrations
        How many to wait for (None: all until the end of the input).

    Examples
    --------
    Two demonstrations 0.8 s apart, the second slower at its start, both aligned onto the first (of equal total
    DTW cost, the earlier is the medoid), one after the other from the last sample's time at the first's period:

    >>> from flowcore.testing import OperatorHarness
    >>> op = OperatorHarness(DTWAlignOperator, segment_by="gaps", gap_s=0.5)
    >>> for t, angle in [(0, 0.0), (1, 1.0), (2, 2.0), (10, 0.0), (11, 0.0), (12, 1.0), (13, 2.0)]:
    ...     op.feed("joints", {"name": ["elbow"], "position": [angle]}, time_ns=t * 10**8)
    >>> op.end()
    >>> [(e.data["data"]["index"], e.time_ns / 1e9) for e in op.output("demonstrations")]
    [(0, 1.3), (1, 1.6)]
    >>> [(e.data["position"], e.time_ns / 1e9) for e in op.output("aligned")][3:]
    [([0.0], 1.6), ([1.0], 1.7), ([2.0], 1.8)]

    References
    ----------
    Li, Zhong, Yang, Yang, "An Incremental Learning Framework to Enhance Teaching by Demonstration Based on
    Multimodal Sensor Fusion", Front. Neurorobot. 2020: eqs. 8-9, Fig. 9.
    """

    inputs = {"events": "Event", "joints": "JointState"}
    outputs = {"aligned": "JointState", "demonstrations": "Event"}
    Params = DTWAlignParams
    counts = {
        "refused": "joint samples refused: no position, joint names other than the first sample's, or not one "
        "position per name",
        "outside": "joint samples outside any demonstration (segment_by events: not between a start Event and its "
        "end): not used",
        "unended": "demonstrations whose start Event came before the end Event of the one before: that one ended there",
        "too_short": "demonstrations of fewer than min_samples samples: dropped",
        "after_alignment": "input samples that came after the demonstrations were aligned (demonstrations: N "
        "complete): not used",
        "no_demonstrations": "1 when no demonstration was complete to align: nothing emitted",
        "demonstrations": "demonstrations aligned and emitted",
    }

    @classmethod
    def ports(cls, params: DTWAlignParams) -> tuple[dict[str, str], dict[str, str]]:
        inputs = dict(cls.inputs) if params.segment_by == "events" else {"joints": "JointState"}
        return inputs, dict(cls.outputs)

    def setup(self) -> None:
        self.names: list[str] | None = None
        self.current: list[tuple[int, list[float]]] | None = None  # (time_ns, positions) of the open demonstration
        self.complete: list[list[tuple[int, list[float]]]] = []
        self.last_ns: int | None = None
        self.aligned = False

    def on_sample(self, port: str, sample: Sample) -> None:
        self.last_ns = sample.time_ns
        if self.aligned:
            self.count("after_alignment")
            return
        if port == "events":
            if sample.data["kind"] == self.params.start_kind:
                if self.current is not None:
                    self.count("unended")  # a start without the end of the one before: that one ends here
                self._close()
                self.current = []
            elif sample.data["kind"] == self.params.end_kind:
                self._close()
            return
        positions = sample.data.get("position")
        if self.names is None:
            self.names = list(sample.data.get("name", []))
        if positions is None or sample.data.get("name") != self.names or len(positions) != len(self.names):
            self.count("refused")
            return
        if self.params.segment_by == "gaps":
            if self.current and sample.time_ns - self.current[-1][0] > self.params.gap_s * 1e9:
                self._close()
            if self.aligned:  # this sample ended the last demonstration awaited
                self.count("after_alignment")
                return
            if self.current is None:
                self.current = []
        if self.current is None:
            self.count("outside")
            return
        self.current.append((sample.time_ns, positions))

    def _close(self) -> None:
        """End the open demonstration (if any), and align all once there are ``demonstrations`` of them."""
        if self.current is not None:
            if len(self.current) < self.params.min_samples:
                self.count("too_short")
            else:
                self.complete.append(self.current)
        self.current = None
        if self.params.demonstrations is not None and len(self.complete) == self.params.demonstrations:
            self._align()

    def on_end(self) -> None:
        if not self.aligned:
            self._close()
            self._align()

    def _align(self) -> None:
        self.aligned = True
        if not self.complete:
            self.count("no_demonstrations")
            return
        sequences = [np.array([positions for _, positions in demo]) for demo in self.complete]
        alignment = align_demonstrations(sequences, self.params.reference, self.params.window, self.params.time_base)
        reference = self.complete[alignment.reference]
        steps = len(alignment.reference_index)
        period_ns = (reference[-1][0] - reference[0][0]) // (steps - 1)
        time_ns = self.last_ns
        for index, (demo, aligned) in enumerate(zip(self.complete, alignment.aligned)):
            data = {
                "index": index,
                "samples": steps,
                "source_samples": len(demo),
                "reference": alignment.reference,
                "dtw_cost": float(alignment.costs[alignment.reference, index]),
                "start_ns": demo[0][0],
                "end_ns": demo[-1][0],
            }
            if index == alignment.reference:
                data["reference_index"] = alignment.reference_index.tolist()
            self.emit(
                "demonstrations",
                {
                    "kind": "aligned_demonstration",
                    "text": f"demonstration {index} aligned onto demonstration {alignment.reference}",
                    "data": data,
                },
                time_ns,
            )
            for positions in aligned.tolist():
                self.emit("aligned", {"name": self.names, "position": positions}, time_ns)
                time_ns += period_ns
        self.count("demonstrations", len(self.complete))
