"""Table 2 of MIRA on recordings/physio.mcap: the error of the generated reference per task variation, LSTM against
GRU, beside a mean cycle and the robot's own cycle, over seeds.

    python -m benchmarks.physio_rnn [--seeds 5] [--epochs 60] [--quick] [--sequential | --compare-sequential]

"MIRA: Multi-Joint Imitation with Recurrent Adaptation for Robot-Assisted Rehabilitation", 2024, Table 2 (average
RMSE of the generated sequence against the test subjects' trajectories for five task variations; the LSTM and the
GRU of eqs. 3-12, trained on subjects 1-10, tested on 11-15), and Ashary et al., "Adaptive Motion Imitation for
Robot Assisted Physiotherapy Using DTW and RNN", Table 3 (the shape RMSE of their LSTM, one more variation).

**Data.** For each seed 0..N-1 and each cell, :class:`operators.physio.rnn_reference.RNNReference` (the shipped
settings but ``seed`` and ``epochs``) is trained with eq. 4's loss on every cycle of the train subjects' trials, in
which they follow the robot at its nine speed x range settings. It is tested on the test subjects' deviation
trials: the robot moves at normal speed and range and the subject, on purpose, slower or faster (0.7x, 1.3x), over
a lower or higher range (0.9x, 1.2x), or both (the recording's ``physio/<task>/deviation/*``). Each subject cycle
(one period of the subject's own motion, :func:`operators.physio.rnn_reference.subject_cycles`) gives its DFT
features, the speed measured over the trial, and the generator makes that cycle from them.

**Errors**, joint-weighted by their share of the subject's range (MIRA eq. 2's weights):

- *normalised*: per cycle, in each joint's half range about its middle (:func:`operators.physio.rnn_reference.
  normalised`; the papers' "normalized and scaled" data): the shape alone, blind to range and speed;
- *unnormalised* (rad): over the trial's first three subject cycles, each method's cycle in radians, played from
  the trial's start at the method's own pace, against the subject's recorded samples: range and speed count.

**Rows** (per variation), each in the generated cycle's place:

- LSTM, GRU: the generator, fed the cycle's measured features; its cycle spans the measured range about the
  measured middle and is played at the period of the measured speed;
- mean cycle, no inputs: the train subjects' mean cycle of the exercise (rad), played at the normal period;
- mean cycle, the inputs' range and speed: that cycle's shape scaled as the generator's is, to the measured range
  and middle, and played at the measured speed (what the generator gives if it learns only the mean shape);
- robot's cycle: the robot's own motion, the one the subject was shown (normal speed and range).

Rows give mean +- std over the seeds of the per-seed mean over the variation's test cycles, for MIRA's exercise
(the diagonal arm lift) and Ashary et al.'s (the hammer), the papers' values beside.

The seeds run as Ray tasks (``benchmarks.seeds``), ``--sequential`` one after another in this process (the same
numbers), ``--compare-sequential`` both ways in one run.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from benchmarks.seeds import add_arguments, run_seeds
from operators.physio.dft_features import DFTFeatures
from operators.physio.rnn_reference import RNNReference, normalised, subject_cycles
from operators.physio.trials import RECORDING, trials

VARIATIONS = (
    "slower speed",
    "faster speed",
    "lower range",
    "higher range",
    "higher range + faster speed",
    "higher range + slower speed",
)
"""The deviation trials' variations (recordings/README.md)."""
PAPER = {  # MIRA Table 2: LSTM, GRU (no GRU value for its combination); Ashary et al. Table 3: shape RMSE (LSTM)
    "slower speed": (0.060, 0.076, 0.006),
    "faster speed": (0.050, 0.055, 0.005),
    "lower range": (0.043, 0.046, 0.003),
    "higher range": (0.033, 0.033, 0.003),
    "higher range + faster speed": (0.052, None, None),
    "higher range + slower speed": (None, None, 0.005),
}
CELLS = ("lstm", "gru")
BASELINES = ("mean", "mean_scaled", "robot")
LABELS = {
    "lstm": "LSTM",
    "gru": "GRU",
    "mean": "mean cycle, no inputs",
    "mean_scaled": "mean cycle, the inputs' range and speed",
    "robot": "robot's cycle",
}
TASKS = ("diagonal_lift", "hammer")
NORMAL_PERIOD_S = DFTFeatures().normal_period_s
PLAYED_CYCLES = 3


def weighted_rmse(predicted: np.ndarray, actual: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Per item, the RMSE of ``predicted`` against ``actual`` (n, samples, joints), the joints weighted by
    ``weights`` (n, joints, summing to 1)."""
    return np.sqrt((weights * ((predicted - actual) ** 2).mean(axis=1)).sum(axis=1))


def range_shares(cycles: np.ndarray) -> np.ndarray:
    """Each joint's share of the summed peak-to-peak range of each item (n, samples, joints) -> (n, joints)."""
    ranges = np.ptp(cycles, axis=1)
    return ranges / ranges.sum(axis=1, keepdims=True)


def played(cycle: np.ndarray, phase: np.ndarray) -> np.ndarray:
    """``cycle`` (samples, joints), one period, read at cycle phases ``phase`` (n,): linear, wrapping round."""
    size = len(cycle)
    position = np.mod(phase, 1.0) * size
    below = np.floor(position).astype(int) % size
    weight = (position - np.floor(position))[:, None]
    return (1 - weight) * cycle[below] + weight * cycle[(below + 1) % size]


class Deviations:
    """The test cycles of one task's deviation trials, and what the unnormalised error plays them against."""

    def __init__(self, recording, task: str, extractor: DFTFeatures):
        self.trials = list(trials(recording, task, deviation=True))
        self.features, self.cycles, self.truths = subject_cycles(self.trials, extractor, PLAYED_CYCLES)
        self.variation = np.array([truth["variation"] for truth in self.truths])
        size = self.cycles.shape[1]
        self.trial_of = np.repeat(np.arange(len(self.trials)), PLAYED_CYCLES)
        self.robot_cycles = np.concatenate(
            [trial.reference[: PLAYED_CYCLES * size].reshape(PLAYED_CYCLES, size, -1) for trial in self.trials]
        )
        self.centres = (self.cycles.max(axis=1) + self.cycles.min(axis=1)) / 2
        self.ranges = np.ptp(self.cycles, axis=1)
        self.speeds = self.features[:, 0, -2]  # every joint's speed input is the trial's measured one
        self.windows = []  # per trial: (times from its start (s), subject samples) over its first subject cycles
        for trial in self.trials:
            seconds = (trial.times - trial.times[0]) / 1e9
            inside = seconds < PLAYED_CYCLES * trial.truth["subject_period_s"] - 1e-9
            self.windows.append((seconds[inside], trial.subject[inside], trial.reference[inside]))

    def unnormalised(self, cycles_rad: np.ndarray, periods: np.ndarray) -> np.ndarray:
        """Per trial, the range-weighted RMSE (rad) of the cycles (one per test cycle, rad) played from the trial's
        start, cycle k over the subject's k-th period, each at its ``periods`` (s), against the subject."""
        errors = []
        for index, (seconds, subject, _) in enumerate(self.windows):
            own = np.flatnonzero(self.trial_of == index)
            which = np.minimum((seconds / self.truths[own[0]]["subject_period_s"]).astype(int), len(own) - 1)
            predicted = np.empty_like(subject)
            for k, cycle in enumerate(own):
                at = which == k
                predicted[at] = played(cycles_rad[cycle], seconds[at] / periods[cycle])
            errors.append(weighted_rmse(predicted[None], subject[None], range_shares(subject[None]))[0])
        return np.array(errors)

    def robot_unnormalised(self) -> np.ndarray:
        """Per trial, the error of the robot's recorded motion against the subject's, as :meth:`unnormalised`."""
        return np.array(
            [
                weighted_rmse(robot[None], subject[None], range_shares(subject[None]))[0]
                for _, subject, robot in self.windows
            ]
        )

    def normalised_error(self, shapes: np.ndarray) -> np.ndarray:
        """Per test cycle, the normalised error of ``shapes`` (n, samples, joints, half ranges)."""
        return weighted_rmse(normalised(shapes), normalised(self.cycles), range_shares(self.cycles))

    def by_variation(self, per_item: np.ndarray, per_trial: bool = False) -> dict[str, float]:
        labels = np.array([trial.truth["variation"] for trial in self.trials]) if per_trial else self.variation
        return {variation: float(per_item[labels == variation].mean()) for variation in VARIATIONS}


def table_2(seeds: int = 5, epochs: int | None = None, quick: bool = False, recording=RECORDING, options=None) -> dict:
    """MIRA's Table 2 on ``recording``, trained with seeds 0..``seeds``-1: ``{(task, metric): {method:
    {variation: [per-seed values]}}}`` with metric ``normalised`` or ``unnormalised`` and the methods of
    :data:`CELLS` and :data:`BASELINES` (the baselines, which do not train, have one value); under ``"speed"``
    ``{task: {variation: (mean measured speed input, the subject's speed factor)}}``; under ``"seconds"`` ``{cell:
    per-seed training times}``. ``epochs``: the shipped settings' when None; ``quick``: 3 epochs, a smoke run;
    ``options``: how the seeds run (:func:`benchmarks.seeds.add_arguments`; None: as Ray tasks)."""
    epochs = 3 if quick else epochs
    extractor = DFTFeatures()
    features, cycles, train_truths = subject_cycles(
        trial for trial in trials(recording) if trial.truth["split"] == "train"
    )
    tests = {task: Deviations(recording, task, extractor) for task in TASKS}
    results: dict = {"seconds": {cell: [] for cell in CELLS}, "speed": {}}
    for task, test in tests.items():
        speed = {}
        for variation in VARIATIONS:
            chosen = test.variation == variation
            speed[variation] = (
                float(test.speeds[chosen].mean()),
                float(test.truths[int(np.flatnonzero(chosen)[0])]["subject_speed_factor"]),
            )
        results["speed"][task] = speed
        for metric in ("normalised", "unnormalised"):
            results[(task, metric)] = {
                method: {variation: [] for variation in VARIATIONS} for method in CELLS + BASELINES
            }
        train_task = np.array([truth["task"] == task for truth in train_truths])
        mean_cycle = cycles[train_task].mean(axis=0)  # rad
        shape = normalised(mean_cycle)
        n = len(test.cycles)
        measured_periods = NORMAL_PERIOD_S / test.speeds
        scaled = test.centres[:, None, :] + test.ranges[:, None, :] / 2 * shape
        baselines = {
            "mean": (np.broadcast_to(mean_cycle, test.cycles.shape), np.full(n, NORMAL_PERIOD_S)),
            "mean_scaled": (scaled, measured_periods),
        }
        for name, (cycles_rad, periods) in baselines.items():
            _add(
                results,
                task,
                name,
                test.by_variation(test.normalised_error(cycles_rad)),
                test.by_variation(test.unnormalised(cycles_rad, periods), per_trial=True),
            )
        _add(
            results,
            task,
            "robot",
            test.by_variation(test.normalised_error(test.robot_cycles)),
            test.by_variation(test.robot_unnormalised(), per_trial=True),
        )
    per_seed = run_seeds(seed_cells, range(seeds), epochs, features, cycles, tests, options=options, numbers=untimed)
    for cells in per_seed:
        for cell, result in cells.items():
            results["seconds"][cell].append(result["seconds"])
            for task in tests:
                _add(results, task, cell, *result[task])
    return results


def seed_cells(seed: int, epochs: int | None, features, cycles, tests: dict[str, Deviations]) -> dict[str, dict]:
    """One seed's generators, each cell trained and tested: cell -> ``{"seconds": training time, task:
    (normalised error by variation, unnormalised error by variation)}``."""
    results = {}
    for cell in CELLS:
        model = RNNReference(cell, seed=seed, **({} if epochs is None else {"epochs": epochs}))
        start = time.perf_counter()
        model.learn_many(features, cycles)
        results[cell] = {"seconds": time.perf_counter() - start}
        for task, test in tests.items():
            shapes = model.predict_many(test.features)
            generated = test.centres[:, None, :] + test.ranges[:, None, :] / 2 * normalised(shapes)
            results[cell][task] = (
                test.by_variation(test.normalised_error(shapes)),
                test.by_variation(test.unnormalised(generated, NORMAL_PERIOD_S / test.speeds), per_trial=True),
            )
    return results


def untimed(cells: dict[str, dict]) -> dict[str, dict]:
    """A seed's results without its training times: what any run of the seed must repeat."""
    return {
        cell: {task: errors for task, errors in result.items() if task != "seconds"} for cell, result in cells.items()
    }


def _add(results: dict, task: str, method: str, normalised_values: dict, unnormalised_values: dict) -> None:
    for metric, values in (("normalised", normalised_values), ("unnormalised", unnormalised_values)):
        for variation, value in values.items():
            results[(task, metric)][method][variation].append(value)


def _cell(values: list[float]) -> str:
    return f"{np.mean(values):.3f} ± {np.std(values):.3f}" if len(values) > 1 else f"{values[0]:.3f}"


def format_table_2(results: dict) -> str:
    """The tables of :func:`table_2`'s results, the papers' values beside ours (Markdown)."""
    lines = []
    for task in TASKS:
        whose = "MIRA" if task == "diagonal_lift" else "Ashary et al."
        for metric in ("normalised", "unnormalised"):
            methods = CELLS + (("mean", "robot") if metric == "normalised" else BASELINES)
            unit = (
                "half ranges, the shape alone"
                if metric == "normalised"
                else ("rad, played at each method's pace over three subject cycles")
            )
            header = [LABELS[method] for method in methods] + (
                ["LSTM (MIRA)", "GRU (MIRA)", "LSTM (Ashary et al. Table 3)"] if metric == "normalised" else []
            )
            lines += [
                f"\n{task} ({whose}'s exercise; test subjects 11-15 deviating), {metric} error ({unit})",
                "",
                "| variation | " + " | ".join(header) + " |",
                "|---" * (len(header) + 1) + "|",
            ]
            table = results[(task, metric)]
            for variation in VARIATIONS:
                cells = [_cell(table[method][variation]) for method in methods]
                if metric == "normalised":
                    cells += ["-" if value is None else f"{value:.3f}" for value in PAPER[variation]]
                lines.append(f"| {variation} | {' | '.join(cells)} |")
        speeds = results["speed"][task]
        lines.append(
            "\nspeed input (measured over the trial) against the subject's speed factor, the robot's 1.0: "
            + ", ".join(f"{variation} {measured:.3f} / {true:.1f}" for variation, (measured, true) in speeds.items())
        )
    seconds = results["seconds"]
    seeds = len(next(iter(seconds.values())))
    lines.append(
        "\ntraining (s, mean over "
        + str(seeds)
        + " seeds): "
        + ", ".join(f"{cell.upper()} {np.mean(seconds[cell]):.1f}" for cell in CELLS)
    )
    return "\n".join(lines)


def print_table(results: dict) -> None:
    """Print :func:`table_2`'s results as :func:`format_table_2` lays them out."""
    print(format_table_2(results))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=5, help="train with seeds 0..N-1 (default 5)")
    parser.add_argument("--epochs", type=int, default=None, help="training epochs (default: the shipped models')")
    parser.add_argument("--quick", action="store_true", help="3 epochs: a smoke run")
    add_arguments(parser)
    args = parser.parse_args(argv)
    print(f"MIRA Table 2 on the test subjects' deviation trials, {args.seeds} seeds")
    print_table(table_2(args.seeds, args.epochs, args.quick, options=args))


if __name__ == "__main__":
    main()
