"""Table I of Su et al. as this package runs it: the models compared (:data:`MODELS`), the trajectories of a
swivel recording (:func:`load_trajectories`), and the prequential RMSE of a trained model on them
(:func:`evaluate`: predict each sample, then update with its measured angle; or with the angle measured only now and
then).
"""

from __future__ import annotations

import copy
import functools
import time

import numpy as np

from operators.swivel.in_dcnn.baselines import CFNN, DCNN, FFNN, LSTMRegressor, PreviousAngle, RetrainedDCNN, RLSHeadCNN
from operators.swivel.in_dcnn.method import INDCNN
from operators.swivel.in_dcnn.network import NoUpdateCNN

MODELS = {
    "IN-DCNN guarded": functools.partial(INDCNN, update="guarded", trigger="page_hinkley"),
    "IN-DCNN guarded on drift": functools.partial(
        INDCNN, update="guarded", trigger="page_hinkley", challenger="on_drift"
    ),
    "IN-DCNN": INDCNN,
    "IN-DCNN eq. 12": functools.partial(INDCNN, incremental_loss=True),
    "IN-DCNN eqs. 14-16": functools.partial(INDCNN, subset_dropout=(0.9, 0.5, 0.1)),
    "RLS every sample": RLSHeadCNN,
    "DCNN": DCNN,
    "no-update CNN": NoUpdateCNN,
    "DCNN retrained": RetrainedDCNN,
    "LSTM": LSTMRegressor,
    "FFNN": FFNN,
    "CFNN": CFNN,
    "previous angle": PreviousAngle,
}
"""Table I's models by name; beside them our guarded update (the ``in_dcnn`` operator's default) and the same with
a challenger started at a detection only (its default until 2026-12-25), the paper's update with eq. 12's closed
form and with eqs. 14-16's masks (probabilities 0.9, 0.5, 0.1 from the smallest weights to the largest), our
update less its trigger and guard (:class:`RLSHeadCNN`), the CNN that never updates, a DCNN retrained from scratch
at IN-DCNN's triggers, and the last measured angle (:class:`PreviousAngle`: persistence, which the prequential protocol allows)."""


def load_trajectories(recording_path) -> dict[str, dict]:
    """The trajectories of a swivel recording (``recordings/swivel.mcap``): name -> ``{"X": n x 6 hand poses,
    "y": n swivel angles, "drift": the sample of its subject change or None}``, poses and angles paired by time."""
    import orjson

    from flowcore.recording import read  # the method needs flowcore only to read a recording

    poses, angles, drifts = {}, {}, {}
    for message in read(recording_path, keys=["swivel/*/hand_pose", "swivel/*/swivel_angle", "swivel/*/events"]):
        _, trajectory, stream = message.key.split("/")
        data = orjson.loads(message.payload)
        if stream == "hand_pose":
            poses.setdefault(trajectory, {})[message.time_ns] = data["values"]
        elif stream == "swivel_angle":
            angles.setdefault(trajectory, {})[message.time_ns] = data["value"]
        elif data["kind"] == "subject_change":
            drifts[trajectory] = data["data"]["sample"]
    return {
        name: {
            "X": np.array([pose[t] for t in sorted(pose) if t in angles[name]]),
            "y": np.array([angles[name][t] for t in sorted(pose) if t in angles[name]]),
            "drift": drifts.get(name),
        }
        for name, pose in poses.items()
    }


SETTLE = 150
"""Samples after a drift that an update is given before its RMSE counts (``rmse_settled`` of :func:`evaluate`)."""


def evaluate(
    model, recording_path, trajectories=("test1", "test2", "test3", "test4"), measured_every: int | None = 1
) -> dict[str, dict]:
    """Table I's RMSE of a trained ``model`` on each test trajectory, streamed sample by sample: predict, then
    :meth:`update` with the measured angle. Each trajectory starts from a copy of ``model`` as trained.

    ``measured_every``: the elbow is measured on every such sample only (the first of a trajectory, then every
    ``measured_every``-th), and the model updated with those alone; None, never after training. 1 is the paper's
    prequential protocol, where a model is told every angle before it predicts the next; larger is a robot that
    meets the human's elbow only now and then, where a model must predict from the hand pose alone in between.
    The RMSE is over every sample, measured or not.

    Returns trajectory -> ``{"rmse", "rmse_before", "rmse_after"`` (around the drift sample, None without one),
    ``"rmse_settled"`` (from the :data:`SETTLE`-th sample after the drift on), ``"updates", "seconds"}`` (seconds:
    the whole stream, predictions and updates).
    """
    data = load_trajectories(recording_path)
    results = {}
    for name in trajectories:
        streamed = copy.deepcopy(model)
        X, y, change = data[name]["X"], data[name]["y"], data[name]["drift"]
        start, errors, updates = time.perf_counter(), np.empty(len(y)), 0
        for i, (pose, angle) in enumerate(zip(X, y)):
            errors[i] = streamed.predict_one(pose) - angle
            if measured_every is not None and i % measured_every == 0:
                updates += streamed.update(pose, angle)

        def rmse(part):
            return float(np.sqrt(np.mean(part**2))) if len(part) and change is not None else None

        results[name] = {
            "rmse": float(np.sqrt(np.mean(errors**2))),
            "rmse_before": rmse(errors[:change]),
            "rmse_after": rmse(errors[change:]) if change is not None else None,
            "rmse_settled": rmse(errors[change + SETTLE :]) if change is not None else None,
            "updates": updates,
            "seconds": time.perf_counter() - start,
        }
    return results
