"""Swivel prediction where the elbow is measured only now and then: the comparison the prequential protocol of
Table I cannot make.

    python -m benchmarks.swivel_sparse [--seeds 3] [--every 1 10 50 0]

In Table I's protocol (``benchmarks.swivel``) every model is told each sample's measured swivel angle before it
predicts the next, and persistence (the last measured angle, :class:`~operators.swivel.in_dcnn.PreviousAngle`)
beats every model there. A robot that imitates a human needs the angle where the human's elbow is not measured: here
the angle of a test trajectory's first sample and then of every ``--every``-th one is measured and given to the
models' ``update`` (0: none after training), and every sample is predicted, from the hand pose (the models) or from
the last measured angle (persistence). For each seed 0..N-1 the models are trained on the ``train`` trajectory, then
streamed over test1-4 (:func:`~operators.swivel.in_dcnn.evaluate` with ``measured_every``). Printed: each model's
RMSE (rad) on test1-4 together, and after the subject change of test3 and test4 together, as the mean over seeds
and the spread (min-max); and whether our update (IN-DCNN guarded) beats persistence at each spacing.

The data is ours: ``recordings/swivel.mcap``'s generator decides how smoothly the angle moves between samples (which
sets persistence's error at each spacing) and how well the hand pose determines the angle (which sets the models').
``python -m benchmarks.swivel_real`` has the real captures.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from benchmarks.swivel import DRIFTED, RECORDING, TESTS
from operators.swivel.in_dcnn import MODELS, evaluate, load_trajectories

COMPARED = ("previous angle", "no-update CNN", "RLS every sample", "IN-DCNN guarded on drift", "IN-DCNN guarded")
OURS, PERSISTENCE = "IN-DCNN guarded", "previous angle"


def run(seeds: int, spacings: list[int]) -> dict[tuple[str, int], dict[str, list[float]]]:
    """(model, spacing) -> {"all": RMSE per seed over test1-4, "after": over test3-4 after their drift}."""
    data = load_trajectories(RECORDING)
    train = data["train"]
    results: dict[tuple[str, int], dict[str, list[float]]] = {}
    for seed in range(seeds):
        for name in COMPARED:
            model = MODELS[name](seed=seed)
            model.learn_many(train["X"], train["y"])
            for every in spacings:
                scored = evaluate(model, RECORDING, TESTS, measured_every=every or None)
                squares = [scored[t]["rmse"] ** 2 * len(data[t]["y"]) for t in TESTS]
                after = [scored[t]["rmse_after"] ** 2 * (len(data[t]["y"]) - data[t]["drift"]) for t in DRIFTED]
                entry = results.setdefault((name, every), {"all": [], "after": []})
                entry["all"].append(float(np.sqrt(sum(squares) / sum(len(data[t]["y"]) for t in TESTS))))
                entry["after"].append(
                    float(np.sqrt(sum(after) / sum(len(data[t]["y"]) - data[t]["drift"] for t in DRIFTED)))
                )
    return results


def cell(values: list[float]) -> str:
    return f"{np.mean(values):.4f} ({min(values):.4f}-{max(values):.4f})"


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=3, help="seeds 0..N-1 per model (default 3)")
    parser.add_argument(
        "--every", type=int, nargs="+", default=[1, 10, 50, 0], help="measured every N samples; 0: never (default)"
    )
    args = parser.parse_args(argv)
    start = time.perf_counter()
    results = run(args.seeds, args.every)
    said = {every: f"every {every}" if every else "never" for every in args.every}
    print(f"swivel RMSE (rad), the elbow measured on a trajectory's first sample and then {', '.join(said.values())};")
    print(f"mean over {args.seeds} seeds (min-max); test1-4 together | test3-4 after their subject change")
    print(f"{'model':24s} " + " ".join(f"{said[every]:>40s}" for every in args.every))
    for name in COMPARED:
        cells = [f"{cell(results[(name, e)]['all'])} | {cell(results[(name, e)]['after'])}" for e in args.every]
        print(f"{name:24s} " + " ".join(f"{c:>40s}" for c in cells))
    for every in args.every:
        ours, persistence = (np.mean(results[(name, every)]["all"]) for name in (OURS, PERSISTENCE))
        verdict = "better" if ours < persistence else "NOT better"
        print(f"{said[every]}: {OURS} {verdict} than persistence ({ours / persistence:.2f}x its RMSE)")
    print(f"({time.perf_counter() - start:.0f} s)")


if __name__ == "__main__":
    main()
