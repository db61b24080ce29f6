"""The ``broad_net`` and ``elm`` operators: the task trajectory learnt from all the aligned demonstrations (the
methods: :class:`operators.teaching.broad_net.BroadNet` and :class:`operators.teaching.broad_net.ELM`)."""

from __future__ import annotations

import numpy as np

from flowcore import Field, Operator, Params, Sample
from operators.teaching.broad_net import ELM, RIDGE, BroadNet, phase_features


class _TrajectoryParams(Params):
    harmonics: int = Field(
        0,
        ge=0,
        le=8,
        description="sin/cos pairs of the phase added to the input "
        "(operators.teaching.broad_net.phase_features); 0: the phase alone",
    )
    ridge: float = Field(
        RIDGE,
        gt=0,
        description="ridge lambda of the output weights (eq. 14); default 2^-20, see "
        "operators.teaching.broad_net.RIDGE",
    )
    seed: int = Field(0, description="seeds the network's random maps")


class BroadNetParams(_TrajectoryParams):
    feature_groups: int = Field(6, ge=1, description="mapped feature groups (the paper's m)")
    feature_nodes: int = Field(10, ge=1, description="nodes per mapped feature group")
    enhancement_groups: int = Field(8, ge=0, description="enhancement node groups at the fit (the paper's n)")
    enhancement_nodes: int = Field(10, ge=1, description="nodes per enhancement group, inserted ones too")
    shrink: float = Field(3.0, gt=0, description="largest pre-activation of an enhancement group")
    sparse_features: bool = Field(False, description="refine the mapped features by the BLS sparse autoencoder")
    target_error: float = Field(0.0, ge=0, description="grow until the training RMSE (rad) is at most this")
    node_budget: int = Field(
        140,
        ge=1,
        description="grow while another group keeps the nodes at most this; the default, 6 x 10 + 8 x 10, inserts none",
    )
    max_condition: float = Field(
        1e12,
        gt=1,
        description="conditioning guard: largest condition number of an "
        "incremental step's system before it is solved in full",
    )


class ELMParams(_TrajectoryParams):
    hidden: int = Field(11, ge=1, description="hidden neurons (the paper's best: 11)")
    scale: float = Field(10.0, gt=0, description="range of the random input weights and biases")


class _TrajectoryOperator(Operator):
    """Learns the task trajectory (joint angles as a function of the phase) from every aligned demonstration and,
    when its inputs end, emits it on ``learned`` (wire it to ``learned/joint_angles``).

    Input: the ``dtw_align`` operator's outputs. Each Event on ``demonstrations`` (``kind:
    aligned_demonstration``, ``data.index`` and ``data.reference``) starts a demonstration; the JointStates on
    ``aligned`` from its time (included) to the next Event's are its samples, all of the reference's length m. Sample k of a
    demonstration has phase k / (m - 1), its input (:func:`operators.teaching.broad_net.phase_features`,
    ``harmonics``); its ``position`` is the target. Samples before any Event, of other joint names, of another
    length, or of a demonstration of another length are counted and left out.

    Output, once the inputs have ended: the learned trajectory, m JointStates (``name``: the demonstrations'
    joints, ``position``: the prediction at phase k / (m - 1)) from one sample period after the last input sample,
    at the aligned samples' mean period, so that nothing goes out earlier than what was handled; the reference
    demonstration at the same times on ``reference`` (learned against reference, for a viewer or a score); and an
    Event on ``summary`` (``kind: trained``, ``data: {model, demonstrations, samples, nodes, training_rmse,
    fallbacks, branches}``). ``fallbacks`` also goes to the run summary's counters.
    """

    inputs = {"demonstrations": "Event", "aligned": "JointState"}  # at equal times, the Event first
    outputs = {"learned": "JointState", "reference": "JointState", "summary": "Event"}
    counts = {
        "refused_joints": "aligned samples refused: joint names other than the first sample's, or not one position "
        "per name: left out",
        "before_any_demonstration": "aligned samples before any demonstration's Event: left out",
        "refused_length": "demonstrations left out: not of the reference demonstration's length",
        "no_demonstrations": "1 when the inputs ended with no demonstration's samples: nothing learned or emitted",
        "too_short": "1 when the reference demonstration had fewer than 2 samples: nothing learned or emitted",
    }

    def setup(self) -> None:
        self.names: list[str] | None = None
        self.starts: list[tuple[int, dict]] = []  # (time, event data) of each demonstration
        self.samples: list[tuple[int, list[float]]] = []
        self.last_ns = 0

    def on_sample(self, port: str, sample: Sample) -> None:
        self.last_ns = max(self.last_ns, sample.time_ns)
        if port == "demonstrations":
            self.starts.append((sample.time_ns, sample.data.get("data", {})))
            return
        names, position = sample.data.get("name", []), sample.data.get("position", [])
        if self.names is None:
            self.names = list(names)
        if list(names) != self.names or len(position) != len(self.names):
            self.count("refused_joints")
            return
        self.samples.append((sample.time_ns, position))

    def _demonstrations(self) -> list[dict]:
        """The samples cut at the demonstrations' Events: each sample goes to the last Event at or before its
        time, whichever of the two came first at equal times."""
        event_times = np.array([time_ns for time_ns, _ in self.starts], dtype=np.int64)
        owners = np.searchsorted(event_times, [time_ns for time_ns, _ in self.samples], side="right") - 1
        if np.any(owners < 0):
            self.count("before_any_demonstration", int(np.sum(owners < 0)))
        demonstrations = [
            {"index": data.get("index"), "reference": data.get("reference"), "positions": [], "times": []}
            for _, data in self.starts
        ]
        for owner, (time_ns, position) in zip(owners, self.samples):
            if owner >= 0:
                demonstrations[owner]["positions"].append(position)
                demonstrations[owner]["times"].append(time_ns)
        return [demonstration for demonstration in demonstrations if demonstration["positions"]]

    def on_end(self) -> None:
        demonstrations = self._demonstrations()
        if not demonstrations:
            self.count("no_demonstrations")
            return
        reference = next((d for d in demonstrations if d["index"] == d["reference"]), demonstrations[0])
        length = len(reference["positions"])
        kept = [d for d in demonstrations if len(d["positions"]) == length]
        if len(kept) < len(demonstrations):
            self.count("refused_length", len(demonstrations) - len(kept))
        if length < 2:
            self.count("too_short")
            return
        phase = np.linspace(0.0, 1.0, length)
        inputs = phase_features(phase, self.params.harmonics)
        model = self.make_model()
        model.fit(np.vstack([inputs] * len(kept)), np.vstack([d["positions"] for d in kept]))
        self.train_further(model)
        learned = model.predict(inputs)
        periods = [np.diff(d["times"]).mean() for d in kept]
        period = max(1, round(float(np.mean(periods))))
        times = [self.last_ns + (k + 1) * period for k in range(length)]
        branches = dict(getattr(model, "branches", {}))
        self.count("fallbacks", branches.get("full_solve", 0))  # 0 shows no name; the trained event says it always
        self.emit(
            "summary",
            {
                "kind": "trained",
                "text": f"{type(model).__name__} on {len(kept)} demonstrations",
                "data": {
                    "model": type(model).__name__,
                    "demonstrations": len(kept),
                    "samples": len(kept) * length,
                    "nodes": model.nodes,
                    "training_rmse": model.training_error,
                    "fallbacks": branches.get("full_solve", 0),
                    "branches": branches,
                },
            },
            self.last_ns,
        )
        for time_ns, angles, demonstrated in zip(times, learned, reference["positions"]):
            self.emit("learned", {"name": self.names, "position": angles.tolist()}, time_ns)
            self.emit("reference", {"name": self.names, "position": list(demonstrated)}, time_ns)

    def make_model(self):
        raise NotImplementedError

    def train_further(self, model) -> None:
        """After the fit: nothing, unless the method grows."""


class BroadNetOperator(_TrajectoryOperator):
    __doc__ = (
        _TrajectoryOperator.__doc__
        + """
    The network is :class:`operators.teaching.broad_net.BroadNet`, fit on all the samples and then grown by
    enhancement groups (eqs. 15-16) until ``target_error`` or ``node_budget``.

    Parameters
    ----------
    feature_groups, feature_nodes, enhancement_groups, enhancement_nodes, shrink, sparse_features, ridge, seed
        The network's (:class:`operators.teaching.broad_net.BroadNet`).
    max_condition
        The conditioning guard's bound.
    target_error, node_budget
        When growing stops (:meth:`operators.teaching.broad_net.BroadNet.grow`).
    harmonics
        The input's sin/cos pairs of the phase.

    Examples
    --------
    Two demonstrations of one joint, each of five samples: the learned trajectory lies between them.

    >>> from flowcore.testing import OperatorHarness
    >>> op = OperatorHarness(BroadNetOperator, feature_groups=1, feature_nodes=4, enhancement_groups=1,
    ...                      enhancement_nodes=4, node_budget=8)
    >>> t = 0
    >>> for index, offset in ((0, 0.0), (1, 0.2)):
    ...     op.feed("demonstrations", {"kind": "aligned_demonstration", "data": {"index": index, "reference": 0}}, t)
    ...     for k in range(5):
    ...         op.feed("aligned", {"name": ["e1"], "position": [k / 4 + offset]}, time_ns=t)
    ...         t += 10**8
    >>> op.end()
    >>> [round(data["position"][0], 2) for data in op.data("learned")]
    [0.1, 0.35, 0.6, 0.85, 1.1]
    >>> [(data["data"]["demonstrations"], data["data"]["nodes"]) for data in op.data("summary")]
    [(2, 8)]

    References
    ----------
    Li, Zhong, Yang, Yang, "An Incremental Learning Framework to Enhance Teaching by Demonstration Based on
    Multimodal Sensor Fusion", Front. Neurorobot. 2020: eqs. 10-16, Algorithm 1, condition 2.
    """
    )

    Params = BroadNetParams
    counts = {
        **_TrajectoryOperator.counts,
        "fallbacks": "enhancement groups inserted while growing whose incremental update the conditioning guard "
        "refused: solved in full instead",
    }

    def make_model(self) -> BroadNet:
        p = self.params
        return BroadNet(
            feature_groups=p.feature_groups,
            feature_nodes=p.feature_nodes,
            enhancement_groups=p.enhancement_groups,
            enhancement_nodes=p.enhancement_nodes,
            ridge=p.ridge,
            shrink=p.shrink,
            sparse_features=p.sparse_features,
            max_condition=p.max_condition,
            seed=p.seed,
        )

    def train_further(self, model: BroadNet) -> None:
        model.grow(self.params.target_error, self.params.node_budget)


class ELMOperator(_TrajectoryOperator):
    __doc__ = (
        _TrajectoryOperator.__doc__
        + """
    The network is :class:`operators.teaching.broad_net.ELM`, the paper's baseline (condition 3).

    Parameters
    ----------
    hidden, scale, ridge, seed
        The network's (:class:`operators.teaching.broad_net.ELM`).
    harmonics
        The input's sin/cos pairs of the phase.

    Examples
    --------
    >>> ELMOperator(ELMParams(hidden=3)).make_model().nodes
    3

    References
    ----------
    Huang, Zhu, Siew, "Extreme Learning Machine", IJCNN 2004; Li et al. 2020, condition 3.
    """
    )

    Params = ELMParams
    counts = {
        **_TrajectoryOperator.counts,
        "fallbacks": "always 0: an ELM is solved in one step, with no incremental update for the guard to refuse",
    }

    def make_model(self) -> ELM:
        p = self.params
        return ELM(hidden=p.hidden, scale=p.scale, ridge=p.ridge, seed=p.seed)
