"""Teaching by demonstration on recordings/teaching.mcap: the paper's three conditions, fusion against the Kinect,
incremental node insertion against a full solve, online DTW, and the pipeline against real time, in one run.

    python -m benchmarks.tbd [--repeats 3] [--seeds 5]

Li, Zhong, Yang, Yang, "An Incremental Learning Framework to Enhance Teaching by Demonstration Based on Multimodal
Sensor Fusion" (Front. Neurorobot. 2020), Figs. 10-12 and Sec. 4.

- **Conditions** (pipelines/teach_by_demo.yaml, run whole, recorded, scored from the recording): 1, Kinect only
  + broad net (the pipeline without its fusion: dtw_align takes the Kinect's angles); 2, fused + broad net (the
  shipped pipeline; its first seed's run, Rerun included, is the speed run); 3, fused + ELM (``type: elm``, 11
  hidden neurons); each with the learner seeded 0 .. ``seeds`` - 1 (the fusion and alignment draw nothing). The
  learned trajectory's RMSE and MAE (degrees) per joint against the ground truth: the true angles of the reference
  demonstration (the one dtw_align warps the others onto) at its samples' times, i.e. the truth of what the
  aligned demonstrations are the time base of. The paper scores against the executed robot's joints instead
  (Fig. 12, as areas, without numbers). The start-to-end distance of the executed end-effector path (m): first
  to last ``robot/ee_pose``. The paper's: 0.8825, 0.0135, 0.0778 (its units are not stated).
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
from benchmarks.timed import timed_run
from flowcore import pipeline
from flowcore.recording import read, time_range
from operators.teaching.broad_net import BroadNet, phase_features, ridge_pinv
from operators.teaching.broad_net_op import BroadNetParams
from operators.teaching.streams import read_fusion_streams

ROOT = Path(__file__).resolve().parent.parent
PIPELINE = ROOT / "pipelines" / "teach_by_demo.yaml"
RECORDING = ROOT / "recordings" / "teaching.mcap"
PAPER_DISTANCE = {1: 0.8825, 2: 0.0135, 3: 0.0778}
CONDITIONS = {1: "Kinect + broad net", 2: "fused + broad net", 3: "fused + ELM"}
SIZES = (150, 300, 450, 600, 750, 860)


def condition_pipeline(condition: int, out: Path, seed: int, viewer: bool) -> pipeline.Pipeline:
    """pipelines/teach_by_demo.yaml as the condition needs it, its learner seeded with ``seed``, recorded to
    ``out``, with its Rerun views saved beside it when ``viewer`` (else none)."""
    spec = yaml.safe_load(PIPELINE.read_text())
    spec.update(namespace=f"tbd{condition}x{time.monotonic_ns() % 10**6}", record={"path": str(out)})
    operators = {operator["name"]: operator for operator in spec["operators"]}
    if condition == 1:
        spec["operators"].remove(operators["fusion"])
        operators["alignment"]["inputs"]["joints"] = "kinect/joint_angles"
    if condition == 3:
        operators["learner"].update(type="elm", params={})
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


def score(channels: dict, measured_key: str) -> dict:
    """The learned trajectory against the reference demonstration's truth, and the end-effector's start-to-end
    distance (see the module)."""
    events = [data["data"] for _, data in channels["aligned/demonstrations"]]
    reference = next(event for event in events if event["index"] == event["reference"])
    times = [t for t, _ in channels[measured_key] if reference["start_ns"] <= t <= reference["end_ns"]]
    truth = dict((t, data["position"]) for t, data in channels["truth/joint_angles"])
    true = np.array([truth[t] for t in times])
    learned = positions(channels["learned/joint_angles"])
    if true.shape != learned.shape:
        raise RuntimeError(f"the reference's {len(true)} measured samples are not the learned trajectory's "
                           f"{len(learned)}")
    error = np.degrees(learned - true)
    path = np.array([[data["position"][axis] for axis in "xyz"] for _, data in channels["robot/ee_pose"]])
    return {"rmse": np.sqrt(np.mean(error ** 2, axis=0)), "mae": np.mean(np.abs(error), axis=0),
            "distance": float(np.linalg.norm(path[-1] - path[0])),
            "summary": channels["learned/summary"][0][1]["data"]}


def run_conditions(folder: Path, seeds: int) -> tuple[dict[int, list[dict]], dict, dict]:
    """Every condition's scores, one per seed; the first seed's condition 2 recording, and the speed of that run
    (the shipped pipeline, Rerun included)."""
    scores: dict[int, list[dict]] = {condition: [] for condition in CONDITIONS}
    speed, kept = {}, {}
    for seed in range(seeds):
        for condition in CONDITIONS:
            out = folder / f"condition{condition}seed{seed}.mcap"
            shipped = condition == 2 and seed == 0
            seconds, _ = timed_run(condition_pipeline(condition, out, seed, viewer=shipped))
            channels = recorded(out)
            measured = "kinect/joint_angles" if condition == 1 else "fused/joint_angles"
            scores[condition].append(score(channels, measured))
            if shipped:
                first, last = time_range(RECORDING)
                speed, kept = {"wall_s": seconds, "recording_s": (last - first) / 1e9}, channels
    return scores, kept, speed


def insertion_rows(channels: dict, sizes=SIZES) -> list[dict]:
    """One insertion against a full solve at each size of ``sizes`` (see the module)."""
    events = [data["data"] for _, data in channels["aligned/demonstrations"]]
    length = events[0]["samples"]
    targets = positions(channels["aligned/joint_angles"])
    inputs = np.vstack([phase_features(np.linspace(0, 1, length))] * (len(targets) // length))
    p = BroadNetParams()
    net = BroadNet(p.feature_groups, p.feature_nodes, p.enhancement_groups, p.enhancement_nodes, ridge=p.ridge,
                   shrink=p.shrink, seed=p.seed).fit(inputs, targets)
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
        rows.append({"nodes": net.nodes, "insert_ms": insert_s * 1e3, "full_ms": full_s * 1e3,
                     "normal_pinv_ms": normal_pinv_s * 1e3, "normal_ms": normal_s * 1e3, "branch": branch,
                     "error": error(net.weights),
                     "normal_error": error(normal),
                     "training_rmse_deg": float(np.degrees(net.training_error)), "so_far": dict(branches)})
    return rows


def print_conditions(scores: dict[int, list[dict]], names) -> None:
    """Per joint, the mean over the seeds; the distance's mean with its range over the seeds."""
    seeds = len(scores[1])
    print(f"| condition | joint | RMSE (deg) | MAE (deg) |   (mean over {seeds} seeds)")
    print("|---|---|---|---|")
    for condition, results in scores.items():
        rmse, mae = (np.mean([result[key] for result in results], axis=0) for key in ("rmse", "mae"))
        for j, name in enumerate(names):
            print(f"| {condition}: {CONDITIONS[condition]} | {name} | {rmse[j]:.2f} | {mae[j]:.2f} |")
        print(f"| {condition}: {CONDITIONS[condition]} | mean | {rmse.mean():.2f} | {mae.mean():.2f} |")
    print()
    print("| condition | ee start-to-end distance (m), mean [min, max] | paper | nodes | training RMSE (deg) | "
          "guard fallbacks (all seeds) |")
    print("|---|---|---|---|---|---|")
    for condition, results in scores.items():
        distances = [result["distance"] for result in results]
        summaries = [result["summary"] for result in results]
        nodes = sorted({summary["nodes"] for summary in summaries})
        training = np.degrees(np.mean([summary["training_rmse"] for summary in summaries]))
        fallbacks = sum(summary.get("fallbacks", 0) for summary in summaries)
        print(f"| {condition}: {CONDITIONS[condition]} | {np.mean(distances):.4f} [{min(distances):.4f}, "
              f"{max(distances):.4f}] | {PAPER_DISTANCE[condition]} | {'/'.join(map(str, nodes))} | "
              f"{training:.2f} | {fallbacks if condition != 3 else '-'} |")


def print_insertion(rows: list[dict]) -> None:
    print("| nodes | insertion (ms) | full solve: SVD A^+ (ms) | ratio | normal equations A^+ (BLS) (ms) | ratio | "
          "normal equations, W only (ms) | ratio | branch | insertion's rel. error | W-only rel. error | "
          "training RMSE (deg) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for row in rows:
        ratios = [f"{row[key]:.1f} | {row[key] / row['insert_ms']:.1f}x" for key in ("full_ms", "normal_pinv_ms",
                                                                                      "normal_ms")]
        print(f"| {row['nodes']} | {row['insert_ms']:.1f} | {' | '.join(ratios)} | {row['branch']} | "
              f"{row['error']:.1e} | {row['normal_error']:.1e} | {row['training_rmse_deg']:.3f} |")
    print(f"branches over the growth to {rows[-1]['nodes']}: {rows[-1]['so_far']}")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="timing repeats of the fusion and DTW tables")
    parser.add_argument("--seeds", type=int, default=5, help="learner seeds (0 .. N-1) of each condition")
    args = parser.parse_args(argv)
    streams = read_fusion_streams(RECORDING)
    with tempfile.TemporaryDirectory() as folder:
        scores, fused_run, speed = run_conditions(Path(folder), args.seeds)
    print("## The paper's three conditions (learned trajectory against the truth)\n")
    print_conditions(scores, streams["names"])
    print("\n## Fusion against the Kinect\n")
    print_fusion(streams["names"], fusion_rows(streams), fusion_cost(streams, args.repeats))
    print("\n## Incremental insertion against a full solve (condition 2's demonstrations)\n")
    print_insertion(insertion_rows(fused_run))
    print("\n## Online DTW\n")
    print_online_dtw(online_dtw_rows(repeats=args.repeats))
    print("\n## The pipeline against real time\n")
    print(f"| pipeline | recording (s) | wall (s) | x real time |\n|---|---|---|---|\n"
          f"| teach_by_demo (condition 2, Rerun saved) | {speed['recording_s']:.1f} | {speed['wall_s']:.2f} | "
          f"{speed['recording_s'] / speed['wall_s']:.1f}x |")


if __name__ == "__main__":
    main()
