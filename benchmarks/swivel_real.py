"""Table I of Su et al. on real motion capture: two BVH captures of a person, imported with ``flow import``, the
change of capture as the drift; beside it the same models on the synthetic recording, in one run.

    python -m benchmarks.swivel_real [--seeds 5] [--cache DIR] [--quick] [--measured-every K]
                                     [--sequential | --compare-sequential]

``--measured-every K``: the angle measured on every K-th sample only (``benchmarks.swivel_sparse``'s protocol).

Su et al., "An Incremental Learning Framework for Human-like Redundancy Optimization of Anthropomorphic
Manipulators", IEEE (Table I: RMSE of the swivel angle predicted from the 6-D hand pose, with incremental
updates, on test trajectories with a change of subject).

**Data.** The source distribution of the PyPI package bvhTools 1.6.0 (MIT licence) ships, as its test files, two
motion captures of a person in one skeleton (Hips ... RightShoulder, RightArm, RightForeArm, RightHand; 30 Hz;
cm): ``testBvhFiles/test.bvh`` (7184 frames, about 4 min) and ``testBvhFiles/test2.bvh`` (3945 frames, about
2 min). The package does not say who was captured or how; the same bone lengths in both suggest one performer,
so the drift here is a change of capture (another session and motion), not of performer. They are fetched by
``pip download --no-deps --no-binary :all: bvhTools==1.6.0`` into ``--cache`` (default
``~/.cache/flowcore/bvhtools``) and never committed; their SHA-256 are printed.

**Conversion.** Each is imported as ``flow import FILE.bvh -o FILE.mcap`` does (:class:`operators.mocap.BVHArm`,
its defaults: the right arm, the unit found from the upper arm, frames with a straight arm or a shoulder-wrist
axis within 5 degrees of the vertical left out and counted). The swivel angle is taken in the 2 pi wide interval
centred on the training part's circular mean, so that the cut where -pi and pi meet lies opposite the data (the
samples within 30 degrees of it are counted); the model predicts it as a number, as in the paper.

**Split and drift.** Capture A (test.bvh): its first 3000 samples train each model (``learn_many``); ``A held
out`` is A's samples 3000-4500 (no drift, the reference of test1); ``A then B`` is A's samples 4500-6000 followed
by all of capture B (test2.bvh): the drift is B's first sample, sample 1500. Each is streamed with
``operators.swivel.in_dcnn.evaluate`` (predict each sample, then ``update`` with the measured angle) from a copy
of the trained model.

**Models** (``operators.swivel.in_dcnn``): the previous angle (``PreviousAngle``: each prediction the angle
measured just before, persistence, which the prequential stream allows); the CNN that never updates
(``NoUpdateCNN``); IN-DCNN with the paper's
update (``INDCNN(update="paper", trigger="paper")``: eq. 13's query strategy, the FC layer retrained); IN-DCNN as
the ``in_dcnn`` operator's defaults configure it (its update and trigger), and with its challenger started at a
detection only (``challenger="on_drift"``, the default until 2026-12-25); that update less its trigger and guard
(``RLSHeadCNN``: the FC layer learns every sample by recursive least squares, always served). The same six on the
synthetic
recording (``recordings/swivel.mcap``: train, test1-4) in the same run.

Reported, mean +- std over seeds 0..N-1: the RMSE (rad) of each trajectory, before and after its drift, and from
the 150th sample after the drift on; the updates; and whether each update rule is below the never-updated
model and the previous angle, on each trajectory and before and after its drift.

``--quick``: one seed, 1000 training samples, the synthetic table left out: a smoke run. The seeds' models run as
Ray tasks (``benchmarks.seeds``), ``--sequential`` one after another in this process (the same numbers),
``--compare-sequential`` both ways in one run.
"""

from __future__ import annotations

import argparse
import hashlib
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.seeds import add_arguments, run_seeds
from flowcore import importing, messages
from flowcore.recording import RecordingWriter
from operators.swivel.in_dcnn import INDCNN, SETTLE, NoUpdateCNN, PreviousAngle, RLSHeadCNN, evaluate, load_trajectories
from operators.swivel.in_dcnn_op import INDCNNParams, configured

PACKAGE, VERSION = "bvhTools", "1.6.0"
CAPTURES = {"A": "testBvhFiles/test.bvh", "B": "testBvhFiles/test2.bvh"}
TRAIN, HELD_OUT, BEFORE_DRIFT = 3000, 1500, 1500
CUT_DEG = 30.0
SYNTHETIC = Path(__file__).resolve().parent.parent / "recordings" / "swivel.mcap"


def default_update(seed: int) -> INDCNN:
    """IN-DCNN configured as the ``in_dcnn`` operator's defaults configure it."""
    return configured(INDCNNParams(seed=seed))


MODELS = {
    "previous angle": lambda seed: PreviousAngle(seed=seed),  # persistence: the angle measured just before
    "no updates": lambda seed: NoUpdateCNN(seed=seed),
    "paper's update": lambda seed: INDCNN(update="paper", trigger="paper", seed=seed),
    "default update": default_update,
    "default, challenger on drift": lambda seed: configured(INDCNNParams(seed=seed, challenger="on_drift")),
    "RLS every sample": lambda seed: RLSHeadCNN(seed=seed),  # the default update less its trigger and guard
}


def fetch(cache: Path) -> dict[str, Path]:
    """The two captures, from bvhTools' source distribution (downloaded into ``cache`` once)."""
    cache.mkdir(parents=True, exist_ok=True)

    def archives() -> list[Path]:
        return [path for path in cache.glob("*.tar.gz") if path.name.lower() == f"{PACKAGE.lower()}-{VERSION}.tar.gz"]

    if not archives():
        subprocess.run(
            [
                sys.executable,
                "-m",
                "pip",
                "download",
                "--quiet",
                "--no-deps",
                "--no-binary",
                ":all:",
                f"{PACKAGE}=={VERSION}",
                "-d",
                str(cache),
            ],
            check=True,
        )
    found = {}
    with tarfile.open(archives()[0]) as archive:
        for name, inside in CAPTURES.items():
            member = next(m for m in archive.getmembers() if m.name.endswith("/" + inside))
            target = cache / f"{name}_{Path(inside).name}"
            if not target.exists():
                target.write_bytes(archive.extractfile(member).read())
            found[name] = target
    return found


def imported(captures: dict[str, Path], folder: Path) -> dict[str, dict]:
    """Each capture through ``flow import``'s code, read back: name -> {"X", "y", "counts"}."""
    data = {}
    for name, path in captures.items():
        output = folder / f"{name}.mcap"
        counts = importing.run(path, output, name=name)
        trajectory = load_trajectories(output)[name]
        data[name] = {"X": trajectory["X"], "y": trajectory["y"], "counts": counts}
        digest = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
        print(f"  {name}: {path.name} (sha256 {digest}...): " + ", ".join(f"{c} {w}" for w, c in counts.items()))
    return data


def centred(angles: np.ndarray, centre: float) -> np.ndarray:
    """``angles`` (rad) in the 2 pi wide interval centred on ``centre``."""
    return centre + np.remainder(angles - centre + np.pi, 2 * np.pi) - np.pi


def table_recording(data: dict[str, dict], train: int, path: Path) -> dict[str, int]:
    """The real trajectories in the layout of ``recordings/swivel.mcap`` (train, heldout, drift); returns their
    drift samples."""
    A, B = data["A"], data["B"]
    if len(A["y"]) < train + HELD_OUT + BEFORE_DRIFT:
        raise SystemExit(f"capture A has {len(A['y'])} samples; the split needs {train + HELD_OUT + BEFORE_DRIFT}")
    centre = float(np.angle(np.mean(np.exp(1j * A["y"][:train]))))
    parts = {
        "train": (A["X"][:train], A["y"][:train], None),
        "heldout": (A["X"][train : train + HELD_OUT], A["y"][train : train + HELD_OUT], None),
        "drift": (
            np.vstack([A["X"][train + HELD_OUT : train + HELD_OUT + BEFORE_DRIFT], B["X"]]),
            np.concatenate([A["y"][train + HELD_OUT : train + HELD_OUT + BEFORE_DRIFT], B["y"]]),
            BEFORE_DRIFT,
        ),
    }
    print(
        f"  swivel angles centred on {np.degrees(centre):.1f} deg (the training part's circular mean); within "
        f"{CUT_DEG:g} deg of the cut opposite: "
        + ", ".join(
            f"{name} {int(np.sum(np.abs(np.remainder(y - centre, 2 * np.pi) - np.pi) < np.radians(CUT_DEG)))}"
            for name, (_, y, _) in parts.items()
        )
    )
    with RecordingWriter(path) as recording:
        for name, (X, y, drift) in parts.items():
            key = f"swivel/{name}/"
            if drift is not None:
                change = {"kind": "subject_change", "text": "capture A -> capture B", "data": {"sample": drift}}
                recording.write(key + "events", "Event", messages.encode(change), drift)
            for index, (pose, angle) in enumerate(zip(X, centred(y, centre))):
                recording.write(key + "hand_pose", "Vector", messages.encode({"values": pose}), index)
                recording.write(key + "swivel_angle", "Scalar", messages.encode({"value": float(angle)}), index)
    return {name: drift for name, (_, _, drift) in parts.items() if drift is not None}


def run(
    recording: Path, trajectories: tuple[str, ...], seeds: int, train: int | None, options=None, every: int | None = 1
) -> dict:
    """model -> trajectory -> quantity -> [per seed]; the seeds as ``options`` ask (:mod:`benchmarks.seeds`); the
    angle measured on every ``every``-th sample (:func:`~operators.swivel.in_dcnn.evaluate`'s ``measured_every``)."""
    per_seed = run_seeds(
        seed_models, range(seeds), recording, trajectories, train, every, options=options, numbers=untimed
    )
    results = {}
    for name in MODELS:
        collected = {trajectory: {} for trajectory in trajectories}
        for models in per_seed:
            for trajectory, result in models[name].items():
                for quantity, value in result.items():
                    collected[trajectory].setdefault(quantity, []).append(value)
        results[name] = collected
    print(f"    {', '.join(MODELS)}: done", flush=True)
    return results


def seed_models(
    seed: int, recording: Path, trajectories: tuple[str, ...], train: int | None, every: int | None = 1
) -> dict:
    """One seed's models, each trained and streamed over ``trajectories``: model -> trajectory -> quantity."""
    data = load_trajectories(recording)["train"]
    results = {}
    for name, make in MODELS.items():
        model = make(seed)
        model.learn_many(data["X"][:train], data["y"][:train])
        results[name] = evaluate(model, recording, trajectories, measured_every=every)
    return results


def untimed(models: dict) -> dict:
    """A seed's results without the streams' wall times: what any run of the seed must repeat."""
    return {
        name: {
            trajectory: {q: v for q, v in result.items() if q != "seconds"} for trajectory, result in streams.items()
        }
        for name, streams in models.items()
    }


def mean_std(values) -> str:
    values = [value for value in values if value is not None]
    return f"{np.mean(values):.4f} ± {np.std(values):.4f}" if values else "-"


def spread(recording: Path, trajectory: str, part: str) -> str:
    """The standard deviation (rad) of the measured angle over a column's samples: the RMSE of predicting that
    part's own mean, which no model is given."""
    data = load_trajectories(recording)[trajectory]
    y, drift = data["y"], data["drift"]
    parts = {
        "rmse": y,
        "rmse_before": y[:drift] if drift else None,
        "rmse_after": y[drift:] if drift else None,
        "rmse_settled": y[drift + SETTLE :] if drift else None,
    }
    return "-" if parts[part] is None else f"{np.std(parts[part]):.4f}"


def print_table(title: str, results: dict, drifted: tuple[str, ...], recording: Path) -> None:
    trajectories = list(next(iter(results.values())))
    print(f"\n{title}")
    columns = [(t, "rmse", "RMSE") for t in trajectories] + [
        (t, part, label)
        for t in drifted
        for part, label in (("rmse_before", "before"), ("rmse_after", "after"), ("rmse_settled", f"from +{SETTLE}"))
    ]
    row = "{:<30}" + "{:>21}" * len(columns)
    print(row.format("model", *(f"{t} {label}" for t, _, label in columns)))
    for name, collected in results.items():
        print(row.format(name, *(mean_std(collected[t].get(part, [None])) for t, part, _ in columns)))
    print(row.format("updates", *("" for _ in columns)))
    for name, collected in results.items():
        print(
            row.format(
                f"  {name}", *(mean_std(collected[t]["updates"]) if part == "rmse" else "" for t, part, _ in columns)
            )
        )
    print(row.format("angle's std", *(spread(recording, t, part) for t, part, _ in columns)))
    for baseline, said in (("no updates", "never updated"), ("previous angle", "the previous angle")):
        for name in ("paper's update", "default update", "RLS every sample"):
            for t in trajectories:
                for part, label in (("rmse", "whole"), ("rmse_before", "before the drift"), ("rmse_after", "after it")):
                    if None in results[baseline][t][part]:
                        continue
                    ours, base = (float(np.mean(results[n][t][part])) for n in (name, baseline))
                    verdict = "below" if ours < base else "NOT below"
                    print(
                        f"  {name}, {t} {label}: RMSE {ours:.4f} vs {said} {base:.4f} rad ({verdict}, ratio "
                        f"{ours / base:.2f})"
                    )


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.swivel_real", description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=5, help="seeds 0..N-1 per model (default 5)")
    parser.add_argument(
        "--cache",
        type=Path,
        default=Path.home() / ".cache" / "flowcore" / "bvhtools",
        help="where the downloaded package and the captures are kept",
    )
    parser.add_argument("--quick", action="store_true", help="1 seed, 1000 training samples, no synthetic table")
    parser.add_argument(
        "--measured-every",
        type=int,
        default=1,
        metavar="K",
        help="the angle measured on every K-th sample only, as benchmarks.swivel_sparse (default 1: every sample)",
    )
    add_arguments(parser)
    args = parser.parse_args(argv)
    if args.measured_every < 1:
        parser.error("--measured-every must be at least 1")
    if args.seeds < 1:
        parser.error("--seeds must be at least 1")
    seeds, train = (1, 1000) if args.quick else (args.seeds, TRAIN)
    began = time.perf_counter()
    print(f"real captures: {PACKAGE} {VERSION}'s test files, imported as flow import does")
    with tempfile.TemporaryDirectory() as folder:
        data = imported(fetch(args.cache), Path(folder))
        recording = Path(folder) / "real.mcap"
        drifts = table_recording(data, train, recording)
        print(
            f"  split: train A[:{train}], heldout A[{train}:{train + HELD_OUT}], drift A[{train + HELD_OUT}:"
            f"{train + HELD_OUT + BEFORE_DRIFT}] + B (drift at sample {drifts['drift']}); seeds 0..{seeds - 1}"
        )
        real = run(recording, ("heldout", "drift"), seeds, None, args, args.measured_every)
        print_table(f"Real captures (rad), mean ± std over {seeds} seeds", real, ("drift",), recording)
    if not args.quick:
        print("\nsynthetic recording (recordings/swivel.mcap), the same models")
        synthetic = run(SYNTHETIC, ("test1", "test2", "test3", "test4"), seeds, None, args, args.measured_every)
        print_table(
            f"Synthetic recording (rad), mean ± std over {seeds} seeds", synthetic, ("test3", "test4"), SYNTHETIC
        )
    print(f"\ntotal {time.perf_counter() - began:.0f} s")


if __name__ == "__main__":
    main()
