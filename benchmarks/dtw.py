"""Online DTW against recomputing the whole DTW at every sample, for the teaching and physiotherapy benchmarks.

    python -m benchmarks.dtw [--references 60 600] [--channels 5] [--repeats 3]

For each reference length m (default 60 and 600 samples, of 5 channels: the teaching joints), a random reference and
a random stream of m samples. Ours: ``operators.dtw.OnlineDTW.update`` on each stream sample (one column of eq. 9
in O(m), numba). Baseline: what a stream needs without it, dtaidistance's C DTW (``operators.dtw.dtw``) of the
reference against the whole stream so far, recomputed at every sample (O(m j) at sample j). Both give the same
cost after every sample (checked). Reported: microseconds per sample (the median over ``repeats`` runs of the
mean over the stream) and the ratio.

:func:`online_dtw_rows` gives the rows, :func:`print_online_dtw` prints them; other benchmarks import both.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from operators.dtw import OnlineDTW, dtw


def per_sample_us(step, samples: int, repeats: int) -> float:
    """Microseconds per call of ``step(j)`` for ``j`` in ``range(samples)``: the median over ``repeats`` passes of
    each pass's mean (the median, so that one pass slowed by the machine does not move it)."""
    runs = []
    for _ in range(repeats):
        start = time.perf_counter()
        for j in range(samples):
            step(j)
        runs.append((time.perf_counter() - start) / samples * 1e6)
    return float(np.median(runs))


def online_dtw_rows(references=(60, 600), channels: int = 5, repeats: int = 3, seed: int = 0) -> list[dict]:
    """One row per reference length: ``{"reference", "online_us", "recompute_us", "ratio"}`` (see the module)."""
    rng = np.random.default_rng(seed)
    rows = []
    for m in references:
        reference, stream = rng.normal(size=(m, channels)), rng.normal(size=(m, channels))
        online = OnlineDTW(reference)
        costs = np.empty(m)

        def ours(j):
            if j == 0:
                online.reset()
            costs[j] = online.update(stream[j])

        def recompute(j):
            costs[j] = dtw(reference, stream[: j + 1])

        online_us = per_sample_us(ours, m, repeats)
        checked = costs.copy()
        recompute_us = per_sample_us(recompute, m, repeats)
        np.testing.assert_allclose(checked, costs, rtol=1e-10)
        rows.append(
            {"reference": m, "online_us": online_us, "recompute_us": recompute_us, "ratio": recompute_us / online_us}
        )
    return rows


def print_online_dtw(rows: list[dict]) -> None:
    print(
        "| reference (samples) | OnlineDTW.update (us/sample) | dtaidistance, whole DTW per sample (us/sample) "
        "| ratio |"
    )
    print("|---|---|---|---|")
    for row in rows:
        print(f"| {row['reference']} | {row['online_us']:.2f} | {row['recompute_us']:.1f} | {row['ratio']:.0f}x |")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--references", type=int, nargs="+", default=[60, 600])
    parser.add_argument("--channels", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    print_online_dtw(online_dtw_rows(tuple(args.references), args.channels, args.repeats))


if __name__ == "__main__":
    main()
