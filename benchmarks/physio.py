"""The physiotherapy methods (Ashary et al.; MIRA) on recordings/physio.mcap, in one run.

    python -m benchmarks.physio [--quick] [--repeats 3] [--seeds 5] [--sequential | --compare-sequential]

A. Ashary, M. M. Rayguru, J. Dowdy, N. Taghavi, D. O. Popa, "Adaptive Motion Imitation for Robot Assisted
Physiotherapy Using Dynamic Time Warping and Recurrent Neural Network", PETRA 2024 (Table 2: SODTW cost per speed
mode); "MIRA: Multi-Joint Imitation with Recurrent Adaptation for Robot-Assisted Rehabilitation", 2024 (Table 2:
RMSE of the generated reference per task variation, LSTM against GRU).

1. **SODTW update per sample.** For references of 60 and 600 samples (4 joints, random), a random subject stream
   of as many samples. Ours: ``SegmentOnlineDTW.update`` (one ``OnlineDTW`` column per joint, O(m)) with either
   local cost (the norm, eq. 1 and the default, and its square); the one-joint ``OnlineDTW.update`` beside it
   (``benchmarks.dtw``). Baseline: what a stream needs without an online DTW, dtaidistance's DTW of each joint's
   reference against the whole stream so far, recomputed at every sample (its ``inner_dist`` the same local
   cost). Both give the same per-joint costs after every sample (checked). Microseconds per sample, median of
   ``repeats`` runs; targets: at most 10 us a sample at 600, at least 50 times faster than recomputing.
2. **SODTW cost per speed mode and per range** (the ``sodtw`` operator's defaults: cycles of 60, a lead of 10,
   range weights), mean +- std over the 15 subjects of each subject's mean per-cycle cost, per task, next to
   Ashary et al.'s Table 2 (their units, not ours: the ratios slow / fast and normal / fast are what compares),
   with each local cost. Scored two ways: over all four joints, and over the papers' joints (hammer: gamma alone,
   Ashary et al.; diagonal lift: alpha, beta, theta, MIRA). Target: fast < normal < slow on every row. Then the
   cost of the test subjects' deviation trials (the robot at normal speed and range, the subject not), per
   variation.
3. **MIRA's Table 2** (from ``benchmarks.physio_rnn``): the error of the generated reference on the test
   subjects' deviation trials per task variation, LSTM and GRU beside a mean cycle and the robot's own cycle,
   normalised and in rad, mean +- std over ``seeds`` seeds.
4. **The closed loop** (``pipelines/physio_adaptation.yaml``): the SODTW cost and the fuzzy decision per cycle;
   beside it, per simulated subject seed (:data:`SUBJECT_SEEDS`), the same loop not adapting (:data:`UNADAPTED`:
   steps of 0.1% a cycle, the exercise as it started), in the same run.
5. **The replay pipeline** (``pipelines/physio_replay.yaml``) timed (``benchmarks.timed``): the recording's span
   over the run's wall time; target at least 20 times real time.

``--quick``: one repeat, one seed of 3 epochs, the replay pipeline on its first 60 s only. ``--seeds 0`` leaves
MIRA's Table 2 out (``python -m benchmarks.physio_rnn`` gives it alone; 5 seeds train for tens of minutes here).
Its seeds run as Ray tasks (``benchmarks.seeds``), ``--sequential`` one after another in this process.
"""

from __future__ import annotations

import argparse
import atexit
import functools
import shutil
import tempfile
from collections import defaultdict
from pathlib import Path

import numpy as np
import orjson
from dtaidistance import dtw as dtaidistance

from benchmarks.dtw import online_dtw_rows, per_sample_us
from benchmarks.seeds import add_arguments
from benchmarks.timed import timed_run
from flowcore import pipeline
from flowcore.recording import read
from operators.dtw import LOCAL_COSTS
from operators.physio.segments import ZENO_JOINTS
from operators.physio.sodtw import SegmentOnlineDTW, segment_costs
from operators.physio.trials import trials

ROOT = Path(__file__).resolve().parent.parent
PAPER_TABLE_2 = {"fast": "10.9 ± 0.9", "normal": "36.8 ± 2.9", "slow": "65 ± 5.3"}  # Ashary et al., Table 2
PAPER_RATIOS = (65 / 10.9, 36.8 / 10.9)  # slow / fast, normal / fast
PAPERS_JOINTS = {"hammer": ("elbow_gamma",), "diagonal_lift": ("shoulder_alpha", "shoulder_beta", "elbow_theta")}
SPEEDS, RANGES = ("fast", "normal", "slow"), ("low", "normal", "high")


def check(name: str, passed: bool, detail: str) -> None:
    print(f"  [{'PASS' if passed else 'FAIL'}] {name}: {detail}")


def mean_std(values, digits: int = 4) -> str:
    return f"{np.mean(values):.{digits}f} ± {np.std(values):.{digits}f}"


def offline_cost(reference: np.ndarray, stream: np.ndarray, local_cost: str) -> float:
    """dtaidistance's DTW of two one-channel sequences with ``local_cost``: the sum along the path of the norm
    (``inner_dist="euclidean"``) or of the squares."""
    if local_cost == "norm":
        return dtaidistance.distance(reference, stream, use_c=True, inner_dist="euclidean")
    return dtaidistance.distance(reference, stream, use_c=True) ** 2


def sodtw_update_rows(references=(60, 600), repeats: int = 3, seed: int = 0) -> list[dict]:
    """One row per reference length and local cost (section 1 of the module): our and the baseline's us per
    sample."""
    rng = np.random.default_rng(seed)
    joints = len(ZENO_JOINTS)
    single = {row["reference"]: row["online_us"] for row in online_dtw_rows(references, channels=1, repeats=repeats)}
    rows = []
    for m in references:
        reference, stream = rng.normal(size=(m, joints)), rng.normal(size=(m, joints))
        columns = [np.ascontiguousarray(reference[:, joint]) for joint in range(joints)]
        for local_cost in LOCAL_COSTS:
            method = SegmentOnlineDTW(joints, local_cost=local_cost)
            ours, baseline = np.empty((m, joints)), np.empty((m, joints))

            def online(j):
                if j == 0:
                    method.begin(reference)
                ours[j] = method.update(stream[j])  # a view: copied here

            def recompute(j):
                baseline[j] = [
                    offline_cost(columns[joint], np.ascontiguousarray(stream[: j + 1, joint]), local_cost)
                    for joint in range(joints)
                ]

            online_us = per_sample_us(online, m, repeats)
            recompute_us = per_sample_us(recompute, m, repeats)
            np.testing.assert_allclose(ours, baseline, rtol=1e-10)
            rows.append(
                {
                    "reference": m,
                    "local_cost": local_cost,
                    "joint_us": single[m],
                    "online_us": online_us,
                    "recompute_us": recompute_us,
                    "ratio": recompute_us / online_us,
                }
            )
    return rows


def print_update_rows(rows: list[dict]) -> None:
    print("\n1. SODTW update per sample (4 joints; us per sample, median of the repeats)")
    print(
        "| reference (samples) | local cost | OnlineDTW.update, one joint (squared) | SegmentOnlineDTW.update, "
        "4 joints | dtaidistance, whole DTW of 4 joints per sample | ratio |"
    )
    print("|---|---|---|---|---|---|")
    for row in rows:
        print(
            f"| {row['reference']} | {row['local_cost']} | {row['joint_us']:.2f} | {row['online_us']:.2f} | "
            f"{row['recompute_us']:.0f} | {row['ratio']:.0f}x |"
        )
    longest = max(row["reference"] for row in rows)
    for row in (row for row in rows if row["reference"] == longest):
        name = f"SODTW update ({row['local_cost']}) at {longest}"
        check(
            f"{name} <= 10 us a sample",
            row["online_us"] <= 10,
            f"{row['online_us']:.2f} us (one joint {row['joint_us']:.2f} us)",
        )
        check(f"{name} >= 50x faster than recomputing", row["ratio"] >= 50, f"{row['ratio']:.0f}x")
    norm, squared = (
        next(row["online_us"] for row in rows if row["reference"] == longest and row["local_cost"] == cost)
        for cost in ("norm", "squared")
    )
    print(f"  norm / squared at {longest}: {norm / squared:.2f}")


def subject_costs(scoring: str, local_cost: str = "norm", deviation: bool = False) -> dict[tuple, list[float]]:
    """(task, "speed" | "range", variation) -> each subject's mean per-cycle SODTW cost, over its trials of that
    variation; with ``deviation``, (task, "deviation", variation) over the test subjects' deviation trials.
    ``scoring``: "all" joints or "papers'" joints."""
    by_subject: dict[tuple, list[float]] = defaultdict(list)
    for trial in trials(deviation=deviation):
        truth = trial.truth
        selected = None
        if scoring != "all":
            selected = [joint in PAPERS_JOINTS[truth["task"]] for joint in ZENO_JOINTS]
        results = segment_costs(
            trial.reference,
            trial.subject,
            truth["cycle_samples"],
            method=SegmentOnlineDTW(len(ZENO_JOINTS), selected=selected, local_cost=local_cost),
        )
        for kind in ("deviation",) if deviation else ("speed", "range"):
            variation = truth["variation"] if deviation else truth[kind]
            by_subject[(truth["task"], kind, variation, truth["subject"])] += [r.combined for r in results]
    grouped: dict[tuple, list[float]] = defaultdict(list)
    for (task, kind, variation, _), costs in by_subject.items():
        grouped[(task, kind, variation)].append(float(np.mean(costs)))
    return grouped


def print_cost_tables() -> None:
    print(
        "\n2. SODTW cost per cycle (norm: rad; squared: rad^2), mean ± std over the 15 subjects of each subject's "
        "mean; Ashary et al.'s Table 2 beside (their units)"
    )
    for local_cost in LOCAL_COSTS:
        for scoring in ("all", "papers'"):
            grouped = subject_costs(scoring, local_cost)
            print(
                f"\nlocal cost {local_cost}, scored over {scoring} joints"
                + (" (hammer: gamma; diagonal lift: alpha, beta, theta)" if scoring != "all" else " (range weights)")
            )
            print(
                "| task | "
                + " | ".join(SPEEDS)
                + " | slow / fast | normal / fast | "
                + " | ".join(f"range {r}" for r in RANGES)
                + " |"
            )
            print("|---" * 9 + "|")
            for task in PAPERS_JOINTS:
                means = [np.mean(grouped[(task, "speed", s)]) for s in SPEEDS]
                cells = [mean_std(grouped[(task, "speed", s)]) for s in SPEEDS]
                cells += [f"{means[2] / means[0]:.1f}", f"{means[1] / means[0]:.1f}"]
                cells += [mean_std(grouped[(task, "range", r)]) for r in RANGES]
                print(f"| {task} | " + " | ".join(cells) + " |")
            print(
                "| paper (Ashary et al., hammer) | "
                + " | ".join(PAPER_TABLE_2[s] for s in SPEEDS)
                + " | "
                + " | ".join(f"{ratio:.1f}" for ratio in PAPER_RATIOS)
                + " | - | - | - |"
            )
            for task in PAPERS_JOINTS:
                means = [np.mean(grouped[(task, "speed", s)]) for s in SPEEDS]
                check(
                    f"{task}, {local_cost}, {scoring} joints: fast < normal < slow",
                    means[0] < means[1] < means[2],
                    " < ".join(f"{value:.4f}" for value in means),
                )
    grouped = subject_costs("all", "norm", deviation=True)
    variations = list(dict.fromkeys(variation for _, _, variation in grouped))
    print(
        "\nthe deviation trials (test subjects 11-15; the robot at normal speed and range), local cost norm (rad), "
        "all joints"
    )
    print("| task | " + " | ".join(variations) + " |")
    print("|---" * (len(variations) + 1) + "|")
    for task in PAPERS_JOINTS:
        print(f"| {task} | " + " | ".join(mean_std(grouped[(task, "deviation", v)]) for v in variations) + " |")


def print_rnn_table(seeds: int, quick: bool, options) -> None:
    if not seeds:
        print("\n3. MIRA's Table 2: left out (--seeds 0); python -m benchmarks.physio_rnn gives it alone")
        return
    from benchmarks import physio_rnn

    print(f"\n3. MIRA's Table 2 (benchmarks.physio_rnn, {seeds} seeds)")
    physio_rnn.print_table(physio_rnn.table_2(seeds=seeds, quick=quick, options=options))


@functools.cache
def _own_folder() -> Path:
    """The benchmark's folder for the pipelines it runs, removed when it exits."""
    folder = Path(tempfile.mkdtemp(prefix="flowcore-benchmark-"))
    atexit.register(shutil.rmtree, folder, True)
    return folder


def run_pipeline(name: str, edits: dict[str, str]) -> tuple[float, Path]:
    """The shipped pipeline ``name`` with ``edits`` (text -> replacement), without Rerun views, recording into a
    folder of the benchmark's own (the shipped ``out/`` recording is left alone), timed; its wall time and
    recording."""
    text = (ROOT / "pipelines" / name).read_text()
    for old, new in edits.items():
        if old not in text:  # a pipeline that changed: an edit that did nothing would measure the shipped loop
            raise RuntimeError(f"pipelines/{name} has no {old!r} to replace; the benchmark's edits need updating")
        text = text.replace(old, new)
    lines = text.splitlines()
    start = lines.index("rerun:")
    end = next(i for i in range(start + 1, len(lines)) if not lines[i].startswith(" "))
    folder = Path(tempfile.mkdtemp(prefix=name.removesuffix(".yaml") + "-", dir=_own_folder()))
    recording = folder / f"{Path(name).stem}.mcap"
    kept = [f"record: {{path: '{recording}'}}" if line.startswith("record:") else line for line in lines]
    path = folder / name
    path.write_text("\n".join(kept[:start] + kept[end:]))
    seconds, _ = timed_run(pipeline.load(path))
    return seconds, recording


SUBJECT_SEEDS = (3, 0, 1, 2, 4)  # the simulated subject's seeds of section 4: the pipeline's own (3) first
UNADAPTED = {
    "amplitude_scales: [0.9, 1.0, 1.1]": "amplitude_scales: [0.999, 1.0, 1.001]",
    "frequency_scales: [0.9, 1.0, 1.1]": "frequency_scales: [0.999, 1.0, 1.001]",
}
"""Section 4's baseline: the same loop, its adaptation's steps a hundredth of the shipped ones (0.1% a cycle where
the pipeline takes 10%; the engine refuses scales that are all 1), so that the exercise stays as it started, within
3% over the session."""


def closed_loop_costs(edits: dict[str, str]) -> tuple[float, list[float], list[dict]]:
    """pipelines/physio_adaptation.yaml with ``edits``: its wall time, SODTW cost per cycle and decisions."""
    seconds, recording = run_pipeline("physio_adaptation.yaml", edits)
    costs, decisions = [], []
    for message in read(recording, ["*/sodtw/cost", "*/adaptation/decision"]):
        data = orjson.loads(message.payload)
        (costs if message.key.endswith("cost") else decisions).append(data)
    return seconds, [cost["value"] for cost in costs], decisions


def print_closed_loop() -> None:
    path = ROOT / "pipelines" / "physio_adaptation.yaml"
    if not path.exists():
        print("\n4. The closed loop: pipelines/physio_adaptation.yaml is not there yet")
        return
    seconds, values, decisions = closed_loop_costs({})
    print(f"\n4. The closed loop (pipelines/physio_adaptation.yaml, {seconds:.1f} s): cost and decision per cycle")
    print("| cycle | SODTW cost (rad) | decision |")
    print("|---|---|---|")
    for cycle, (cost, decision) in enumerate(zip(values, decisions), start=1):
        print(f"| {cycle} | {cost:.4f} | {decision['text']} |")
    if len(values) >= 6:
        start, settled = values[:3], values[3:]
        print(f"first three cycles {mean_std(start)}, the {len(settled)} after them {mean_std(settled)} rad")
        check(
            "the cost falls (the cycles after the first three below them, on the mean)",
            np.mean(settled) < np.mean(start),
            f"{np.mean(start):.4f} -> {np.mean(settled):.4f}",
        )
    print(
        "\nThe same loop, adapted or not (not: steps of 0.1% a cycle in place of 10%, the exercise as it started), per "
        "simulated subject seed: the mean SODTW cost (rad) of the first three cycles and of those after"
    )
    print("| subject seed | adapted: first 3 | adapted: after | not adapted: first 3 | not adapted: after |")
    print("|---|---|---|---|---|")
    after = {"adapted": [], "not adapted": []}
    for seed in SUBJECT_SEEDS:
        row = []
        for name, edits in (("adapted", {}), ("not adapted", UNADAPTED)):
            if seed == 3 and not edits:  # the pipeline as shipped, run above
                costs = values
            else:
                _, costs, _ = closed_loop_costs({**edits, "params: {seed: 3,": f"params: {{seed: {seed},"})
            row += [np.mean(costs[:3]), np.mean(costs[3:])]
            after[name].append(np.mean(costs[3:]))
        print(f"| {seed} | " + " | ".join(f"{value:.4f}" for value in row) + " |")
    lower = sum(a < b for a, b in zip(after["adapted"], after["not adapted"]))
    check(
        "adapting lowers the cost after the first three cycles against not adapting, on every subject seed",
        lower == len(SUBJECT_SEEDS),
        f"lower on {lower} of {len(SUBJECT_SEEDS)}; means {np.mean(after['adapted']):.4f} against "
        f"{np.mean(after['not adapted']):.4f} rad",
    )


def print_replay_speed(quick: bool) -> None:
    edits = {"rate: max": "rate: max\n      end_s: 60"} if quick else {}
    seconds, recording = run_pipeline("physio_replay.yaml", edits)
    played = [message.time_ns for message in read(recording, ["*/reference"])]
    span = (played[-1] - played[0]) / 1e9
    print(
        f"\n5. The replay pipeline: {span:.0f} s of recording (its reference's first to last sample) in "
        f"{seconds:.1f} s: {span / seconds:.1f}x real time"
    )
    check("replay pipeline >= 20x real time", span / seconds >= 20, f"{span / seconds:.1f}x")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--seeds", type=int, default=5, help="of MIRA's Table 2 (0 leaves it out: it trains 2 x seeds networks)"
    )
    add_arguments(parser)  # how Table 2's seeds run
    args = parser.parse_args(argv)
    print_update_rows(sodtw_update_rows(repeats=1 if args.quick else args.repeats))
    print_cost_tables()
    print_rnn_table(1 if args.quick else args.seeds, args.quick, args)
    print_closed_loop()
    print_replay_speed(args.quick)


if __name__ == "__main__":
    main()
