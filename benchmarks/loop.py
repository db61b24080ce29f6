"""Closed loops in flowcore next to the same loop in a plain Python loop, in the same run; the live round trip.

    python -m benchmarks.loop [--seconds 10] [--live-seconds 5] [--rounds 3]

Lockstep (rate max), one process:

- the two-operator loop of the tests (a controller that halves the error, a plant that integrates; Scalars), its
  iterations per second against the same two steps of arithmetic in a plain Python loop;
- the halving loop's floor: its two handlers called in a bare Python loop, once with prepared samples and an emit
  that only keeps what it is given (the operators' own cost), once with what a hop on this Operator API must do
  besides (each emit encodes its payload and packs a header; each sample is parsed and validated from those bytes
  into a Sample), in no engine at all: what bounds the pipeline's rows;
- pipelines/closed_loop.yaml (a PD + gravity controller, ``joint_pd``, answering every 1 ms state of a
  torque-driven KUKA LWR4+, ``mujoco``), against :class:`~operators.joint_pd.JointPDController` and
  :class:`~operators.mujoco_sim.ArmSimulator` (one ``mj_step`` a command) called in a plain Python loop: the ratio
  is what the engine costs a loop iteration, and iterations per second / 1000 is how much faster than real time the
  1 kHz loop runs (target: at least 5x).

Each loop runs three ways: its two operators on threads of their own, free to run on any CPU; on threads of their
own pinned to one CPU (``cpu: 0``: a hand-over then wakes no other core); and on one thread (``thread: loop``, as
pipelines/closed_loop.yaml ships, no ``cpu:``), where a sample from one to the other is a call on that thread, not a
hand-over between two.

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

from flowcore import messages, pipeline
from flowcore.runtime import Runtime
from flowcore.runtime.stats import TIMING_WINDOW, percentile
from flowcore.wire import DATA, HEADER, Sample
from operators.joint_pd import JointPDController
from operators.joint_targets import sinusoid_targets
from operators.mujoco_sim import ArmSimulator
from tests.conftest import Halver, Integrator, closed_loop_text  # also registers test_halver and test_integrator

PLACES = ("any CPU", "one CPU", "one thread")  # where a loop's two operators run: see the module's docstring
PLACE_SETTING = {"any CPU": "", "one CPU": "cpu: 0", "one thread": "thread: loop"}
LOOP_OF = {"plain halving loop": "halving loop", "plain PD + mj_step loop": "PD + MuJoCo loop"}  # its pipeline's rows
FLOORS = {"handlers alone": False, "handlers + a hop's bytes": True}  # the halving loop's floor rows: hop or not


def halving_pipeline(seconds: float, tag: str, place: str) -> pipeline.Pipeline:
    cpu = f"{PLACE_SETTING[place]}, " if PLACE_SETTING[place] else ""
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


def closed_loop_pipeline(seconds: float, tag: str, place: str = "one thread", live: bool = False) -> pipeline.Pipeline:
    """pipelines/closed_loop.yaml as shipped (its loop on one thread), or with its loop's operators on threads of
    their own, on any CPU or on one."""
    text = closed_loop_text(f"loopbench{os.getpid()}x{tag}", seconds, live)
    lines = [
        line.replace("thread: loop", PLACE_SETTING[place]) if line.strip().startswith("thread:") else line
        for line in text.splitlines()
    ]
    return pipeline.loads("\n".join(line for line in lines if line.strip()), "closed_loop.yaml")


def iterations(pipe: pipeline.Pipeline) -> tuple[float, float]:
    """Loop iterations per second of a run of ``pipe``: over its ``run()``, and steady (from the controller's first
    handler call to its last)."""
    rate, steady, _ = pipeline_iterations(pipe)
    return rate, steady


def pipeline_iterations(pipe: pipeline.Pipeline) -> tuple[float, float, Runtime]:
    """Loop iterations per second of a run of ``pipe`` over its ``run()`` and steady, and its runtime."""
    runtime = Runtime(pipe, log=lambda line: None)
    controller = next(runner for runner in runtime.runners if runner.name == "controller")
    calls, handle, clock = [], controller.operator.on_sample, time.perf_counter

    def timed(port, sample) -> None:  # notes the first call's time and the last's
        calls.append(clock()) if not calls else None
        handle(port, sample)
        timed.last = clock()

    controller.operator.on_sample = timed
    start = clock()
    if runtime.run() != 0:
        raise RuntimeError(f"the benchmark pipeline failed: {runtime.faults}")
    wall, emitted = clock() - start, controller.stats.emitted
    return emitted / wall, emitted / (timed.last - calls[0]), runtime


def plain_halving_iterations(iterations: int) -> float:
    """The halving loop's arithmetic, 30 Hz targets held over 1 ms steps, in a plain Python loop."""
    start, state, target = time.perf_counter(), 0.0, 0.0
    for step in range(iterations):
        if step % 33 == 0:
            target = float(np.sin(step / 1000))
        command = (target - state) / 2
        state += command
    return iterations / (time.perf_counter() - start)


def halving_floor_iterations(iterations: int, hop: bool) -> float:
    """The halving loop's two handlers (test_halver, test_integrator) called in a bare Python loop, 30 Hz targets
    held over 1 ms steps. ``hop`` False: prepared samples and an emit that only keeps what it is given; True: each
    emit encodes its payload and packs a header, and each sample handed on is parsed and validated from those bytes
    into a Sample, as any hop between two operators of this Operator API must (a handler sees data and payload)."""
    scalar, handed = messages.get("Scalar"), []
    encode, read, pack, unpack = scalar.encode, scalar.read, HEADER.pack, HEADER.unpack

    def emit(port: str, data, time_ns: int | None = None) -> None:
        handed.append((pack(DATA, time_ns or 0, 0, 0), encode(data)) if hop else data)

    def received(key: str) -> Sample:
        if not hop:
            handed.pop()
            return prepared[key]
        header, payload = handed.pop()
        return Sample(key, key, unpack(header)[1], read(payload), payload)

    controller, plant = Halver(emit=emit), Integrator(emit=emit)
    controller.setup(), plant.setup()
    prepared = {key: Sample(key, key, 0, {"value": 0.0}, b"") for key in ("target", "state", "command")}
    handle_controller, handle_plant = controller.on_sample, plant.on_sample
    start = time.perf_counter()
    for step in range(iterations):
        if step % 33 == 0:
            handle_controller("target", prepared["target"])
        handle_controller("state", received("state"))
        handle_plant("command", received("command"))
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
        loops = (
            # the plain halving loop over 200 times the pipeline's steps: 10 s of them take a plain loop ~1 ms, too
            # short a time to measure on a shared machine
            ("plain halving loop", plain_halving_iterations, 200 * round(args.seconds * 1000), halving_pipeline),
            ("plain PD + mj_step loop", plain_pd_iterations, args.seconds, closed_loop_pipeline),
        )
        for plain, measure_plain, amount, make in loops:
            rate = measure_plain(amount)
            results.setdefault(plain, []).append((rate, rate))
            for floor, hop in FLOORS.items() if make is halving_pipeline else ():
                floor_rate = halving_floor_iterations(amount // 10, hop)  # 20 times the pipeline's steps
                results.setdefault(f"{LOOP_OF[plain]} floor, {floor}", []).append((floor_rate, floor_rate))
            for n, place in enumerate(PLACES):
                label = f"{LOOP_OF[plain]}, {place}"
                results.setdefault(label, []).append(iterations(make(args.seconds, f"r{index}x{n}{plain[6]}", place)))
    print(
        f"lockstep, one process, {args.seconds:g} s of event time, median of {args.rounds} rounds (a ratio: the "
        f"median of the rounds' ratios); 'one CPU': the loop's operators with cpu: 0; 'one thread': both with "
        f"thread: loop, as pipelines/closed_loop.yaml ships; 'run': over the pipeline's run(), start-up included; "
        f"'steady': from the controller's first handler call to its last"
    )
    print(f"{'':44s} {'run it/s':>10s} {'x real time':>12s} {'vs plain':>9s} {'steady it/s':>12s} {'vs plain':>9s}")
    for plain in LOOP_OF:
        print(
            f"{plain:44s} {statistics.median(rate for rate, _ in results[plain]):10,.0f} "
            f"{statistics.median(rate for rate, _ in results[plain]) / 1000:12.1f}"
        )
        floors = [f" floor, {floor}" for floor in FLOORS] if plain == "plain halving loop" else []
        for place in floors + [f", {place}" for place in PLACES]:
            runs = results[f"{LOOP_OF[plain]}{place}"]
            rate, steady = (statistics.median(run[which] for run in runs) for which in (0, 1))
            ratios = [
                statistics.median(ours[which] / base[0] for ours, base in zip(runs, results[plain])) for which in (0, 1)
            ]
            print(
                f"{LOOP_OF[plain] + place:44s} {rate:10,.0f} {rate / 1000:12.1f} {ratios[0]:9.3f} "
                f"{steady:12,.0f} {ratios[1]:9.3f}"
            )
    _, _, runtime = pipeline_iterations(closed_loop_pipeline(args.live_seconds, "live", live=True))
    loop = next(runner for runner in runtime.runners if runner.name == "controller").loop
    trips = loop.round_trips[: min(loop.answered, TIMING_WINDOW)]
    arm = next(runner for runner in runtime.runners if runner.name == "arm")
    print(
        f"wall clock, PD + MuJoCo at 1 kHz for {args.live_seconds:g} s: round trip p50 "
        f"{percentile(trips, 0.5) / 1e3:.0f} us, p99 {percentile(trips, 0.99) / 1e3:.0f} us over {loop.answered} "
        f"commands; the arm's overruns: {arm.operator.counters.get('overrun', 0)}"
    )


if __name__ == "__main__":
    main()
