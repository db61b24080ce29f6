"""IN-DCNN (operators/swivel): the query strategy, the FC-only update, seeding, and the in_dcnn operator."""

import dataclasses
import inspect
import re
import shutil

import numpy as np
import pytest
import torch
from pydantic import ValidationError

from flowcore import InputError
from flowcore.files import WriteRefused
from flowcore.testing import OperatorHarness
from operators.swivel.in_dcnn import (
    DCNN,
    INDCNN,
    MODELS,
    WEIGHTS,
    GuardedHead,
    NoUpdateCNN,
    PreviousAngle,
    QueryStrategy,
    evaluate,
    load_trajectories,
)
from operators.swivel.in_dcnn.__main__ import main as train_or_evaluate
from operators.swivel.in_dcnn_op import OPERATOR_PARAMETERS, INDCNNOperator, INDCNNParams
from operators.swivel.in_dcnn_settings import DEFAULTS

RNG = np.random.default_rng(3)
X = RNG.uniform(-0.5, 0.5, (400, 6))
Y = 0.4 * X[:, 2] - 0.3 * np.sin(2 * X[:, 3])
TINY = dict(epochs=3, fc_epochs=3)


def _errors(step: float, samples: int = 1000) -> np.ndarray:
    return np.abs(np.random.default_rng(0).normal(0, 0.05, samples)) + step * (np.arange(samples) >= samples // 2)


def _detections(trigger, errors):
    query, fired = QueryStrategy(trigger), []
    for i, error in enumerate(errors):
        query.observe(error, i)
        if query.detected:
            fired.append(i)
    return query, fired


@pytest.mark.parametrize("trigger", ["adwin", "page_hinkley"])
def test_detectors_fire_on_a_step_not_on_10000_stationary_errors(trigger):
    assert _detections(trigger, _errors(0.0, 10_000))[1] == []
    fired = _detections(trigger, _errors(0.3, 10_000))[1]
    assert fired and 5000 <= fired[0] < 5100


def test_the_papers_query_fires_without_drift_at_the_rate_of_its_hard_samples():
    """Eq. 13 stores every error above 0.4 times the 99th percentile of the errors before it: on stationary
    half-normal errors three in ten, so the store of 500 overflows every 1650 samples or so without any drift."""
    query, fired = _detections("paper", _errors(0.0, 10_000))
    assert 0.25 < query.counts["hard"] / 10_000 < 0.35
    assert len(fired) == query.counts["hard"] // 501 >= 5


def test_paper_query_stores_hard_samples_and_resets():
    query = QueryStrategy(zeta=100)
    due = [query.observe(error, i) for i, error in enumerate(_errors(0.3))]
    updates = [samples for samples in due if samples is not None]
    assert [len(samples) for samples in updates] == [101] * len(updates) and len(updates) >= 4
    assert all(i >= 500 for i in updates[-1])  # after the step every sample is hard
    assert query.counts["hard"] == 101 * len(updates) + len(query.store)


def test_each_setting_goes_to_its_part_and_the_others_keep_that_parts_defaults():
    model = INDCNN(update="guarded", zeta=7, margin=0.2, epochs=1)
    model.learn_many(X[:50], Y[:50])
    strategy, guard = QueryStrategy(), GuardedHead([0.0])
    assert (model.strategy.zeta, model.strategy.xi, model.strategy.drift_window) == (7, strategy.xi, 150)
    assert (model.guard.margin, model.guard.alpha, model.guard.pool_size) == (0.2, guard.alpha, guard.pool_size)
    assert (model.epochs, model.batch_size, model.prior) == (1, NoUpdateCNN().batch_size, guard.prior)
    with pytest.raises(TypeError, match="takes no setting spann: the settings are those of QueryStrategy"):
        INDCNN(spann=5)


def test_fc_only_update_changes_only_the_fc_weights():
    model = INDCNN(zeta=10, **TINY)
    model.learn_many(X[:300], Y[:300])
    before = {name: value.clone() for name, value in model.net.state_dict().items()}
    model.install(model.retrain(X[300:], Y[300:] + 0.5))
    changed = {name for name, value in model.net.state_dict().items() if not torch.equal(value, before[name])}
    assert changed == {"head.1.weight", "head.1.bias"}


def test_predictions_are_the_torch_networks_before_and_after_an_update():
    model = INDCNN(**TINY)
    model.learn_many(X[:300], Y[:300])

    def through_torch(poses):
        with torch.no_grad():
            return model.net(model._inputs(poses)).numpy() * model.y_std + model.y_mean

    for _ in range(2):
        assert np.array([model.predict_one(x) for x in X[300:]]) == pytest.approx(through_torch(X[300:]), abs=1e-5)
        model.install(model.retrain(X[300:], Y[300:] + 0.5))


def test_retrain_is_pure():
    model = INDCNN(**TINY)
    model.learn_many(X, Y)
    before = {name: value.clone() for name, value in model.net.state_dict().items()}
    model.retrain(X[:50], Y[:50])
    assert all(torch.equal(value, before[name]) for name, value in model.net.state_dict().items())


def _stream_predictions(seed):
    model = INDCNN(zeta=20, seed=seed, **TINY)
    model.learn_many(X[:300], Y[:300])
    predictions = []
    for pose, angle in zip(X[300:], Y[300:] + 0.3):
        predictions.append(model.predict_one(pose))
        model.update(pose, angle)
    return predictions, model.updates


def test_same_seed_same_predictions():
    first, updates = _stream_predictions(1)
    assert updates > 0
    assert _stream_predictions(1) == (first, updates)
    assert _stream_predictions(2)[0] != first


def test_saved_weights_load_back(tmp_path):
    model = NoUpdateCNN(epochs=2)
    model.learn_many(X, Y)
    model.save(tmp_path / "a.pt")
    model.save(tmp_path / "b.pt")
    assert (tmp_path / "a.pt").read_bytes() == (tmp_path / "b.pt").read_bytes()
    loaded = NoUpdateCNN()
    loaded.load(tmp_path / "a.pt")
    assert loaded.predict_one(X[0]) == model.predict_one(X[0])
    with pytest.raises(ValueError, match="expansion"):
        NoUpdateCNN(expansion="training").load(tmp_path / "a.pt")


def test_a_weights_file_that_is_not_this_models_is_refused_naming_it(tmp_path):
    """A wrong weights path went unchecked until the run, which ended in torch's traceback, advising to load the
    file with weights_only=False (running any code in it); another model's weights in a bare KeyError. The
    parameter is checked with the pipeline, and another model's state is an InputError naming the file."""
    notes = tmp_path / "notes.pt"
    notes.write_text("mine")
    for given, said in [
        (notes, "not a model saved by INDCNN.save (not torch.save's archive)"),
        (tmp_path / "none.pt", "no such file; give a model saved by INDCNN.save"),
        (tmp_path, "is a folder; give a model saved by INDCNN.save"),
    ]:
        with pytest.raises(ValidationError, match=re.escape(f"{given}: {said}")):
            INDCNNParams(weights=str(given))
    other = tmp_path / "other.pt"
    torch.save({"w": torch.zeros(2)}, other)
    assert INDCNNParams(weights=str(other)).weights == str(other)  # weights of torch's: read once it runs
    with pytest.raises(InputError, match=re.escape(f"{other}: not a model saved by INDCNN.save (it has no expansion")):
        NoUpdateCNN().load(other)


@pytest.mark.parametrize(
    "recording, said",
    [("nowhere.mcap", "nowhere.mcap: no such recording"), ("teaching.mcap", "teaching.mcap: no channel matches")],
    ids=["missing", "not-a-swivel-recording"],
)
def test_training_on_a_recording_it_cannot_use_is_a_one_line_error(tmp_path, capsys, recording, said):
    """A missing recording, or one of another system, ended `train` in a RecordingError's traceback."""
    given = WEIGHTS.parents[3] / "recordings" / recording
    with pytest.raises(SystemExit) as refused:
        train_or_evaluate(["train", str(given), str(tmp_path / "w.pt")])
    error = capsys.readouterr().err
    assert refused.value.code == 2 and said in error and "Traceback" not in error, error
    assert list(tmp_path.iterdir()) == []


def _run(**params):
    op = OperatorHarness(INDCNNOperator, **params)
    for i, (pose, angle) in enumerate(zip(X, Y + 0.4 * (np.arange(len(Y)) >= 250))):
        op.feed("pose", {"values": list(pose)}, i)
        op.feed("swivel", {"value": float(angle)}, i)
    op.end()
    return op.emitted, op.counters


def test_operator_trains_from_the_stream_predicts_and_updates_deterministically():
    params = dict(update="paper", trigger="paper", train_samples=150, zeta=30, fc_epochs=3, takeover_samples=5)
    out, counters = _run(**params)
    ports = [port for port, _, _ in out]
    assert ports.count("predicted_swivel") == len(X) - 150 == ports.count("swivel_error")
    assert counters["before_training"] == 150
    events = [data for port, data, _ in out if port == "drift"]
    assert {event["kind"] for event in events} == {"drift", "update"}
    update = next(event for event in events if event["kind"] == "update")
    assert update["data"]["after_samples"] == 5 and update["data"]["samples"] == 31
    assert update["data"]["duration_s"] == 5e-9  # event time: five samples 1 ns apart, from trigger to takeover
    assert counters["updates"] >= 1 and counters["served_by_old_model"] >= 5 * counters["updates"]
    assert "training_ms" in counters  # the wall-clock time goes to the summary, not into the outputs
    assert counters["hard"] > params["zeta"] and counters["detections"] >= counters["updates"]  # the trigger's own
    assert _run(**params)[0] == out


def test_operator_errors_are_predicted_minus_measured_at_the_measured_time():
    out, _ = _run(update="paper", trigger="paper", train_samples=150, zeta=10_000, fc_epochs=1)
    predicted = {t: data["value"] for port, data, t in out if port == "predicted_swivel"}
    errors = {t: data["value"] for port, data, t in out if port == "swivel_error"}
    assert errors[200] == pytest.approx(predicted[200] - float(Y[200]))


def test_operator_starts_from_the_shipped_weights():
    op = OperatorHarness(INDCNNOperator)
    op.feed("pose", {"values": [0.3, -0.2, 0.0, 0.0, 0.0, 0.0]}, 7)
    assert [port for port, _, _ in op.emitted] == ["predicted_swivel"]


@pytest.mark.parametrize(
    "params, name",
    [
        (dict(xi=0), "xi"),
        (dict(zeta=0), "zeta"),
        (dict(quantile=1.5), "quantile"),
        (dict(trigger="cusum"), "trigger"),
        (dict(takeover="soon"), "takeover"),
        (dict(train_samples=1), "train_samples"),
        (dict(weights=str(WEIGHTS), train_samples=100), "weights or train_samples"),
        (dict(update="later"), "update"),
        (dict(min_samples=50, max_samples=20), "max_samples"),
        (dict(subset_dropout=(0.5, 2, 0.1)), "subset_dropout"),
        (dict(margin=1.0), "margin"),
        (dict(pool_size=1), "pool_size"),
        (dict(challenger="sometimes"), "challenger"),
    ],
)
def test_bad_params_name_the_parameter(params, name):
    with pytest.raises(ValidationError, match=name):
        INDCNNParams(**params)


def test_the_operators_defaults_are_the_methods_but_the_update_and_trigger_it_chooses():
    """Each default is written once, in DEFAULTS: the signatures of the method's parts and the operator's
    parameters read it. One written again in a signature or in a Field and then changed fails here, as does an
    operator parameter that is not the method's; and Table I's guarded model is the operator's default."""
    signatures = {
        name: parameter.default
        for part in (INDCNN, QueryStrategy, GuardedHead, NoUpdateCNN)
        for name, parameter in inspect.signature(part).parameters.items()
        if parameter.default is not inspect.Parameter.empty
    }
    assert signatures == dataclasses.asdict(DEFAULTS)
    operator = {name: field.default for name, field in INDCNNParams.model_fields.items()}
    chosen = {
        name: value for name, value in operator.items() if name not in OPERATOR_PARAMETERS and signatures[name] != value
    }
    assert chosen == {"update": "guarded", "trigger": "page_hinkley"} == MODELS["IN-DCNN guarded"].keywords


def _guarded_stream(head, targets_of, samples=600, challenge_at=(200,)):
    """A GuardedHead over features [u, 1], u uniform in [-1, 1]; its events and squared errors per sample."""
    events, errors = [], []
    for i, u in enumerate(np.random.default_rng(1).uniform(-1, 1, samples)):
        if i in challenge_at:
            head.challenge()
        features, target = np.array([u, 1.0]), targets_of(i, u)
        errors.append((head.predict(features) - target) ** 2)
        events.append(head.learn(features, target))
    return events, np.array(errors)


def test_guarded_challenger_is_not_served_unless_it_predicts_better():
    """On a stationary stream with noise a challenger started at a false alarm is dropped, and the trained layer
    predicts throughout."""
    noise = np.random.default_rng(2).normal(0, 0.3, 600)
    head = GuardedHead(np.array([1.0, 0.0]), max_samples=300)
    events, _ = _guarded_stream(head, lambda i, u: u + noise[i], challenge_at=(100,))
    assert [event for event in events if event] == ["dropped"]
    assert head.served == 0 and len(head.pool) == 1 and np.array_equal(head.pool[0], [1.0, 0.0])


def test_guarded_recalibration_learns_the_new_concept_and_returns_to_the_old():
    head = GuardedHead(np.array([1.0, 0.0]))
    events, errors = _guarded_stream(head, lambda i, u: 1 - 2 * u if 200 <= i < 400 else u)
    assert [(i, event) for i, event in enumerate(events) if event] == [(219, "took_over"), (403, "returned")]
    assert errors[300:400].max() < 0.05 and errors[404:].max() < 1e-12  # the old layer as it was


def test_an_always_learning_challenger_follows_a_change_no_detector_saw():
    """No challenge() is called. With challenger="always" the challenger learning from the start takes over soon
    after the change (its memory of the old concept makes it a compromise until a detection would restart it) and
    the trained layer comes back with the old concept; with "on_drift" nothing learns and the trained layer
    mispredicts the whole change."""
    results = {}
    for challenger in ("always", "on_drift"):
        head = GuardedHead(np.array([1.0, 0.0]), challenger=challenger)
        events, errors = _guarded_stream(head, lambda i, u: 1 - 2 * u if 200 <= i < 400 else u, challenge_at=())
        results[challenger] = [(i, event) for i, event in enumerate(events) if event], errors
    (always, always_errors), (on_drift, on_drift_errors) = results["always"], results["on_drift"]
    assert [event for _, event in always] == ["took_over", "returned"] and 200 < always[0][0] < 250
    assert always_errors[300:400].mean() < 0.3 * on_drift_errors[300:400].mean() and always_errors[450:].max() < 1e-12
    assert on_drift == [] and on_drift_errors[300:400].mean() > 2


def test_an_always_learning_challenger_starts_again_after_one_is_dropped():
    """On a stationary stream with noise each challenger is dropped after max_samples; another starts at once, so a
    change after the drops is still learnt without a detection (one started only at the stream's start is not)."""
    noise = np.random.default_rng(2).normal(0, 0.3, 600)
    head = GuardedHead(np.array([1.0, 0.0]), max_samples=100)
    events, errors = _guarded_stream(head, lambda i, u: (1 - 2 * u if i >= 350 else u) + noise[i], challenge_at=())
    assert events[:300].count("dropped") == 3 and errors[450:].mean() < 0.5 * errors[350:450].mean()


def test_guarded_pool_keeps_the_trained_layer_when_full():
    head = GuardedHead(np.array([1.0, 0.0]), pool_size=2)
    events, _ = _guarded_stream(
        head, lambda i, u: (-u if i < 400 else 2 * u) if i >= 200 else u, challenge_at=(200, 400)
    )
    assert events.count("took_over") == 2 and len(head.pool) == 2
    assert np.array_equal(head.pool[0], [1.0, 0.0]) and head.pool[1] == pytest.approx([2.0, 0.0], abs=0.1)


def test_a_guarded_update_that_fires_without_drift_does_not_make_predictions_worse():
    """test1 and test2 have no drift; page_hinkley fires on them all the same (the error level changes with the
    motion), and the guarded update is no worse there than the model that never updates."""
    data = load_trajectories("recordings/swivel.mcap")
    for name in ("test1", "test2"):
        never, guarded = NoUpdateCNN(), INDCNN(update="guarded", trigger="page_hinkley")
        for model in (never, guarded):
            model.load(WEIGHTS)
        errors = {never: [], guarded: []}
        for pose, angle in zip(data[name]["X"], data[name]["y"]):
            for model in errors:
                errors[model].append(model.predict_one(pose) - angle)
                model.update(pose, angle)
        assert guarded.strategy.counts["detections"] > 0, "nothing fired: the test would show nothing"
        assert np.sqrt(np.mean(np.square(errors[guarded]))) <= np.sqrt(np.mean(np.square(errors[never])))


def test_incremental_loss_is_the_minimiser_of_eq_11():
    """The closed form of eq. 12: the gradient of prior / 2 |w - w_t|^2 + 1/2 sum (f(x) - psi)^2 vanishes there."""
    model = INDCNN(incremental_loss=True, prior=3.0, **TINY)
    model.learn_many(X[:300], Y[:300])
    start = {name: value.clone() for name, value in model.net.head.state_dict().items()}
    model.install(model.retrain(X[300:], Y[300:] + 0.5))
    layer = model.net.head[1]
    targets = torch.as_tensor((Y[300:] + 0.5 - model.y_mean) / model.y_std, dtype=torch.float32)
    with torch.no_grad():
        features = model.net.features(model._inputs(X[300:]))
    loss = 0.5 * ((layer(features).squeeze(-1) - targets) ** 2).sum() + 1.5 * (
        ((layer.weight - start["1.weight"]) ** 2).sum() + ((layer.bias - start["1.bias"]) ** 2).sum()
    )
    gradients = torch.autograd.grad(loss, [layer.weight, layer.bias])
    assert max(float(gradient.abs().max()) for gradient in gradients) < 1e-4
    assert not torch.equal(layer.weight, start["1.weight"])


def test_subset_dropout_changes_only_the_weights_of_subsets_with_a_probability():
    """Eqs. 14-16: with probabilities (1, 0, 0) only the third of the FC weights with the smallest squares moves."""
    model = INDCNN(subset_dropout=(1.0, 0.0, 0.0), **TINY)
    model.learn_many(X[:300], Y[:300])
    before = model.net.head[1].weight.detach().clone()[0]
    after = model.retrain(X[300:], Y[300:] + 0.5)["head.1.weight"][0]
    small = before**2 < torch.quantile(before**2, 1 / 3)
    assert torch.equal(after[~small], before[~small])
    assert not torch.equal(after[small], before[small])


def test_the_papers_dcnn_learns_every_parameter_online():
    model = DCNN(epochs=2)
    model.learn_many(X[:300], Y[:300])
    before = {name: value.clone() for name, value in model.net.state_dict().items()}
    for pose, angle in zip(X[300:310], Y[300:310] + 0.5):
        assert model.update(pose, angle)
    changed = {name for name, value in model.net.state_dict().items() if not torch.equal(value, before[name])}
    parameters = {name for name, _ in model.net.named_parameters()}
    assert changed == parameters  # every parameter; batch norm's running statistics stay the training set's


def test_operator_guarded_update_learns_the_step_deterministically():
    params = dict(train_samples=150)  # the defaults: update guarded, trigger page_hinkley
    out, counters = _run(**params)
    kinds = [data["kind"] for port, data, _ in out if port == "drift"]
    assert "drift" in kinds and "update" in kinds and counters["took_over"] >= 1
    errors = np.array([data["value"] for port, data, _ in out if port == "swivel_error"])
    assert np.sqrt(np.mean(errors[-100:] ** 2)) < 0.5 * np.sqrt(np.mean(errors[100:150] ** 2))  # after the step
    assert _run(**params)[0] == out


def test_training_writes_over_neither_its_recording_nor_a_file_it_did_not_make_and_replaces_earlier_weights(tmp_path):
    recording = tmp_path / "swivel.mcap"
    recording.write_bytes(b"\x89MCAP0\r\n a recording")
    mine = tmp_path / "notes.pt"
    mine.write_text("mine")
    for weights in (recording, mine, tmp_path, mine / "w.pt"):  # the recording; a file it did not make; a folder;
        # a path below a file (it trained, then failed to make the folder, with a traceback)
        with pytest.raises(SystemExit) as refused:  # refused at once, before any training
            train_or_evaluate(["train", str(recording), str(weights)])
        assert refused.value.code == 2
    shutil.copy(WEIGHTS, tmp_path / "earlier.pt")
    with pytest.raises(SystemExit):  # the recording given is the weights file it would write
        train_or_evaluate(["train", str(tmp_path / "earlier.pt"), str(tmp_path / "earlier.pt")])
    model = NoUpdateCNN()
    model.load(WEIGHTS)
    with pytest.raises(WriteRefused, match="is not a PyTorch weights file"):
        model.save(mine)
    model.save(tmp_path / "earlier.pt")  # earlier weights are replaced
    INDCNN().load(tmp_path / "earlier.pt")
    assert recording.read_bytes() == b"\x89MCAP0\r\n a recording" and mine.read_text() == "mine"
    assert sorted(path.name for path in tmp_path.iterdir()) == ["earlier.pt", "notes.pt", "swivel.mcap"]


def test_training_refuses_a_models_weights_another_program_saved(tmp_path, capsys):
    """Any torch.save archive at the weights path was taken for earlier weights and replaced: `train rec.mcap
    my_pretrained.pt` wrote over a user's own model. Weights flowcore saves carry its mark; others are refused
    before the training, kept as they were."""
    theirs = tmp_path / "my_pretrained.pt"
    torch.save({"encoder": torch.ones(3)}, theirs)
    before = theirs.read_bytes()
    with pytest.raises(SystemExit) as refused:
        train_or_evaluate(["train", str(WEIGHTS.parents[3] / "recordings" / "swivel.mcap"), str(theirs)])
    error = capsys.readouterr().err
    assert refused.value.code == 2 and "that flowcore did not write (its state has no 'written_by'" in error, error
    assert theirs.read_bytes() == before
    shipped = tmp_path / "shipped.pt"
    shutil.copy(WEIGHTS, shipped)  # flowcore's own: replaced
    model = NoUpdateCNN()
    model.load(WEIGHTS)
    model.save(shipped)


def test_evaluate_gives_a_model_the_angle_measured_on_every_nth_sample_only():
    """The sparse protocol of benchmarks.swivel_sparse: persistence measured every 10th sample predicts, between,
    the angle of the last measured one; never measured, the training set's last; every sample, the paper's."""
    recording = WEIGHTS.parents[3] / "recordings" / "swivel.mcap"
    data = load_trajectories(recording)
    model = PreviousAngle()
    model.learn_many(data["train"]["X"], data["train"]["y"])
    y = data["test1"]["y"]

    def rmse(predicted) -> float:
        return float(np.sqrt(np.mean((predicted - y) ** 2)))

    held = np.concatenate([[data["train"]["y"][-1]], y[:-1]])  # each sample's prediction: the angle before it
    every_tenth = np.concatenate([[data["train"]["y"][-1]], y[(np.arange(1, len(y)) - 1) // 10 * 10]])
    scored = {every: evaluate(model, recording, ("test1",), measured_every=every)["test1"] for every in (1, 10, None)}
    assert scored[1]["rmse"] == pytest.approx(rmse(held)) == evaluate(model, recording, ("test1",))["test1"]["rmse"]
    assert scored[10]["rmse"] == pytest.approx(rmse(every_tenth))
    assert scored[None]["rmse"] == pytest.approx(rmse(np.full(len(y), data["train"]["y"][-1])))
    assert scored[1]["rmse"] < scored[10]["rmse"] < scored[None]["rmse"]


def test_the_documented_train_command_makes_the_shipped_weights_again(tmp_path):
    """The module docstring and the README promise that `python -m operators.swivel.in_dcnn train
    recordings/swivel.mcap operators/swivel/weights/in_dcnn.pt` rebuilds the shipped file byte for byte."""
    rebuilt = tmp_path / "in_dcnn.pt"
    train_or_evaluate(["train", str(WEIGHTS.parents[3] / "recordings" / "swivel.mcap"), str(rebuilt)])
    assert rebuilt.read_bytes() == WEIGHTS.read_bytes()
