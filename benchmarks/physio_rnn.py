"""Table 2 of MIRA on recordings/physio.mcap: the RMSE of the generated reference per task variation, LSTM against
GRU, over seeds.

    python -m benchmarks.physio_rnn [--seeds 5] [--epochs 60] [--quick]

"MIRA: Multi-Joint Imitation with Recurrent Adaptation for Robot-Assisted Rehabilitation", 2024, Table 2 (average
RMSE of the generated sequence against the test subjects' trajectories for five task variations; the LSTM and the
GRU of eqs. 3-12, trained on subjects 1-10, tested on 11-15).

For each seed 0..N-1 and each cell, :class:`operators.physio.rnn_reference.RNNReference` (the shipped settings but
``seed`` and ``epochs``) is trained with eq. 4's loss on every cycle of the train subjects (both exercises, all nine
variations) and generates, from the DFT features of each test subject's cycle (``dft_features``), that cycle. The
error is taken in the units the network works in, each joint's half range about its middle
(:func:`operators.physio.rnn_reference.normalised`; the papers' "normalized and scaled" data), and the joints are
weighted by their share of the exercise's motion range (MIRA eq. 2's weights, the recording's Table 1 ranges), so a
joint that barely moves, whose normalised cycle is mostly sensor noise, counts as little as it does in the cost. The
variations are trials of the recording: slower (slow speed, normal range), faster (fast, normal), lower range
(normal, low), higher range (normal, high), and MIRA's combination, higher range and faster speed (fast, high).
Rows give mean +- std over the seeds of the per-seed mean over the variation's test cycles, for MIRA's exercise (the
diagonal arm lift) and Ashary et al.'s (the hammer), beside the paper's values. "robot's cycle" puts the robot's own
reference cycle, the one the subject imitated, in the generated one's place: how far the subjects are from what
they were shown, a floor the features can hardly take a generator below.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from operators.physio.dft_features import DFTFeatures
from operators.physio.rnn_reference import RNNReference, normalised, subject_cycles
from operators.physio.trials import RECORDING, trials

VARIATIONS = {  # Table 2's rows: (speed, range) of the recording's trials
    "slower speed": ("slow", "normal"),
    "faster speed": ("fast", "normal"),
    "lower range": ("normal", "low"),
    "higher range": ("normal", "high"),
    "combination (higher range + faster speed)": ("fast", "high"),
}
PAPER = {  # MIRA Table 2: LSTM, GRU (the paper has no GRU value for the combination)
    "slower speed": (0.060, 0.076),
    "faster speed": (0.050, 0.055),
    "lower range": (0.043, 0.046),
    "higher range": (0.033, 0.033),
    "combination (higher range + faster speed)": (0.052, None),
}
CELLS = ("lstm", "gru")
TASKS = ("diagonal_lift", "hammer")


def weighted_rmse(generated: np.ndarray, cycles: np.ndarray) -> np.ndarray:
    """Per cycle, the RMSE of ``generated`` normalised cycles (n, samples, joints) against the subject's ``cycles``
    (rad, normalised here), the joints weighted by their share of the cycle's summed range."""
    ranges = np.ptp(cycles, axis=1)
    weights = ranges / ranges.sum(axis=1, keepdims=True)
    per_joint = ((generated - normalised(cycles)) ** 2).mean(axis=1)
    return np.sqrt((weights * per_joint).sum(axis=1))


def table_2(seeds: int = 5, epochs: int | None = None, quick: bool = False, recording=RECORDING) -> dict:
    """MIRA's Table 2 on ``recording``, trained with seeds 0..``seeds``-1: ``{(task, variation): {cell: per-seed RMSEs, "robot": [the RMSE of the
    robot's own cycle, the one the subject imitated, in the generated one's place]}}``, and under ``"seconds"``
    ``{cell: per-seed training times}``. ``epochs``: the shipped settings' when None; ``quick``: 3 epochs, a smoke
    run."""
    epochs = 3 if quick else epochs
    features, cycles, truths = subject_cycles(trials(recording), DFTFeatures())
    robot = np.concatenate([trial.reference.reshape(trial.truth["cycles"], trial.truth["cycle_samples"], -1)
                            for trial in trials(recording)])
    train = np.array([truth["split"] == "train" for truth in truths])
    rows = {(task, variation): np.array([truth["split"] == "test" and truth["task"] == task
                                         and (truth["speed"], truth["range"]) == wanted for truth in truths])
            for task in TASKS for variation, wanted in VARIATIONS.items()}
    results: dict = {row: {cell: [] for cell in CELLS} for row in rows}
    for row, chosen in rows.items():
        results[row]["robot"] = [float(weighted_rmse(normalised(robot[chosen]), cycles[chosen]).mean())]
    results["seconds"] = {cell: [] for cell in CELLS}
    for seed in range(seeds):
        for cell in CELLS:
            model = RNNReference(cell, seed=seed, **({} if epochs is None else {"epochs": epochs}))
            start = time.perf_counter()
            model.learn_many(features[train], cycles[train])
            results["seconds"][cell].append(time.perf_counter() - start)
            for row, chosen in rows.items():
                results[row][cell].append(float(weighted_rmse(model.predict_many(features[chosen]),
                                                              cycles[chosen]).mean()))
    return results


def format_table_2(results: dict) -> str:
    """The table of :func:`table_2`'s results, the paper's values beside ours (Markdown)."""
    lines = []
    for task in TASKS:
        lines += [f"\n{task} (test subjects 11-15; {'MIRA' if task == 'diagonal_lift' else 'Ashary et al.'}'s "
                  f"exercise)", "",
                  "| task variation | LSTM (ours) | GRU (ours) | robot's cycle | LSTM (paper) | GRU (paper) |",
                  "|---|---|---|---|---|---|"]
        for variation in VARIATIONS:
            row = results[(task, variation)]
            ours = [f"{np.mean(row[cell]):.3f} ± {np.std(row[cell]):.3f}" for cell in CELLS]
            ours.append(f"{row['robot'][0]:.3f}")
            paper = ["-" if value is None else f"{value:.3f}" for value in PAPER[variation]]
            lines.append(f"| {variation} | {' | '.join(ours)} | {' | '.join(paper)} |")
    seconds = results["seconds"]
    seeds = len(next(iter(seconds.values())))
    lines.append("\ntraining (s, mean over " + str(seeds) + " seeds): " +
                 ", ".join(f"{cell.upper()} {np.mean(seconds[cell]):.1f}" for cell in CELLS))
    return "\n".join(lines)


def print_table(results: dict) -> None:
    """Print :func:`table_2`'s results as :func:`format_table_2` lays them out."""
    print(format_table_2(results))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=5, help="train with seeds 0..N-1 (default 5)")
    parser.add_argument("--epochs", type=int, default=None, help="training epochs (default: the shipped models')")
    parser.add_argument("--quick", action="store_true", help="3 epochs: a smoke run")
    args = parser.parse_args(argv)
    print(f"MIRA Table 2: RMSE of the generated cycle (normalised, joints weighted by range), {args.seeds} seeds")
    print_table(table_2(args.seeds, args.epochs, args.quick))


if __name__ == "__main__":
    main()
