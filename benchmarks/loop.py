"""Closed loops in flowcore next to the same loop in a plain Python loop, in the same run; the live round trip.

    python -m benchmarks.loop [--seconds 10] [--live-seconds 5] [--rounds 3]

Lockstep (rate max), one process:

- the two-operator loop of the tests (a controller that halves the error, a plant that integrates; Scalars), its
  iterations per second against the same two steps of arithmetic in a plain Python loop;
- pipelines/closed_loop.yaml (a PD + gravity controller, ``joint_pd``, answering every 1 ms state of a
  torque-driven KUKA LWR4+, ``mujoco``), against :class:`~operators.joint_pd.JointPDController` and
  :class:`~operators.mujoco_sim.ArmSimulator` (one ``mj_step`` a command) called in a plain Python loop: the ratio
  is what the engine costs a loop iteration, and iterations per second / 1000 is how much faster than real time the
  1 kHz loop runs (target: at least 5x).

Each loop runs twice: with its operators free to run on any CPU, and with both on one (``cpu: 0``, as
pipelines/closed_loop.yaml ships): a loop hands each sample to the other operator, and with the interpreter lock
only one of them runs at a time, so on one CPU the hand-over wakes no other core.

Wall clock: the same YAML live (``mode: wallclock``, ``realtime: true``, ``order: arrival``) for ``--live-seconds``;
the controller's round trip (from its command to the first state later than it) as the run summary gives it.

An iteration is one command and the state that answers it. A pipeline's time is its ``run()``, start-up included
(its Zenoh session and operators are made before); the plain loops and the pipelines alternate over ``--rounds``
rounds and the table shows medians.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np

from benchmarks.timed import timed_run
from flowcore import pipeline
from flowcore.runtime import Runtime
from flowcore.runtime.stats import TIMING_WINDOW, percentile
from operators.joint_pd import JointPDController
from operators.joint_targets import sinusoid_targets
from operators.mujoco_sim import ArmSimulator
from tests.conftest import closed_loop_text  # also registers test_halver and test_integrator


def halving_pipeline(seconds: float, tag: str, one_cpu: bool) -> pipeline.Pipeline:
    cpu = "cpu: 0, " if one_cpu else ""
    return pipeline.loads(f"""
name: loop-benchmark
namespace: loopbench{os.getpid()}x{tag}
operators:
  - {{name: targets, type: generator, params: {{message: Scalar, rate_hz: 30, duration_s: {seconds}}},
     outputs: {{out: target}}}}
  - {{name: controller, type: test_halver, {cpu}inputs: {{target: target, state: {{key: state, feedback: true}}}},
     outputs: {{command: command}}}}
  - {{name: plant, type: test_integrator, {cpu}inputs: {{command: command}}, outputs: {{state: state}}}}
""")


def closed_loop_pipeline(seconds: float, tag: str, one_cpu: bool = True, live: bool = False) -> pipeline.Pipeline:
    """pipelines/closed_loop.yaml as shipped (its loop on one CPU), or with its operators free to use any CPU."""
    text = closed_loop_text(f"loopbench{os.getpid()}x{tag}", seconds, live)
    if not one_cpu:
        text = "\n".join(line for line in text.splitlines() if not line.strip().startswith("cpu:"))
    return pipeline.loads(text, "closed_loop.yaml")


def iterations(pipe: pipeline.Pipeline) -> float:
    """Loop iterations per second of a run of ``pipe``."""
    return pipeline_iterations(pipe)[0]


def pipeline_iterations(pipe: pipeline.Pipeline) -> tuple[float, Runtime]:
    """Loop iterations per second of a run of ``pipe``, and its runtime."""
    wall, runtime = timed_run(pipe)
    controller = next(runner for runner in runtime.runners if runner.name == "controller")
    return controller.stats.emitted / wall, runtime


def plain_halving_iterations(iterations: int) -> float:
    """The halving loop's arithmetic, 30 Hz targets held over 1 ms steps, in a plain Python loop."""
    start, state, target = time.perf_counter(), 0.0, 0.0
    for step in range(iterations):
        if step % 33 == 0:
            target = float(np.sin(step / 1000))
        command = (target - state) / 2
        state += command
    return iterations / (time.perf_counter() - start)


def plain_pd_iterations(seconds: float) -> float:
    """The PD + gravity controller and one mj_step a command, in a plain Python loop, on the same targets."""
    sim, controller = ArmSimulator("kuka_lwr4", control="effort"), JointPDController("kuka_lwr4")
    steps, every = round(seconds * 1000), round(1000 / 30)
    positions, velocities = sinusoid_targets(sim.robot, np.arange(0, steps, every) / 1000, amplitude=0.4)
    start = time.perf_counter()
    for step in range(steps):
        if step % every == 0:
            controller.set_target(positions[step // every], velocities[step // every])
        position, velocity, _ = sim.state()
        sim.command_effort(controller.effort(position, velocity))
        sim.step(1)
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=10.0, help="event time of each lockstep run, s")
    parser.add_argument("--live-seconds", type=float, default=5.0, help="wall time of the live run, s")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    results: dict[str, list[float]] = {}
    for index in range(args.rounds):
        for label, measure in (
                ("plain halving loop", lambda: plain_halving_iterations(round(args.seconds * 1000))),
                ("halving loop, any CPU", lambda: iterations(halving_pipeline(args.seconds, f"h{index}", False))),
                ("halving loop, one CPU", lambda: iterations(halving_pipeline(args.seconds, f"o{index}", True))),
                ("plain PD + mj_step loop", lambda: plain_pd_iterations(args.seconds)),
                ("PD + MuJoCo loop, any CPU", lambda: iterations(closed_loop_pipeline(args.seconds, f"m{index}", False))),
                ("PD + MuJoCo loop, one CPU", lambda: iterations(closed_loop_pipeline(args.seconds, f"c{index}")))):
            results.setdefault(label, []).append(measure())
    median = {label: statistics.median(values) for label, values in results.items()}
    print(f"lockstep, one process, {args.seconds:g} s of event time, median of {args.rounds} rounds; 'one CPU': the "
          f"loop's operators with cpu: 0, as pipelines/closed_loop.yaml ships")
    print(f"{'':32s} {'iterations/s':>13s} {'x real time':>12s} {'flowcore / plain':>17s}")
    for plain, ours in (("plain halving loop", ("halving loop, any CPU", "halving loop, one CPU")),
                        ("plain PD + mj_step loop", ("PD + MuJoCo loop, any CPU", "PD + MuJoCo loop, one CPU"))):
        for label in (plain, *ours):
            ratio = f"{median[label] / median[plain]:.3f}" if label != plain else ""
            print(f"{label:32s} {median[label]:13,.0f} {median[label] / 1000:12.1f} {ratio:>17s}")
    _, runtime = pipeline_iterations(closed_loop_pipeline(args.live_seconds, "live", live=True))
    loop = next(runner for runner in runtime.runners if runner.name == "controller").loop
    trips = loop.round_trips[:min(loop.answered, TIMING_WINDOW)]
    arm = next(runner for runner in runtime.runners if runner.name == "arm")
    print(f"wall clock, PD + MuJoCo at 1 kHz for {args.live_seconds:g} s: round trip p50 "
          f"{percentile(trips, 0.5) / 1e3:.0f} us, p99 {percentile(trips, 0.99) / 1e3:.0f} us over {loop.answered} "
          f"commands; the arm's overruns: {arm.operator.counters.get('overrun', 0)}")


if __name__ == "__main__":
    main()
