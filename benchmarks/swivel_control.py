"""The swivel controller's null-space term in a closed MuJoCo loop: task priority, the paper's eqs. 18-19, and the
end-effector task alone, in one run.

    python -m benchmarks.swivel_control [--quick]

Su et al., "An Incremental Learning Framework for Human-like Redundancy Optimization of Anthropomorphic
Manipulators", IEEE, eqs. 17-20 (the swivel angle in the null space of the end-effector task).

Rows (``operators.swivel.swivel_control.SwivelController`` on kuka_lwr4, driving ``operators.mujoco_sim.ArmSimulator``:
position control, 1 kHz, one ``mj_step`` per command ``q + qdot dt`` with velocity qdot):

- ``task_priority``: the exact swivel Jacobian with feedback (the default);
- ``paper``: eq. 18 with eq. 19's ``u_psi`` signed to agree with psi (``operators.swivel.human_arm.swivel_direction``),
  the desired swivel rate fed forward, no feedback;
- ``paper, u_psi as printed``: eq. 19 as the paper prints it, ``SE x EW``, the opposite direction under this
  project's psi. The term is linear in the rate, so this row is ``paper`` fed the negated rate;
- ``no null-space term``: ``paper`` fed a zero rate, which leaves the end-effector task alone (the baseline a
  reviewer tries first: does the term do anything?).

Scenarios, each started at rest on the target (commands integrated without dynamics from a pose near it):

- hand held still: the end effector on its target while the desired swivel ramps at 0.2 rad/s for 0.5 s from
  -1.0, -0.5 and 0 rad; reported: the swivel gain (its change over the desired change: 1 tracks, 0 does nothing,
  negative turns it backwards) and the largest end-effector error (mm);
- circle: 2 s round a 5 cm circle at 0.5 Hz in the vertical plane facing the robot, the desired swivel a 0.1 rad
  sinusoid at 0.25 Hz about -0.5 rad, both rates fed forward (the loop of tests/test_swivel_control.py); reported
  after the first 100 ms: max and RMS end-effector error (mm) and swivel error (deg), and the median of ``step``'s
  wall time (us, target: at most 300 us).

``--quick``: the ramp from -0.5 rad only and a 1 s circle: a smoke run.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from operators.mujoco_sim import ArmSimulator
from operators.swivel.swivel_control import SwivelController

DT = 0.001  # s: the simulator's step and the controller's
HAND = [0.35, -0.15, 0.05, 0.0, 0.3, 0.0]  # the human hand pose the circle is centred on (m, rad)
START = np.array([-0.5, -1.8, -0.5, -1.25, 0.0, 0.0, 0.0])  # a joint pose near it, the elbow low and out
SWIVEL, SWIVEL_AMPLITUDE, SWIVEL_HZ = -0.5, 0.1, 0.25  # rad, rad, Hz
RADIUS, CIRCLE_HZ = 0.05, 0.5  # m, Hz
SETTLED_STEPS = 100  # 100 ms at 1 kHz
RAMP_RATE, RAMP_S = 0.2, 0.5  # rad/s, s
RAMP_STARTS = (-1.0, -0.5, 0.0)  # rad

ROWS = {  # row -> (controller mode, factor on the fed-forward swivel rate)
    "task_priority": ("task_priority", 1.0),
    "paper": ("paper", 1.0),
    "paper, u_psi as printed": ("paper", -1.0),
    "no null-space term": ("paper", 0.0),
}


def at_rest(swivel: float):
    """A controller-free start: joint positions on the hand target with the elbow at ``swivel``, and the target."""
    controller = SwivelController("kuka_lwr4")
    position, rotation = controller.target_from_hand(HAND)
    q = START
    for _ in range(2000):
        q = controller.step(q, position, rotation, swivel).position
    return q, position, rotation


def held_still(mode: str, factor: float, swivel: float) -> dict:
    """The desired swivel ramps from ``swivel`` with the end effector held: the swivel gain, the ee error."""
    q, position, rotation = at_rest(swivel)
    controller = SwivelController("kuka_lwr4", mode=mode, dt=DT)
    sim = ArmSimulator(controller.robot, initial_position=q)
    start, ee_error = controller.step(sim.state()[0], position, rotation, swivel).swivel, 0.0
    for index in range(round(RAMP_S / DT)):
        step = controller.step(
            sim.state()[0], position, rotation, swivel + RAMP_RATE * index * DT, swivel_rate=factor * RAMP_RATE
        )
        ee_error = max(ee_error, step.ee_error)
        sim.command(step.position, step.velocity)
        sim.step(1)
    end = controller.step(sim.state()[0], position, rotation, swivel).swivel
    return {"gain": (end - start) / (RAMP_RATE * RAMP_S), "ee max (mm)": 1e3 * ee_error}


def reference(t: float, centre: np.ndarray):
    """The end-effector target at time t, its twist, the desired swivel and its rate (rad/s)."""
    phase, swivel_phase = 2 * math.pi * CIRCLE_HZ * t, 2 * math.pi * SWIVEL_HZ * t
    position = centre + RADIUS * np.array([0.0, math.cos(phase) - 1.0, math.sin(phase)])
    twist = 2 * math.pi * CIRCLE_HZ * RADIUS * np.array([0.0, -math.sin(phase), math.cos(phase), 0.0, 0.0, 0.0])
    return (
        position,
        twist,
        SWIVEL + SWIVEL_AMPLITUDE * math.sin(swivel_phase),
        2 * math.pi * SWIVEL_HZ * SWIVEL_AMPLITUDE * math.cos(swivel_phase),
    )


def circle(mode: str, factor: float, duration_s: float) -> dict:
    """The circle of one row: its errors after SETTLED_STEPS and its step times."""
    q, centre, rotation = at_rest(SWIVEL)
    controller = SwivelController("kuka_lwr4", mode=mode, dt=DT)
    sim = ArmSimulator(controller.robot, initial_position=q)
    ee_errors, swivel_errors, step_ns = [], [], []
    for index in range(round(duration_s / DT)):
        position, twist, swivel, swivel_rate = reference(index * DT, centre)
        measured = sim.state()[0]
        start = time.perf_counter_ns()
        step = controller.step(measured, position, rotation, swivel, twist=twist, swivel_rate=factor * swivel_rate)
        step_ns.append(time.perf_counter_ns() - start)
        ee_errors.append(step.ee_error)
        swivel_errors.append(math.remainder(swivel - step.swivel, 2 * math.pi))
        sim.command(step.position, step.velocity)
        sim.step(1)
    ee_mm = 1e3 * np.array(ee_errors[SETTLED_STEPS:])
    swivel_deg = np.degrees(np.abs(swivel_errors[SETTLED_STEPS:]))
    return {
        "ee max (mm)": ee_mm.max(),
        "ee RMS (mm)": np.sqrt(np.mean(ee_mm**2)),
        "swivel max (deg)": swivel_deg.max(),
        "swivel RMS (deg)": np.sqrt(np.mean(swivel_deg**2)),
        "step median (us)": np.median(step_ns) / 1e3,
    }


def print_table(title: str, results: dict[str, dict]) -> None:
    print(f"\n{title}")
    quantities = list(next(iter(results.values())))
    row = "{:<26}" + "{:>18}" * len(quantities)
    print(row.format("row", *quantities))
    for name, result in results.items():
        print(row.format(name, *(f"{result[key]:.0f}" if "us" in key else f"{result[key]:.4f}" for key in quantities)))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.swivel_control", description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="one ramp and a 1 s circle")
    args = parser.parse_args(argv)
    starts, duration_s = ((SWIVEL,), 1.0) if args.quick else (RAMP_STARTS, 2.0)
    began = time.perf_counter()
    still = {}
    for name, (mode, factor) in ROWS.items():
        runs = {swivel: held_still(mode, factor, swivel) for swivel in starts}
        still[name] = {
            **{f"gain from {swivel:+.1f}": run["gain"] for swivel, run in runs.items()},
            "ee max (mm)": max(run["ee max (mm)"] for run in runs.values()),
        }
    print_table(
        f"Hand held still, the desired swivel ramping at {RAMP_RATE:g} rad/s for {RAMP_S:g} s (gain: the "
        f"swivel's change over the desired change)",
        still,
    )
    loops = {name: circle(mode, factor, duration_s) for name, (mode, factor) in ROWS.items()}
    print_table(
        f"Circle: {duration_s:g} s round a {RADIUS * 100:g} cm circle at {CIRCLE_HZ:g} Hz, the swivel a "
        f"{SWIVEL_AMPLITUDE:g} rad sinusoid at {SWIVEL_HZ:g} Hz, errors after {SETTLED_STEPS} ms",
        loops,
    )
    print("\nTargets")
    for name in ("task_priority", "paper"):
        gains = [value for key, value in still[name].items() if key.startswith("gain")]
        print(
            f"  [{'PASS' if min(gains) > 0 else 'FAIL'}] {name}: the swivel turns the way it is asked with the "
            f"hand still (gains {', '.join(f'{gain:.3f}' for gain in gains)})"
        )
        median = loops[name]["step median (us)"]
        print(f"  [{'PASS' if median <= 300 else 'FAIL'}] {name}: median step time <= 300 us ({median:.0f} us)")
    alone, paper = loops["no null-space term"]["swivel max (deg)"], loops["paper"]["swivel max (deg)"]
    print(
        f"  paper's circle swivel error against the end-effector task alone: {paper:.2f} vs {alone:.2f} deg "
        f"({'better' if paper < alone else 'not better'})"
    )
    print(f"\ntotal {time.perf_counter() - began:.0f} s")


if __name__ == "__main__":
    main()
