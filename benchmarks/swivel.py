"""Table I of Su et al. on recordings/swivel.mcap, the drift triggers, the pipeline's own recording, and the swivel
controller in a closed MuJoCo loop, in one run.

    python -m benchmarks.swivel [--seeds 10] [--quick] [--no-pipeline] [--sequential | --compare-sequential]

Su et al., "An Incremental Learning Framework for Human-like Redundancy Optimization of Anthropomorphic
Manipulators", IEEE (Table I: RMSE and cumulative predictive time of IN-DCNN, DCNN, LSTM, FFNN and CFNN on four
test trajectories of 1500 samples, ten runs).

Models (``operators.swivel.in_dcnn.MODELS``): IN-DCNN guarded (ours, ``update="guarded"``, page_hinkley: the
``in_dcnn`` operator's default), IN-DCNN (the paper's update and trigger; then with eq. 12's closed form, and with
eqs. 14-16's subset masks), DCNN (the paper's, Fig. 5 and eq. 8:
the same network learning online, every parameter, one Adam step a sample), the CNN that never updates, DCNN
retrained (from scratch on everything seen, at IN-DCNN's triggers: not the paper's, an extra row), LSTM, FFNN,
CFNN; and three rows not in the paper: IN-DCNN guarded on drift (ours with a challenger started at a detection
only, ``challenger="on_drift"``: its default until 2026-12-25), RLS every sample (our guarded update less its
trigger and guard: the FC layer learns every sample by recursive least squares and is always served) and the previous angle (each prediction the
angle measured just before: persistence, the first baseline of a stream, which the prequential protocol allows). For each seed 0..N-1 (the model's ``seed``, which it passes to ``seeded``):

- trained with ``learn_many`` on the ``train`` trajectory (timed);
- streamed over test1-4 with ``evaluate``: predict each sample, then ``update`` with the measured angle, each
  trajectory from a copy of the trained model. Reported: the RMSE of each trajectory (rad), before and after the
  subject change of test3 and test4 (the recording's ``subject_change`` sample) and from the 150th sample after
  it on ("settled"), the updates (changes of the predicting FC layer), and the cumulative processing time of a
  trajectory (s, predictions and updates: the paper's sum of ct).
- One stream, as the pipeline plays it: train, test1, test2, test3, test4 one after the other through one model,
  so that test3's update is carried into test4 (IN-DCNN guarded and the CNN that never updates).

Triggers (``QueryStrategy``: paper, adwin, page_hinkley) on the errors of the CNN that never updates: false alarms
over 12,000 of one subject's samples (subject A throughout, reaching and tracking in turn, drawn by the recording's
generator with seeds of its own), and on test3 and test4 the delay of the first detection after the subject change
(samples) and the detections before it.

The pipeline (unless ``--no-pipeline``): ``pipelines/swivel_imitation.yaml`` run as shipped (seed 0's model: the
shipped weights), its recording's ``swivel_error`` split by trajectory, against the one-stream run of seed 0.

Targets, printed met or not per trajectory: IN-DCNN guarded's settled RMSE <= 0.10 rad on test3 and <= 0.22 on
test4; on every trajectory, before and after its drift, no worse than the CNN that never updates; in one stream
test4's RMSE before its drift within 10% of the never-updated CNN's on test4 alone; the pipeline's recording the
same (and its after-drift RMSE within 0.02 rad of the one-stream run's). Means over seeds, the worst seed beside.

Controller: the circle of ``benchmarks.swivel_control`` (its module docstring says how the loop runs) for
``task_priority`` and ``paper``, with the median of ``step``'s wall time (target: at most 300 us);
``python -m benchmarks.swivel_control`` gives the null-space term's whole comparison.

``--quick``: one seed, the models trained on the first 500 training samples, a 1 s loop, no pipeline: a smoke run.
The seeds' models run as Ray tasks (``benchmarks.seeds``), ``--sequential`` one after another in this process (the
same numbers), ``--compare-sequential`` both ways in one run.
"""

from __future__ import annotations

import argparse
import copy
import tempfile
import time
from pathlib import Path

import numpy as np
import orjson

from benchmarks import swivel_control
from benchmarks.seeds import add_arguments, run_seeds
from operators.swivel.in_dcnn import MODELS, SETTLE, QueryStrategy, evaluate, load_trajectories

ROOT = Path(__file__).resolve().parent.parent
RECORDING = ROOT / "recordings" / "swivel.mcap"
PIPELINE = ROOT / "pipelines" / "swivel_imitation.yaml"
TESTS = ("test1", "test2", "test3", "test4")
STREAM = ("train",) + TESTS
DRIFTED = ("test3", "test4")
OURS, NONE, PAPERS, PREVIOUS = "IN-DCNN guarded", "no-update CNN", "IN-DCNN", "previous angle"
TRIGGERS = ("paper", "adwin", "page_hinkley")
STATIONARY = 12_000  # samples of subject A for the false alarms
TARGET_SETTLED = {"test3": 0.10, "test4": 0.22}
PARTS = {
    "test1": ("rmse",),
    "test2": ("rmse",),
    "test3": ("rmse_before", "rmse_after"),
    "test4": ("rmse_before", "rmse_after"),
}  # the parts no worse than never updating

PAPER_RMSE = {  # Table I, RMSE (rad), Task 1-4
    "IN-DCNN": ("0.1820 ± 0.0278", "0.1540 ± 0.0223", "0.2187 ± 0.0249", "0.2017 ± 0.0175"),
    "DCNN": ("0.1866 ± 0.0562", "0.1761 ± 0.0623", "0.2292 ± 0.0422", "0.2026 ± 0.0485"),
    "LSTM": ("1.2714 ± 0.0562", "1.3452 ± 0.0623", "1.2980 ± 0.0607", "1.3575 ± 0.0579"),
    "FFNN": ("0.1848 ± 0.1677", "0.1631 ± 0.1331", "0.2172 ± 0.1468", "0.2019 ± 0.1655"),
    "CFNN": ("0.1948 ± 0.1319", "0.1762 ± 0.1205", "0.2271 ± 0.1327", "0.1994 ± 0.1244"),
}
PAPER_TIME = {  # Table I, sum of ct (s), Task 1-4
    "IN-DCNN": ("23.79 ± 0.15", "22.73 ± 0.19", "27.91 ± 0.14", "26.64 ± 0.13"),
    "DCNN": ("2426.2 ± 9.04", "2440.0 ± 9.23", "2509.4 ± 9.77", "2450.6 ± 9.10"),
    "LSTM": ("1571.0 ± 5.14", "1576.0 ± 5.11", "1882.3 ± 5.13", "1594.9 ± 5.10"),
    "FFNN": ("195.70 ± 2.21", "191.11 ± 2.34", "201.44 ± 3.09", "190.34 ± 2.74"),
    "CFNN": ("204.81 ± 3.22", "198.70 ± 3.40", "198.94 ± 3.11", "196.21 ± 3.48"),
}


def mean_std(values, digits: int) -> str:
    return f"{np.mean(values):.{digits}f} ± {np.std(values):.{digits}f}"


def check(name: str, passed: bool, detail: str) -> None:
    print(f"  [{'met' if passed else 'NOT MET'}] {name}: {detail}")


def rmse(errors) -> float:
    return float(np.sqrt(np.mean(np.square(errors))))


def seed_models(seed: int, train_samples: int | None) -> tuple[dict[str, dict], dict[str, object]]:
    """Every model of one seed: model -> {"train": s, trajectory -> {quantity -> value}}, and the trained models of
    IN-DCNN guarded and the no-update CNN."""
    train = load_trajectories(RECORDING)["train"]
    X, y = train["X"][:train_samples], train["y"][:train_samples]
    results, trained = {}, {}
    for name, kind in MODELS.items():
        model = kind(seed=seed)
        start = time.perf_counter()
        model.learn_many(X, y)
        results[name] = {"train": time.perf_counter() - start}
        if name in (OURS, NONE):
            trained[name] = copy.deepcopy(model)
        results[name] |= evaluate(model, RECORDING, TESTS)
    return results, trained


def run_models(seeds: int, train_samples: int | None, options) -> tuple[dict[str, dict], dict[str, list]]:
    """model -> {"train": [s per seed], trajectory -> {quantity -> [per seed]}}, and the trained models of
    IN-DCNN guarded and the no-update CNN per seed; the seeds as ``options`` ask (benchmarks.seeds)."""
    print(
        f"training on {len(load_trajectories(RECORDING)['train']['y'][:train_samples])} samples of 'train'; "
        f"streaming {', '.join(TESTS)}; seeds 0..{seeds - 1}"
    )
    per_seed = run_seeds(seed_models, range(seeds), train_samples, options=options, numbers=untimed)
    results = {
        name: {
            "train": [result[name]["train"] for result, _ in per_seed],
            **{
                trajectory: {
                    quantity: [result[name][trajectory][quantity] for result, _ in per_seed]
                    for quantity in per_seed[0][0][name][trajectory]
                }
                for trajectory in TESTS
            },
        }
        for name in MODELS
    }
    for name in MODELS:
        print(f"  {name}: done ({sum(results[name]['train']):.1f} s training in all)", flush=True)
    return results, {name: [models[name] for _, models in per_seed] for name in (OURS, NONE)}


def untimed(seed_result) -> dict:
    """A seed's results without the wall times (training, a trajectory's seconds): what any run must repeat."""
    results, _ = seed_result
    return {
        name: {
            trajectory: {quantity: value for quantity, value in quantities.items() if quantity != "seconds"}
            for trajectory, quantities in model.items()
            if trajectory != "train"
        }
        for name, model in results.items()
    }


def stream_errors(model, trajectories=STREAM) -> dict[str, np.ndarray]:
    """Prediction errors of ``model`` streamed over ``trajectories`` one after the other, the model carried on."""
    data, model, errors = load_trajectories(RECORDING), copy.deepcopy(model), {}
    for name in trajectories:
        errors[name] = np.empty(len(data[name]["y"]))
        for i, (pose, angle) in enumerate(zip(data[name]["X"], data[name]["y"])):
            errors[name][i] = model.predict_one(pose) - angle
            model.update(pose, angle)
    return errors


def parts(errors: dict[str, np.ndarray]) -> dict[str, dict[str, float]]:
    """trajectory -> rmse, rmse_before, rmse_after, rmse_settled (the last three on drifted trajectories)."""
    drifts = {name: load_trajectories(RECORDING)[name]["drift"] for name in DRIFTED}
    result = {}
    for name in TESTS:
        error = errors[name]
        result[name] = {"rmse": rmse(error)}
        if name in drifts:
            change = drifts[name]
            result[name] |= {
                "rmse_before": rmse(error[:change]),
                "rmse_after": rmse(error[change:]),
                "rmse_settled": rmse(error[change + SETTLE :]),
            }
    return result


def print_model_tables(results: dict[str, dict], seeds: int) -> None:
    drifts = {name: load_trajectories(RECORDING)[name]["drift"] for name in DRIFTED}
    row = "{:<26}{:<20}" + "{:>18}" * len(TESTS)
    print(f"\nTable I: RMSE (rad) and cumulative time per trajectory (s), mean ± std over {seeds} seeds")
    print(row.format("model", "quantity", *TESTS))
    for name, collected in results.items():
        print(row.format(name, "RMSE (rad)", *(mean_std(collected[t]["rmse"], 4) for t in TESTS)))
        if name in PAPER_RMSE:
            print(row.format("", "  paper RMSE (rad)", *PAPER_RMSE[name]))
        print(row.format("", "sum ct (s)", *(mean_std(collected[t]["seconds"], 3) for t in TESTS)))
        if name in PAPER_TIME:
            print(row.format("", "  paper sum ct (s)", *PAPER_TIME[name]))
        print(row.format("", "updates", *(mean_std(collected[t]["updates"], 1) for t in TESTS)))
        print(row.format("", "training (s)", mean_std(collected["train"], 2), "", "", ""))

    columns = [f"{t} {part}" for t in DRIFTED for part in ("before", "after", "settled")]
    row = "{:<26}" + "{:>17}" * len(columns)
    print(
        f"\nRMSE (rad) before / after the subject change (test3 at {drifts['test3']}, test4 at {drifts['test4']}) "
        f"and from its {SETTLE}th sample on (settled), mean ± std (not in the paper)"
    )
    print(row.format("model", *columns))
    for name, collected in results.items():
        print(
            row.format(
                name,
                *(
                    mean_std(collected[t][f"rmse_{part}"], 4)
                    for t in DRIFTED
                    for part in ("before", "after", "settled")
                ),
            )
        )

    print("\nThe paper's IN-DCNN against its baselines (means over seeds)")
    for baseline in ("DCNN", NONE, "DCNN retrained"):
        for t in DRIFTED:
            ours, theirs = (float(np.mean(results[n][t]["rmse_after"])) for n in (PAPERS, baseline))
            print(
                f"  {t} after the drift: IN-DCNN {ours:.4f}, {baseline} {theirs:.4f} rad: IN-DCNN "
                f"{'better' if ours < theirs else 'NOT better'}"
            )
    print("\nThe last measured angle (persistence), which the prequential stream gives every model (means over seeds)")
    for name in (OURS, PAPERS):
        for t in TESTS:
            model, previous = (float(np.mean(results[n][t]["rmse"])) for n in (name, PREVIOUS))
            print(
                f"  {t}: {name} {model:.4f}, previous angle {previous:.4f} rad: {name} "
                f"{'better' if model < previous else f'NOT better ({model / previous:.1f}x its RMSE)'}"
            )
    for name in (PAPERS, OURS):
        for t in TESTS:
            incremental, online = (float(np.mean(results[n][t]["seconds"])) for n in (name, "DCNN"))
            retrained = float(np.mean(results["DCNN retrained"][t]["seconds"]))
            print(
                f"  {t} sum ct: {name} {incremental:.3f} s, DCNN {online:.3f} s ({online / incremental:.1f}x), "
                f"DCNN retrained {retrained:.3f} s ({retrained / incremental:.1f}x)"
            )


def worst(values) -> str:
    return f"worst seed {max(values):.4f}"


def print_targets(results: dict[str, dict], streams: list[dict], fresh: list[dict]) -> None:
    """The targets on the per-trajectory runs and on the one-stream runs, per trajectory."""
    print(f"\nTargets, {OURS} (means over seeds)")
    for t, bound in TARGET_SETTLED.items():
        values = results[OURS][t]["rmse_settled"]
        check(f"{t}: settled RMSE <= {bound}", np.mean(values) <= bound, f"{np.mean(values):.4f} rad, {worst(values)}")
    for label, ours_of, none_of in (
        ("each trajectory alone", lambda t, q: results[OURS][t][q], lambda t, q: results[NONE][t][q]),
        ("one stream", lambda t, q: [s[t][q] for s in streams], lambda t, q: [s[t][q] for s in fresh]),
    ):
        for t, quantities in PARTS.items():
            for quantity in quantities:
                ours, none = np.array(ours_of(t, q=quantity)), np.array(none_of(t, q=quantity))
                check(
                    f"{label}, {t} {quantity.removeprefix('rmse_').replace('rmse', 'whole')}: no worse than never "
                    f"updating",
                    ours.mean() <= none.mean(),
                    f"{ours.mean():.4f} vs {none.mean():.4f} rad, worse on {int(np.sum(ours > none))} of "
                    f"{len(ours)} seeds",
                )
    carried = np.array([s["test4"]["rmse_before"] for s in streams])
    alone = np.array(results[NONE]["test4"]["rmse_before"])
    check(
        "one stream, test4 before its drift within 10% of a fresh never-updated CNN's",
        carried.mean() <= 1.1 * alone.mean(),
        f"{carried.mean():.4f} vs {alone.mean():.4f} rad ({carried.mean() / alone.mean():.2f}x), "
        f"beyond 1.1x on {int(np.sum(carried > 1.1 * alone))} of {len(carried)} seeds",
    )
    for t, bound in TARGET_SETTLED.items():
        values = [s[t]["rmse_settled"] for s in streams]
        check(
            f"one stream, {t}: settled RMSE <= {bound}",
            np.mean(values) <= bound,
            f"{np.mean(values):.4f} rad, {worst(values)}",
        )


def stationary_stream(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """:data:`STATIONARY` samples of subject A, reaching and tracking in turn, from the recording's generator."""
    from operators.physio.subject import SmoothNoise
    from operators.swivel.human_arm import HumanArm
    from recordings import generate

    rng, arm, poses, angles = np.random.default_rng([7919, seed]), HumanArm(), [], []
    for piece in range(STATIONARY // 1500):
        X = generate._hand_poses(rng, arm, ("reaching", "tracking")[piece % 2], 1500)
        times = np.arange(len(X)) / generate.SWIVEL_HZ
        poses.append(X)
        angles.append(generate.human_swivel(X) + SmoothNoise(rng, (0.05, 0.5))(times, generate.SWIVEL_VARIABILITY))
    return np.vstack(poses), np.concatenate(angles)


def detections(trigger: str, errors: np.ndarray) -> np.ndarray:
    """The samples at which ``trigger`` detects a drift in a stream of errors."""
    query, fired = QueryStrategy(trigger), []
    for i, error in enumerate(errors):
        query.observe(error, None)
        if query.detected:
            fired.append(i)
    return np.array(fired, dtype=int)


def print_trigger_table(models: list) -> None:
    data = load_trajectories(RECORDING)
    found = {trigger: {"false": [], "test3": [], "test4": [], "early": []} for trigger in TRIGGERS}
    for seed, model in enumerate(models):
        X, y = stationary_stream(seed)
        stationary = np.array([model.predict_one(pose) for pose in X]) - y
        drifted = {t: np.array([model.predict_one(pose) for pose in data[t]["X"]]) - data[t]["y"] for t in DRIFTED}
        for trigger in TRIGGERS:
            found[trigger]["false"].append(len(detections(trigger, stationary)))
            early = 0
            for t in DRIFTED:
                fired, change = detections(trigger, drifted[t]), data[t]["drift"]
                after = fired[fired >= change]
                found[trigger][t].append(after[0] - change if len(after) else np.nan)
                early += int(np.sum(fired < change))
            found[trigger]["early"].append(early)
    print(
        f"\nDrift triggers on the never-updated CNN's errors, {len(models)} seeds: false alarms in {STATIONARY:,} "
        f"samples of one subject (A), delay of the first detection after the subject change (samples), "
        f"detections before it on test3 + test4"
    )
    row = "{:<14}{:>26}{:>22}{:>22}{:>16}"
    print(row.format("trigger", "false alarms (per 1000)", "test3 delay", "test4 delay", "before drift"))
    for trigger, counts in found.items():
        delay = {
            t: f"{np.nanmean(counts[t]):.0f} [{np.nanmin(counts[t]):.0f}, {np.nanmax(counts[t]):.0f}]"
            if not np.all(np.isnan(counts[t]))
            else "never"
            for t in DRIFTED
        }
        print(
            row.format(
                trigger,
                f"{np.mean(counts['false']):.1f} ({1000 * np.mean(counts['false']) / STATIONARY:.2f})",
                delay["test3"],
                delay["test4"],
                f"{np.mean(counts['early']):.1f}",
            )
        )


def run_pipeline() -> dict[str, np.ndarray]:
    """The shipped pipeline, recorded to a temporary file: its ``swivel_error`` per trajectory (by sample time)."""
    from flowcore import pipeline
    from flowcore.recording import read
    from flowcore.runtime import Runtime

    times: dict[str, dict[int, int]] = {}
    for message in read(RECORDING, keys=["swivel/*/swivel_angle"]):
        trajectory = message.key.split("/")[1]
        times.setdefault(trajectory, {})[message.time_ns] = len(times.get(trajectory, {}))
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "swivel_imitation.mcap"
        text = PIPELINE.read_text().replace("record: {path: out/swivel_imitation.mcap}", f"record: {{path: '{out}'}}")
        text = text.replace("namespace: swivel_imitation", "namespace: swivel_imitation_benchmark")
        (Path(folder) / "pipeline.yaml").write_text(text)
        start = time.perf_counter()
        code = Runtime(pipeline.load(Path(folder) / "pipeline.yaml"), log=lambda line: None).run()
        print(f"\npipeline: exit {code}, {time.perf_counter() - start:.0f} s")
        errors = {name: np.full(len(samples), np.nan) for name, samples in times.items()}
        for message in read(out, keys=["swivel_imitation_benchmark/swivel_error"]):
            for name, samples in times.items():
                if message.time_ns in samples:
                    errors[name][samples[message.time_ns]] = orjson.loads(message.payload)["value"]
    return errors


def print_pipeline_check(recorded: dict[str, np.ndarray], stream: dict, fresh: dict) -> None:
    """The targets on the pipeline's recording, and its agreement with the one-stream run of seed 0."""
    missing = {name: int(np.isnan(error).sum()) for name, error in recorded.items() if np.isnan(error).any()}
    ours = parts(recorded)
    print(
        f"The pipeline's recording, RMSE (rad) per trajectory part (missing errors: {missing or 'none'}); "
        f"beside it seed 0 in one stream and the never-updated CNN"
    )
    for t in TESTS:
        print(
            f"  {t}: "
            + ", ".join(
                f"{q.removeprefix('rmse_').replace('rmse', 'whole')} {v:.4f} "
                f"(one stream {stream[t][q]:.4f}, never updated {fresh[t][q]:.4f})"
                for q, v in ours[t].items()
            )
        )
    print("Targets, the pipeline's recording")
    for t, bound in TARGET_SETTLED.items():
        check(f"{t}: settled RMSE <= {bound}", ours[t]["rmse_settled"] <= bound, f"{ours[t]['rmse_settled']:.4f} rad")
        check(
            f"{t}: after-drift RMSE within 0.02 rad of the one-stream run's",
            abs(ours[t]["rmse_after"] - stream[t]["rmse_after"]) <= 0.02,
            f"{ours[t]['rmse_after']:.4f} vs {stream[t]['rmse_after']:.4f} rad",
        )
    for t, quantities in PARTS.items():
        for quantity in quantities:
            check(
                f"{t} {quantity.removeprefix('rmse_').replace('rmse', 'whole')}: no worse than never updating",
                ours[t][quantity] <= fresh[t][quantity],
                f"{ours[t][quantity]:.4f} vs {fresh[t][quantity]:.4f} rad",
            )
    check(
        "test4 before its drift within 10% of a fresh never-updated CNN's",
        ours["test4"]["rmse_before"] <= 1.1 * fresh["test4"]["rmse_before"],
        f"{ours['test4']['rmse_before']:.4f} vs {fresh['test4']['rmse_before']:.4f} rad",
    )


def print_controller_table(duration_s: float) -> None:
    loops = {mode: swivel_control.circle(*swivel_control.ROWS[mode], duration_s) for mode in ("task_priority", "paper")}
    swivel_control.print_table(
        f"Swivel controller, the circle of benchmarks.swivel_control for {duration_s:g} s", loops
    )
    print("\nTargets")
    for mode, result in loops.items():
        check(
            f"{mode}: median step time <= 300 us",
            result["step median (us)"] <= 300,
            f"{result['step median (us)']:.0f} us",
        )


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.swivel", description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1 per model (default 10)")
    parser.add_argument("--quick", action="store_true", help="1 seed, 500 training samples, a 1 s loop, no pipeline")
    parser.add_argument("--no-pipeline", action="store_true", help="leave out the run of the shipped pipeline")
    add_arguments(parser)
    args = parser.parse_args(argv)
    seeds, train_samples, duration_s = (1, 500, 1.0) if args.quick else (args.seeds, None, 2.0)
    if seeds < 1:
        parser.error("--seeds must be at least 1")
    start = time.perf_counter()
    results, trained = run_models(seeds, train_samples, args)
    print_model_tables(results, seeds)
    streams = [parts(stream_errors(model)) for model in trained[OURS]]
    fresh = [{t: {q: v[i] for q, v in results[NONE][t].items()} for t in TESTS} for i in range(seeds)]
    print_targets(results, streams, fresh)
    print_trigger_table(trained[NONE])
    if not (args.quick or args.no_pipeline):
        print_pipeline_check(run_pipeline(), streams[0], fresh[0])
    print_controller_table(duration_s)
    print(f"\ntotal {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
