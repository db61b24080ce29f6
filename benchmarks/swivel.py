"""Table I of Su et al. on recordings/swivel.mcap, and the swivel controller in a closed MuJoCo loop, in one run.

    python -m benchmarks.swivel [--seeds 10] [--quick]

Su et al., "An Incremental Learning Framework for Human-like Redundancy Optimization of Anthropomorphic
Manipulators", IEEE (Table I: RMSE and cumulative predictive time of IN-DCNN, DCNN, LSTM, FFNN and CFNN on four
test trajectories of 1500 samples, ten runs).

Models (``operators.swivel.in_dcnn.MODELS``: IN-DCNN, DCNN, the CNN that never updates, LSTM, FFNN, CFNN), for
each seed 0..N-1 (the model's ``seed``, which it passes to ``seeded``):

- trained with ``learn_many`` on the ``train`` trajectory (timed);
- streamed over test1-4 with ``evaluate``: predict each sample, then ``update`` with the measured angle, each
  trajectory from a copy of the trained model. Reported: the RMSE of each trajectory (rad), the RMSE before and
  after the subject change of test3 and test4 (the recording's ``subject_change`` sample), the updates, and the
  cumulative processing time of a trajectory (s, predictions and updates: the paper's sum of ct).

Tables give mean +- std over the seeds, the paper's values (as printed in Table I) beside ours where it has them.
Targets: IN-DCNN's RMSE after the drift at most DCNN's and at most 0.9 times the no-update CNN's; IN-DCNN's
cumulative time per trajectory at most 5 s and at least 10 times less than DCNN's.

Controller (``operators.swivel_control.SwivelController``, ``mode="task_priority"`` against ``mode="paper"``):
started at rest on the target (commands integrated without dynamics from a pose near it), it drives
``operators.mujoco_sim.ArmSimulator`` (position control, 1 kHz, one ``mj_step`` per command ``q + qdot dt`` with
velocity qdot) for 2 s round a 5 cm circle at 0.5 Hz in the vertical plane facing the robot, the desired swivel a
0.1 rad sinusoid at 0.25 Hz about -0.5 rad, with their rates fed forward (the loop of
tests/test_swivel_control.py). Reported after the first 100 ms: max and RMS end-effector position error (mm) and
swivel error (deg), and the median and 99th percentile of ``step``'s wall time in that plain Python loop (us,
target: median at most 300 us).

``--quick``: one seed, the models trained on the first 500 training samples, a 1 s loop: a smoke run.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from operators.mujoco_sim import ArmSimulator
from operators.swivel.in_dcnn import MODELS, evaluate, load_trajectories
from operators.swivel_control import SwivelController

RECORDING = Path(__file__).resolve().parent.parent / "recordings" / "swivel.mcap"
TESTS = ("test1", "test2", "test3", "test4")
DRIFTED = ("test3", "test4")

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

DT = 0.001  # s: the simulator's step and the controller's
HAND = [0.35, -0.15, 0.05, 0.0, 0.3, 0.0]  # the human hand pose the circle is centred on (m, rad)
START = np.array([-0.5, -1.8, -0.5, -1.25, 0.0, 0.0, 0.0])  # a joint pose near it, the elbow low and out
SWIVEL, SWIVEL_AMPLITUDE, SWIVEL_HZ = -0.5, 0.1, 0.25  # rad, rad, Hz
RADIUS, CIRCLE_HZ = 0.05, 0.5  # m, Hz
SETTLED_STEPS = 100  # 100 ms at 1 kHz


def mean_std(values, digits: int) -> str:
    return f"{np.mean(values):.{digits}f} ± {np.std(values):.{digits}f}"


def check(name: str, passed: bool, detail: str) -> None:
    print(f"  [{'PASS' if passed else 'FAIL'}] {name}: {detail}")


def run_models(seeds: int, train_samples: int | None) -> dict[str, dict]:
    """model -> {"train": [s per seed], trajectory -> {quantity -> [per seed]}}."""
    train = load_trajectories(RECORDING)["train"]
    X, y = train["X"][:train_samples], train["y"][:train_samples]
    print(f"training on {len(y)} samples of 'train'; streaming {', '.join(TESTS)}; seeds 0..{seeds - 1}")
    results = {}
    for name, kind in MODELS.items():
        collected = {"train": [], **{trajectory: {} for trajectory in TESTS}}
        for seed in range(seeds):
            model = kind(seed=seed)
            start = time.perf_counter()
            model.learn_many(X, y)
            collected["train"].append(time.perf_counter() - start)
            for trajectory, result in evaluate(model, RECORDING, TESTS).items():
                for quantity, value in result.items():
                    collected[trajectory].setdefault(quantity, []).append(value)
        print(f"  {name}: done ({sum(collected['train']):.1f} s training in all)", flush=True)
        results[name] = collected
    return results


def print_model_tables(results: dict[str, dict], seeds: int) -> None:
    drifts = {name: load_trajectories(RECORDING)[name]["drift"] for name in DRIFTED}
    row = "{:<15}{:<20}" + "{:>18}" * len(TESTS)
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

    columns = [f"{t} {part} {drifts[t]}" for t in DRIFTED for part in ("before", "after")]
    row = "{:<15}" + "{:>22}" * len(columns)
    print("\nRMSE (rad) before / after the subject change (its sample), mean ± std (not in the paper)")
    print(row.format("model", *columns))
    for name, collected in results.items():
        print(row.format(name, *(mean_std(collected[t][f"rmse_{part}"], 4)
                                 for t in DRIFTED for part in ("before", "after"))))

    print("\nTargets (on the means over seeds)")
    after = {name: {t: float(np.mean(results[name][t]["rmse_after"])) for t in DRIFTED}
             for name in ("IN-DCNN", "DCNN", "no-update CNN")}
    for t in DRIFTED:
        check(f"{t}: IN-DCNN RMSE after the drift <= DCNN's", after["IN-DCNN"][t] <= after["DCNN"][t],
              f"{after['IN-DCNN'][t]:.4f} vs {after['DCNN'][t]:.4f} rad")
        check(f"{t}: IN-DCNN RMSE after the drift <= 0.9 x no-update CNN's",
              after["IN-DCNN"][t] <= 0.9 * after["no-update CNN"][t],
              f"{after['IN-DCNN'][t]:.4f} vs {after['no-update CNN'][t]:.4f} rad "
              f"(ratio {after['IN-DCNN'][t] / after['no-update CNN'][t]:.2f})")
    for t in TESTS:
        incremental = float(np.mean(results["IN-DCNN"][t]["seconds"]))
        full = float(np.mean(results["DCNN"][t]["seconds"]))
        check(f"{t}: IN-DCNN cumulative time <= 5 s", incremental <= 5.0, f"{incremental:.3f} s")
        check(f"{t}: IN-DCNN >= 10x faster than DCNN", full >= 10 * incremental,
              f"{full:.3f} / {incremental:.3f} s = {full / incremental:.1f}x")


def reference(t: float, centre: np.ndarray):
    """The end-effector target at time t, its twist, the desired swivel and its rate (rad/s)."""
    phase, swivel_phase = 2 * math.pi * CIRCLE_HZ * t, 2 * math.pi * SWIVEL_HZ * t
    position = centre + RADIUS * np.array([0.0, math.cos(phase) - 1.0, math.sin(phase)])
    twist = 2 * math.pi * CIRCLE_HZ * RADIUS * np.array([0.0, -math.sin(phase), math.cos(phase), 0.0, 0.0, 0.0])
    return (position, twist, SWIVEL + SWIVEL_AMPLITUDE * math.sin(swivel_phase),
            2 * math.pi * SWIVEL_HZ * SWIVEL_AMPLITUDE * math.cos(swivel_phase))


def run_controller(mode: str, duration_s: float) -> dict:
    """The closed loop of one mode: its errors after SETTLED_STEPS and step times."""
    controller = SwivelController("kuka_lwr4", mode=mode, dt=DT)
    centre, rotation = controller.target_from_hand(HAND)
    q, at_rest = START, SwivelController("kuka_lwr4")
    for _ in range(2000):  # commands integrated without dynamics: at rest on the start of the circle
        q = at_rest.step(q, centre, rotation, SWIVEL).position
    sim = ArmSimulator(controller.robot, initial_position=q)
    ee_errors, swivel_errors, step_ns = [], [], []
    for index in range(round(duration_s / DT)):
        position, twist, swivel, swivel_rate = reference(index * DT, centre)
        measured = sim.state()[0]
        start = time.perf_counter_ns()
        step = controller.step(measured, position, rotation, swivel, twist=twist, swivel_rate=swivel_rate)
        step_ns.append(time.perf_counter_ns() - start)
        ee_errors.append(step.ee_error)
        swivel_errors.append(math.remainder(swivel - step.swivel, 2 * math.pi))
        sim.command(step.position, step.velocity)
        sim.step(1)
    ee_mm = 1e3 * np.array(ee_errors[SETTLED_STEPS:])
    swivel_deg = np.degrees(np.abs(swivel_errors[SETTLED_STEPS:]))
    return {"ee max (mm)": ee_mm.max(), "ee RMS (mm)": np.sqrt(np.mean(ee_mm ** 2)),
            "swivel max (deg)": swivel_deg.max(), "swivel RMS (deg)": np.sqrt(np.mean(swivel_deg ** 2)),
            "step median (us)": np.median(step_ns) / 1e3, "step p99 (us)": np.percentile(step_ns, 99) / 1e3,
            "counts": controller.counts | sim.counts}


def print_controller_table(duration_s: float) -> None:
    loops = {mode: run_controller(mode, duration_s) for mode in ("task_priority", "paper")}
    quantities = [key for key in loops["task_priority"] if key != "counts"]
    print(f"\nSwivel controller, closed loop with ArmSimulator (kuka_lwr4, position control, 1 kHz), {duration_s:g} s "
          f"round a {RADIUS * 100:g} cm circle at {CIRCLE_HZ:g} Hz, errors after {SETTLED_STEPS} ms")
    row = "{:<15}" + "{:>18}" * len(quantities)
    print(row.format("mode", *quantities))
    for mode, result in loops.items():
        print(row.format(mode, *(f"{result[key]:.4f}" if "us" not in key else f"{result[key]:.0f}"
                                 for key in quantities)))
    for mode, result in loops.items():
        print(f"  {mode} counts: {result['counts']}")
    print("\nTargets")
    for mode, result in loops.items():
        check(f"{mode}: median step time <= 300 us", result["step median (us)"] <= 300,
              f"{result['step median (us)']:.0f} us")
    ratio = loops["paper"]["swivel max (deg)"] / loops["task_priority"]["swivel max (deg)"]
    print(f"  paper / task_priority max swivel error: {ratio:.0f}x")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.swivel", description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1 per model (default 10)")
    parser.add_argument("--quick", action="store_true", help="1 seed, 500 training samples, a 1 s loop")
    args = parser.parse_args(argv)
    seeds, train_samples, duration_s = (1, 500, 1.0) if args.quick else (args.seeds, None, 2.0)
    if seeds < 1:
        parser.error("--seeds must be at least 1")
    start = time.perf_counter()
    print_model_tables(run_models(seeds, train_samples), seeds)
    print_controller_table(duration_s)
    print(f"\ntotal {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
