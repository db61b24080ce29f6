"""Teaching by demonstration on recordings/teaching.mcap: the paper's three conditions on both alignment time
bases, the learners at equal capacity beside the plain average of the aligned demonstrations, the paper's lengths,
fusion against the Kinect, incremental node insertion against a full solve, online DTW, and the pipeline against
real time, in one run.

    python -m benchmarks.tbd [--repeats 3] [--seeds 5]

Li, Zhong, Yang, Yang, "An Incremental Learning Framework to Enhance Teaching by Demonstration Based on Multimodal
Sensor Fusion" (Front. Neurorobot. 2020), Figs. 10-12 and Sec. 4.

- **Conditions** (pipelines/teach_by_demo.yaml, run whole, recorded, scored from the recording): 1, Kinect only
  + broad net (the pipeline without its fusion: dtw_align takes the Kinect's angles); 2, fused + broad net (the
  shipped pipeline; its first seed's run, Rerun included, is the speed run); 3, fused + ELM (``type: elm``, 11
  hidden neurons); each with the learner seeded 0 .. ``seeds`` - 1 (the fusion and alignment draw nothing), and
  each on both of dtw_align's time bases (``time_base: reference``, the shipped one, and ``path``). The learned
  trajectory's RMSE and MAE (degrees) per joint, mean over the seeds, and over the joints with their spread over
  the seeds (± std [min, max] of each seed's mean over the joints), against the ground truth: the true angles of
  the reference demonstration (the one dtw_align aligns the others onto) at its samples' times, i.e. the truth of
  what the aligned demonstrations are the time base of; on the ``path`` time base, the learned steps that stand for one
  reference sample (the reference's event's ``reference_index``) are averaged first, so both are scored on the
  same samples. The paper scores against the executed robot's joints instead (Fig. 12, as areas, without
  numbers). The start-to-end distance of the executed end-effector path (m): first to last ``robot/ee_pose``.
  The paper's: 0.8825, 0.0135, 0.0778 (its units are not stated).
- **Capacity** (condition 2's aligned demonstrations, each time base, scored as above): the ELM over a sweep of
  hidden sizes (the paper's 11 and the broad net's 240 among them) and the broad net grown to a sweep of node
  counts (mapped 6 x 10 and enhancement 8 x 10, then groups of 10; the pipeline's 240 among them), seeds 0 ..
  ``seeds`` - 1, beside two baselines that need no learner and no seed: the plain mean of the aligned
  demonstrations (what a learner of the phase tends to with enough capacity) and the reference demonstration
  alone. Each is scored against two truths: the reference demonstration's, as above, and the task's, every
  demonstration's true angles put on the time base by its own warping path and averaged (each demonstration of
  the recording has waypoints of its own, so the reference's truth is one demonstration's, not the task's). A
  table at equal node count (240) and at each method's best size, chosen on the same score (the best of a sweep
  is an upper bound, for each method alike) and chosen without the truth: fit on the even-numbered demonstrations,
  the size of least RMSE against the odd-numbered ones.
- **Lengths**: the demonstrations' lengths and the aligned length on each time base (conditions 1 and 2: the
  Kinect's and the fused demonstrations), beside the paper's 105 raw and 367 / 355 aligned.
- **Fusion**: benchmarks/fusion.py's table (RMSE against the truth per joint; cost per step).
- **Insertion**: the broad net on condition 2's aligned demonstrations, from 140 nodes (the pipeline's 6 x 10
  mapped, 8 x 10 enhancement) to 860 by groups of 10; at each size shown, one insertion's wall time against a full
  solve of the grown matrix (:func:`operators.teaching.broad_net.ridge_pinv` and the weights, what a fit and the
  guard use), against the pseudo-inverse by the normal equations ``(A^T A + ridge I)^-1 A^T`` (the BLS reference
  code's), and against the normal equations for the weights alone (no pseudo-inverse to grow from), the relative
  errors of the insertion and of the normal equations against the full
  solve (fitted outputs), and the branches taken. Target: >= 3x faster at 860.
- **Online DTW**: benchmarks/dtw.py's table.
- **Speed**: condition 2's run, the recording's span over the run's wall time. Target: >= 10x real time.

Everything runs with one BLAS thread (below).
"""

from __future__ import annotations

import os

# One BLAS thread, set before numpy loads: on the project's shared 2-core machines a multi-threaded OpenBLAS spends
# more time contending than computing on an insertion's thin products (docs/performance.md). The full solves and
# the insertions are timed under the same setting.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np
import orjson
import yaml

from benchmarks.dtw import online_dtw_rows, print_online_dtw
from benchmarks.fusion import fusion_cost, fusion_rows, print_fusion
from benchmarks.seeds import add_arguments, run_seeds
from benchmarks.timed import timed_run
from flowcore import pipeline
from flowcore.recording import read, time_range
from operators.teaching.broad_net import ELM, BroadNet, phase_features, ridge_pinv
from operators.teaching.broad_net_op import BroadNetParams, ELMParams
from operators.teaching.dtw_align import align_demonstrations
from operators.teaching.streams import read_fusion_streams

ROOT = Path(__file__).resolve().parent.parent
PIPELINE = ROOT / "pipelines" / "teach_by_demo.yaml"
RECORDING = ROOT / "recordings" / "teaching.mcap"
PAPER_DISTANCE = {1: 0.8825, 2: 0.0135, 3: 0.0778}
CONDITIONS = {1: "Kinect + broad net", 2: "fused + broad net", 3: "fused + ELM"}
TIME_BASES = ("reference", "path")
PAPER_LENGTHS = {"raw": 105, 1: 367, 2: 355}  # Sec. 4: raw, and aligned Kinect (condition 1) and fused (2, 3)
SIZES = (150, 300, 450, 600, 750, 860)
ELM_HIDDEN = (11, 20, 40, 80, 120, 160, 240, 320, 480)
BROAD_NODES = (140, 180, 240, 320, 480)
EQUAL_NODES = 240


def condition_pipeline(
    condition: int, out: Path, seed: int, viewer: bool, time_base: str = "reference"
) -> pipeline.Pipeline:
    """pipelines/teach_by_demo.yaml as the condition needs it, aligned on ``time_base``, its learner seeded with
    ``seed``, recorded to ``out``, with its Rerun views saved beside it when ``viewer`` (else none)."""
    spec = yaml.safe_load(PIPELINE.read_text())
    spec.update(namespace=f"tbd{condition}x{time.monotonic_ns() % 10**6}", record={"path": str(out)})
    operators = {operator["name"]: operator for operator in spec["operators"]}
    if condition == 1:
        spec["operators"].remove(operators["fusion"])
        operators["alignment"]["inputs"]["joints"] = "kinect/joint_angles"
    if condition == 3:
        operators["learner"].update(type="elm", params={})
    operators["alignment"].setdefault("params", {})["time_base"] = time_base
    operators["learner"]["params"]["seed"] = seed
    if viewer:
        spec["rerun"]["path"] = str(out.with_suffix(".rrd"))
    else:
        del spec["rerun"]
    path = out.with_suffix(".yaml")
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return pipeline.load(path)


def recorded(path: Path) -> dict[str, list[tuple[int, dict]]]:
    channels: dict[str, list] = {}
    for message in read(path):
        channels.setdefault(message.key.split("/", 1)[1], []).append((message.time_ns, orjson.loads(message.payload)))
    return channels


def positions(channel) -> np.ndarray:
    return np.array([data["position"] for _, data in channel])


def reference_truth(channels: dict, measured_key: str) -> tuple[np.ndarray, np.ndarray]:
    """The true angles at the reference demonstration's samples (m x joints), and the reference sample that each
    step of the aligned time base stands for (see the module)."""
    events = [data["data"] for _, data in channels["aligned/demonstrations"]]
    reference = next(event for event in events if event["index"] == event["reference"])
    times = [t for t, _ in channels[measured_key] if reference["start_ns"] <= t <= reference["end_ns"]]
    truth = dict((t, data["position"]) for t, data in channels["truth/joint_angles"])
    return np.array([truth[t] for t in times]), np.array(reference["reference_index"])


def errors(trajectory: np.ndarray, true: np.ndarray, reference_index: np.ndarray) -> dict:
    """Per joint, the RMSE and MAE (degrees) of a trajectory on the aligned time base against the truth at the
    reference's samples, its steps of one reference sample averaged first."""
    if len(trajectory) != len(reference_index) or reference_index[-1] != len(true) - 1:
        raise RuntimeError(
            f"a trajectory of {len(trajectory)} steps over {reference_index[-1] + 1} reference "
            f"samples does not fit the reference's {len(true)} measured samples"
        )
    sums = np.zeros_like(true)
    np.add.at(sums, reference_index, trajectory)
    error = np.degrees(sums / np.bincount(reference_index)[:, None] - true)
    return {"rmse": np.sqrt(np.mean(error**2, axis=0)), "mae": np.mean(np.abs(error), axis=0)}


def task_truth(channels: dict, measured_key: str, time_base: str) -> tuple[np.ndarray, np.ndarray]:
    """The truth of the task on the reference's samples: every demonstration's true angles put on the time base by
    its own warping path (the alignment of the measured demonstrations, redone here as the run's dtw_align did
    it, and checked against what it sent), averaged over the demonstrations, then per reference sample; and the
    reference index of each step (see :func:`reference_truth`)."""
    events = [data["data"] for _, data in channels["aligned/demonstrations"]]
    truth = dict((t, data["position"]) for t, data in channels["truth/joint_angles"])
    measured, true = [], []
    for event in events:
        inside = [
            (t, data["position"]) for t, data in channels[measured_key] if event["start_ns"] <= t <= event["end_ns"]
        ]
        measured.append(np.array([position for _, position in inside]))
        true.append(np.array([truth[t] for t, _ in inside]))
    alignment = align_demonstrations(measured, time_base=time_base)
    if not np.allclose(np.array(alignment.aligned), aligned_demonstrations(channels), rtol=0, atol=1e-12):
        raise RuntimeError("the alignment redone here is not the one the run's dtw_align sent")
    steps = np.mean(alignment.apply(true), axis=0)
    index = alignment.reference_index
    sums = np.zeros((index[-1] + 1, steps.shape[1]))
    np.add.at(sums, index, steps)
    return sums / np.bincount(index)[:, None], index


def score(channels: dict, measured_key: str) -> dict:
    """The learned trajectory against the reference demonstration's truth, and the end-effector's start-to-end
    distance (see the module)."""
    scores = errors(positions(channels["learned/joint_angles"]), *reference_truth(channels, measured_key))
    path = np.array([[data["position"][axis] for axis in "xyz"] for _, data in channels["robot/ee_pose"]])
    return {
        **scores,
        "distance": float(np.linalg.norm(path[-1] - path[0])),
        "summary": channels["learned/summary"][0][1]["data"],
    }


def measured_key(condition: int) -> str:
    return "kinect/joint_angles" if condition == 1 else "fused/joint_angles"


def seed_conditions(seed: int, folder: Path, time_base: str) -> tuple[dict[int, dict], dict[int, dict], dict]:
    """One seed of every condition on ``time_base``: each condition's scores; seed 0's recordings, and the speed of
    the shipped pipeline's run (condition 2, the reference time base, Rerun included)."""
    scores, kept, speed = {}, {}, {}
    for condition in CONDITIONS:
        out = folder / f"{time_base}condition{condition}seed{seed}.mcap"
        shipped = condition == 2 and seed == 0 and time_base == "reference"
        seconds, _ = timed_run(condition_pipeline(condition, out, seed, viewer=shipped, time_base=time_base))
        channels = recorded(out)
        scores[condition] = score(channels, measured_key(condition))
        if seed == 0:
            kept[condition] = channels
        if shipped:
            first, last = time_range(RECORDING)
            speed = {"wall_s": seconds, "recording_s": (last - first) / 1e9}
    return scores, kept, speed


def run_conditions(folder: Path, seeds: int, time_base: str, options) -> tuple[dict[int, list[dict]], dict, dict]:
    """Every condition's scores on ``time_base``, one per seed (the seeds as ``options`` ask: benchmarks.seeds);
    the first seed's recording of each condition, and the speed of the shipped pipeline's run."""
    per_seed = run_seeds(
        seed_conditions, range(seeds), folder, time_base, options=options, numbers=lambda result: result[0]
    )
    scores = {condition: [seed[0][condition] for seed in per_seed] for condition in CONDITIONS}
    return scores, per_seed[0][1], per_seed[0][2]


def aligned_demonstrations(channels: dict) -> np.ndarray:
    """The aligned demonstrations of a run: (demonstrations, L, joints)."""
    events = [data["data"] for _, data in channels["aligned/demonstrations"]]
    return positions(channels["aligned/joint_angles"]).reshape(len(events), events[0]["samples"], -1)


def broad_net_of(params: BroadNetParams, seed: int) -> BroadNet:
    """An unfitted BroadNet of ``params``' layer sizes, ridge and shrink, seeded with ``seed`` (its other settings
    at the method's defaults)."""
    return BroadNet(
        params.feature_groups,
        params.feature_nodes,
        params.enhancement_groups,
        params.enhancement_nodes,
        ridge=params.ridge,
        shrink=params.shrink,
        seed=seed,
    )


def capacity_rows(channels: dict, seeds: int, time_base: str) -> list[dict]:
    """The learners of the phase over their sizes and seeds, and the two baselines without a learner, on one
    run's aligned demonstrations (condition 2; see the module), against the reference demonstration's truth
    (``scores``) and the task's (``task``); and (``held_out``) each fit on the even-numbered demonstrations
    against the odd-numbered ones (RMSE, deg), a choice of size that sees no truth."""
    demos = aligned_demonstrations(channels)
    truths = {
        "scores": reference_truth(channels, measured_key(2)),
        "task": task_truth(channels, measured_key(2), time_base),
    }
    phase = phase_features(np.linspace(0.0, 1.0, demos.shape[1]))
    reference = next(data["data"]["reference"] for _, data in channels["aligned/demonstrations"])
    elm, broad = ELMParams(), BroadNetParams()

    def fit(model, fitted: np.ndarray) -> np.ndarray:
        """The trajectory ``model`` learns from the demonstrations ``fitted`` (count, L, joints)."""
        model.fit(np.vstack([phase] * len(fitted)), fitted.reshape(-1, fitted.shape[2]))
        return model.predict(phase)

    def broad_net(nodes: int, seed: int):
        def learn(fitted: np.ndarray) -> np.ndarray:
            net = broad_net_of(broad, seed)
            net.fit(np.vstack([phase] * len(fitted)), fitted.reshape(-1, fitted.shape[2]))
            net.grow(0.0, nodes)
            return net.predict(phase)

        return learn

    learners = [
        ("mean of the aligned demonstrations (no learner)", 0, [lambda fitted: fitted.mean(axis=0)]),
        ("the reference demonstration alone (no learner)", 0, [lambda fitted: demos[reference]]),
    ]
    learners += [
        (
            "ELM",
            hidden,
            [
                lambda fitted, hidden=hidden, seed=seed: fit(
                    ELM(hidden, scale=elm.scale, ridge=elm.ridge, seed=seed), fitted
                )
                for seed in range(seeds)
            ],
        )
        for hidden in ELM_HIDDEN
    ]
    learners += [("broad net", nodes, [broad_net(nodes, seed) for seed in range(seeds)]) for nodes in BROAD_NODES]
    rows = []
    for method, nodes, learns in learners:
        trajectories = [learn(demos) for learn in learns]
        row = {"method": method, "nodes": nodes, "seeds": len(trajectories)}
        for name, truth in truths.items():
            rmse = [errors(trajectory, *truth)["rmse"].mean() for trajectory in trajectories]
            row[name] = {"rmse": float(np.mean(rmse)), "low": min(rmse), "high": max(rmse)}
        held = [np.degrees(np.sqrt(np.mean((learn(demos[0::2]) - demos[1::2]) ** 2))) for learn in learns]
        row["held_out"] = {"rmse": float(np.mean(held)), "low": min(held), "high": max(held)}
        rows.append(row)
    return rows


def length_rows(kept: dict[str, dict[int, dict]]) -> list[dict]:
    """Conditions 1 and 2's demonstration lengths and aligned length on each time base."""
    rows = []
    for condition in (1, 2):
        events = [data["data"] for _, data in kept["reference"][condition]["aligned/demonstrations"]]
        raw = [event["source_samples"] for event in events]
        aligned = {
            time_base: kept[time_base][condition]["aligned/demonstrations"][0][1]["data"]["samples"]
            for time_base in TIME_BASES
        }
        rows.append({"condition": condition, "raw": raw, **aligned})
    return rows


def insertion_rows(channels: dict, sizes=SIZES) -> list[dict]:
    """One insertion against a full solve at each size of ``sizes`` (see the module)."""
    events = [data["data"] for _, data in channels["aligned/demonstrations"]]
    length = events[0]["samples"]
    targets = positions(channels["aligned/joint_angles"])
    inputs = np.vstack([phase_features(np.linspace(0, 1, length))] * (len(targets) // length))
    p = BroadNetParams()
    net = broad_net_of(p, p.seed).fit(inputs, targets)
    rows, branches = [], Counter()
    while net.nodes < sizes[-1]:
        start = time.perf_counter()
        branch = net.add_enhancement_nodes()
        insert_s = time.perf_counter() - start
        branches[branch] += 1
        if net.nodes not in sizes:
            continue
        start = time.perf_counter()
        weights = ridge_pinv(net.matrix, net.ridge) @ net.targets
        full_s = time.perf_counter() - start
        a = net.matrix
        start = time.perf_counter()
        np.linalg.solve(a.T @ a + net.ridge * np.eye(a.shape[1]), a.T)
        normal_pinv_s = time.perf_counter() - start
        start = time.perf_counter()
        normal = np.linalg.solve(a.T @ a + net.ridge * np.eye(a.shape[1]), a.T @ net.targets)
        normal_s = time.perf_counter() - start
        fitted = net.matrix @ weights
        error = lambda w: float(np.linalg.norm(a @ w - fitted) / np.linalg.norm(fitted))  # noqa: E731
        rows.append(
            {
                "nodes": net.nodes,
                "insert_ms": insert_s * 1e3,
                "full_ms": full_s * 1e3,
                "normal_pinv_ms": normal_pinv_s * 1e3,
                "normal_ms": normal_s * 1e3,
                "branch": branch,
                "error": error(net.weights),
                "normal_error": error(normal),
                "training_rmse_deg": float(np.degrees(net.training_error)),
                "so_far": dict(branches),
            }
        )
    return rows


def spread(values) -> str:
    """The spread of one score over the seeds: `` ± std [min, max]`` (the population standard deviation)."""
    return f" ± {np.std(values):.2f} [{min(values):.2f}, {max(values):.2f}]"


def print_conditions(scores: dict[int, list[dict]], names) -> None:
    """Per joint, the mean over the seeds; over the joints, the mean with its spread over the seeds (each seed's
    mean over the joints: ± std [min, max]); the distance's mean with its range over the seeds."""
    seeds = len(scores[1])
    print(f"| condition | joint | RMSE (deg) | MAE (deg) |   (mean over {seeds} seeds)")
    print("|---|---|---|---|")
    for condition, results in scores.items():
        rmse, mae = (np.mean([result[key] for result in results], axis=0) for key in ("rmse", "mae"))
        for j, name in enumerate(names):
            print(f"| {condition}: {CONDITIONS[condition]} | {name} | {rmse[j]:.2f} | {mae[j]:.2f} |")
        each = {key: [float(np.mean(result[key])) for result in results] for key in ("rmse", "mae")}
        print(
            f"| {condition}: {CONDITIONS[condition]} | mean ± std [min, max] over the seeds | "
            f"{rmse.mean():.2f}{spread(each['rmse'])} | {mae.mean():.2f}{spread(each['mae'])} |"
        )
    print()
    print(
        "| condition | ee start-to-end distance (m), mean [min, max] | paper | nodes | training RMSE (deg) | "
        "guard fallbacks (all seeds) |"
    )
    print("|---|---|---|---|---|---|")
    for condition, results in scores.items():
        distances = [result["distance"] for result in results]
        summaries = [result["summary"] for result in results]
        nodes = sorted({summary["nodes"] for summary in summaries})
        training = np.degrees(np.mean([summary["training_rmse"] for summary in summaries]))
        fallbacks = sum(summary.get("fallbacks", 0) for summary in summaries)
        print(
            f"| {condition}: {CONDITIONS[condition]} | {np.mean(distances):.4f} [{min(distances):.4f}, "
            f"{max(distances):.4f}] | {PAPER_DISTANCE[condition]} | {'/'.join(map(str, nodes))} | "
            f"{training:.2f} | {fallbacks if condition != 3 else '-'} |"
        )


def print_capacity(rows: list[dict], time_base: str) -> None:
    seeds = max(row["seeds"] for row in rows)
    print(
        f"| {time_base} time base: method | nodes | RMSE (deg) against the reference demonstration's truth, mean "
        f"over {seeds} seeds [min, max] | against the task's truth | fit on half the demonstrations, against the "
        "other half |"
    )
    print("|---|---|---|---|---|")
    for row in rows:
        cells = [
            f"{row[name]['rmse']:.2f} [{row[name]['low']:.2f}, {row[name]['high']:.2f}]"
            for name in ("scores", "task", "held_out")
        ]
        print(f"| {row['method']} | {row['nodes'] or '-'} | {' | '.join(cells)} |")


def print_capacity_summary(capacity: dict[str, list[dict]]) -> None:
    """At equal node count and at each method's best size (on the score itself, and on the held-out half of the
    demonstrations), per time base and truth."""
    print(
        f"| time base, truth | mean of the aligned (no learner) | reference demonstration alone | broad net, "
        f"{EQUAL_NODES} nodes | ELM, {EQUAL_NODES} units | ELM, 11 units (the paper's) | broad net at its best | "
        "ELM at its best | broad net, size chosen on held-out demonstrations | ELM, likewise |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for time_base, rows in capacity.items():
        sized = {(r["method"], r["nodes"]): r for r in rows}
        methods = ("broad net", "ELM")
        chosen = {m: min((r for r in rows if r["method"] == m), key=lambda r: r["held_out"]["rmse"]) for m in methods}
        for name, truth in (("scores", "reference demonstration's"), ("task", "task's")):
            best = {m: min((r for r in rows if r["method"] == m), key=lambda r: r[name]["rmse"]) for m in methods}
            cells = [rows[0], rows[1], sized["broad net", EQUAL_NODES], sized["ELM", EQUAL_NODES], sized["ELM", 11]]
            text = " | ".join(f"{row[name]['rmse']:.2f}" for row in cells)
            text += "".join(f" | {best[m][name]['rmse']:.2f} ({best[m]['nodes']})" for m in methods)
            text += "".join(f" | {chosen[m][name]['rmse']:.2f} ({chosen[m]['nodes']})" for m in methods)
            print(f"| {time_base}, {truth} | {text} |")


def print_lengths(rows: list[dict]) -> None:
    print(
        "| demonstrations | raw length, min / median / max (samples) | paper, raw | aligned, reference time base | "
        "aligned, path time base | paper, aligned |"
    )
    print("|---|---|---|---|---|---|")
    for row in rows:
        raw = row["raw"]
        print(
            f"| {CONDITIONS[row['condition']].split(' + ')[0]} ({len(raw)}) | {min(raw)} / {int(np.median(raw))} / "
            f"{max(raw)} | {PAPER_LENGTHS['raw']} | {row['reference']} | {row['path']} | "
            f"{PAPER_LENGTHS[row['condition']]} |"
        )


def print_insertion(rows: list[dict]) -> None:
    print(
        "| nodes | insertion (ms) | full solve: SVD A^+ (ms) | ratio | normal equations A^+ (BLS) (ms) | ratio | "
        "normal equations, W only (ms) | ratio | branch | insertion's rel. error | W-only rel. error | "
        "training RMSE (deg) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for row in rows:
        ratios = [
            f"{row[key]:.1f} | {row[key] / row['insert_ms']:.1f}x" for key in ("full_ms", "normal_pinv_ms", "normal_ms")
        ]
        print(
            f"| {row['nodes']} | {row['insert_ms']:.1f} | {' | '.join(ratios)} | {row['branch']} | "
            f"{row['error']:.1e} | {row['normal_error']:.1e} | {row['training_rmse_deg']:.3f} |"
        )
    print(f"branches over the growth to {rows[-1]['nodes']}: {rows[-1]['so_far']}")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="timing repeats of the fusion and DTW tables")
    parser.add_argument("--seeds", type=int, default=5, help="learner seeds (0 .. N-1) of each condition")
    add_arguments(parser)
    args = parser.parse_args(argv)
    speed = {}
    streams = read_fusion_streams(RECORDING)
    scores, kept, capacity = {}, {}, {}
    with tempfile.TemporaryDirectory() as folder:
        for time_base in TIME_BASES:
            scores[time_base], kept[time_base], run_speed = run_conditions(Path(folder), args.seeds, time_base, args)
            speed = run_speed or speed
            capacity[time_base] = capacity_rows(kept[time_base][2], args.seeds, time_base)
    for time_base in TIME_BASES:
        print(f"## The paper's three conditions (learned trajectory against the truth), {time_base} time base\n")
        print_conditions(scores[time_base], streams["names"])
        print()
    print("## Capacity: the learners over their sizes, beside no learner (condition 2's demonstrations)\n")
    for time_base in TIME_BASES:
        print_capacity(capacity[time_base], time_base)
        print()
    print(
        "At equal node count and at each method's best size (RMSE, deg, mean over the seeds; the best chosen on "
        "this score, or on the held-out demonstrations):\n"
    )
    print_capacity_summary(capacity)
    print("\n## Lengths: the demonstrations and their alignment\n")
    print_lengths(length_rows(kept))
    print("\n## Fusion against the Kinect\n")
    print_fusion(streams["names"], fusion_rows(streams), fusion_cost(streams, args.repeats))
    print("\n## Incremental insertion against a full solve (condition 2's demonstrations)\n")
    print_insertion(insertion_rows(kept["reference"][2]))
    print("\n## Online DTW\n")
    print_online_dtw(online_dtw_rows(repeats=args.repeats))
    print("\n## The pipeline against real time\n")
    alone = "" if args.sequential or args.seeds == 1 else "; beside another seed's runs, through Ray"
    print(
        f"| pipeline | recording (s) | wall (s) | x real time |\n|---|---|---|---|\n"
        f"| teach_by_demo (condition 2, Rerun saved{alone}) | {speed['recording_s']:.1f} | {speed['wall_s']:.2f} | "
        f"{speed['recording_s'] / speed['wall_s']:.1f}x |"
    )


if __name__ == "__main__":
    main()
