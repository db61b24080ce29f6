"""The ``subject_model`` operator: a simulated subject imitating the robot's reference, so that an adaptive
exercise runs as a closed loop (the method: :class:`operators.physio.subject.SimulatedSubject`, streamed by
:class:`operators.physio.subject.StreamingImitation`)."""

from __future__ import annotations

from pydantic import ValidationInfo, field_validator

from flowcore import Field, Operator, Params, Sample
from operators import robots
from operators.physio.segments import joint_positions
from operators.physio.subject import SimulatedSubject, StreamingImitation
from operators.robots import RobotName


class SubjectModelParams(Params):
    robot: RobotName = Field(
        "zeno_arm",
        description="the robot whose joints the reference and the subject's angles "
        "name (the subject imitates them in its joint order)",
    )
    seed: int = Field(0, description="seeds the subject's timing wobble, wander and sensor noise")
    lag: float = Field(0.025, ge=0, description="cycles the subject is behind the reference")
    gain: float = Field(1.0, gt=0, description="the subject's amplitude relative to the reference's")
    offsets: list[float] | None = Field(
        None, description="posture offset per joint (rad, in the robot's joint order); None: zeros"
    )
    skill: float = Field(1.0, ge=0, description="scales the subject's unsteadiness (1 typical, larger less steady)")
    timing_wobble: float = Field(
        0.02, ge=0, description="standard deviation of the timing wobble at the normal speed, cycles"
    )
    unsteadiness: float = Field(
        0.05, ge=0, description="standard deviation of the wander at the normal speed, share of each joint's range"
    )
    range_shortfall: float = Field(0.1, ge=0, lt=1, description="gain lost per unit of range factor above 1")
    noise_std: float = Field(0.008, ge=0, description="sensor noise, rad")
    cycle_samples: int = Field(60, ge=2, description="reference samples per cycle")
    normal_period_s: float = Field(2.0, gt=0, description="the cycle period of speed factor 1, s")
    normal_range: list[float] | None = Field(
        None, description="range per joint of range factor 1 (rad, peak to peak); None: the first whole cycle's"
    )
    answer_delay_s: float = Field(
        0.001,
        gt=0,
        description="each subject sample is stamped this long after the "
        "reference sample it answers, s (a loop's delay)",
    )

    @field_validator("offsets", "normal_range")
    @classmethod
    def _one_per_joint(cls, values: list[float] | None, info: ValidationInfo):
        if values is None or "robot" not in info.data:
            return values
        joints = robots.joints(info.data["robot"]).names
        if len(values) != len(joints):
            raise ValueError(
                f"{info.field_name} has {len(values)} values; {info.data['robot']} needs {len(joints)}, "
                f"one per joint in its order ({', '.join(joints)})"
            )
        return values


class SubjectModelOperator(Operator):
    """A simulated subject: answers each ``reference`` sample (a JointState of the robot's joints, by name, in any
    order) with one ``subject`` sample (a JointState in the robot's joint order), stamped ``answer_delay_s`` later.

    The subject follows the reference it has been shown, a lag behind, with a gain, a timing wobble, an unsteady
    wander that grows for slow and wide motion, and sensor noise: the model of ``recordings/physio.mcap``'s subjects
    (:class:`~operators.physio.subject.SimulatedSubject`). Each reference sample is a step of a periodic motion of
    ``cycle_samples`` samples a cycle; its speed and range factors are read off the last cycle shown (the sample
    spacing and the peak to peak, against ``normal_period_s`` and ``normal_range``;
    :class:`~operators.physio.subject.StreamingImitation`). Seeded: the same references give the same answers.

    Because every reference sample gets exactly one answer, later than it, the subject can close a loop as a plant
    does: ``inputs: {subject: {key: physio/subject, feedback: true}}`` on the operator whose outputs lead to the
    reference. A reference sample that lacks one of the robot's joints or holds NaN, or that is no later than the
    one before, is refused and counted (``refused_reference``, ``refused_out_of_order``) and gets no answer.

    Parameters
    ----------
    robot, seed, lag, gain, offsets, skill, timing_wobble, unsteadiness, range_shortfall, noise_std
        The subject (:class:`~operators.physio.subject.SimulatedSubject`).
    cycle_samples, normal_period_s, normal_range
        The streamed reference (:class:`~operators.physio.subject.StreamingImitation`).
    answer_delay_s
        How much later than its reference sample an answer is stamped.

    Examples
    --------
    >>> from flowcore.testing import OperatorHarness
    >>> op = OperatorHarness(SubjectModelOperator)
    >>> names = ["elbow_gamma", "elbow_theta", "shoulder_beta", "shoulder_alpha"]
    >>> op.feed("reference", {"name": names, "position": [1.0, 0.1, 0.2, 0.35]}, time_ns=10**9)
    >>> port, t, data = op.emitted[0].port, op.emitted[0].time_ns, op.emitted[0].data
    >>> port, data["name"], t, [round(value, 1) for value in data["position"]]
    ('subject', ['shoulder_alpha', 'shoulder_beta', 'elbow_theta', 'elbow_gamma'], 1001000000, [0.3, 0.2, 0.1, 1.0])

    References
    ----------
    The model is ours (:class:`~operators.physio.subject.SimulatedSubject`), chosen to give the orderings of
    A. Ashary, M. M. Rayguru, J. Dowdy, N. Taghavi, D. O. Popa, "Adaptive Motion Imitation for Robot Assisted
    Physiotherapy Using Dynamic Time Warping and Recurrent Neural Network", PETRA 2024: Table 2
    (fast motion imitated best, slow worst), Figs. 10-11 (the speed and range variations).
    """

    inputs = {"reference": "JointState"}
    outputs = {"subject": "JointState"}
    Params = SubjectModelParams
    counts = {
        "refused_reference": "reference samples refused: a robot joint missing, names and positions of unequal "
        "length, or a position NaN or infinite: not answered",
        "refused_out_of_order": "reference samples no later than the one before: not answered",
    }

    def setup(self) -> None:
        p = self.params
        self.joint_names = robots.joints(p.robot).names
        offsets = [0.0] * len(self.joint_names) if p.offsets is None else p.offsets
        subject = SimulatedSubject(
            p.lag,
            p.gain,
            offsets,
            p.skill,
            p.seed,
            timing_wobble=p.timing_wobble,
            unsteadiness=p.unsteadiness,
            range_shortfall=p.range_shortfall,
            noise_std=p.noise_std,
        )
        self.imitation = StreamingImitation(subject, p.cycle_samples, p.normal_period_s, p.normal_range)
        self._delay_ns = round(p.answer_delay_s * 1e9)
        self._first_ns: int | None = None  # the first reference sample's time: the subject's time zero
        self._last_ns = 0

    def on_sample(self, port: str, sample: Sample) -> None:
        try:
            position = joint_positions(sample.data, self.joint_names, f"{self.name}.{port}")
        except ValueError:
            self.count("refused_reference")
            return
        if self._first_ns is None:
            self._first_ns = sample.time_ns
        elif sample.time_ns <= self._last_ns:
            self.count("refused_out_of_order")
            return
        self._last_ns = sample.time_ns
        angles = self.imitation.update((sample.time_ns - self._first_ns) / 1e9, position)
        self.emit(
            "subject", {"name": list(self.joint_names), "position": angles.tolist()}, sample.time_ns + self._delay_ns
        )
