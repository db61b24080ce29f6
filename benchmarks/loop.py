"""Closed loops in flowcore next to the same loop in a plain Python loop, in the same run; the live round trip.

    python -m benchmarks.loop [--seconds 10] [--live-seconds 5] [--rounds 3]

Lockstep (rate max), one process:

- the two-operator loop of the tests (a controller that halves the error, a plant that integrates; Scalars), its
  iterations per second against the same two steps of arithmetic in a plain Python loop;
- pipelines/closed_loop.yaml (a PD + gravity controller, ``joint_pd``, answering every 1 ms state of a
  torque-driven KUKA LWR4+, ``mujoco``), against :class:`~operators.joint_pd.JointPDController` and
  :class:`~operators.mujoco_sim.ArmSimulator` (one ``mj_step`` a command) called in a plain Python loop: the ratio
  is what the engine costs a loop iteration, and iterations per second / 1000 is how much faster than real time the
  1 kHz loop runs (target: at least 5x);
- each loop's floor: its two operators' handlers called in a bare Python loop, in no engine at all, once with an
  emit that only keeps what it is given (the operators' own cost: the halving loop's handlers given prepared
  samples, the PD loop's the Sample of what was emitted), once with what a hop on this Operator API must do besides
  (each emit encodes its payload and packs a header; each sample is parsed and validated from those bytes into a
  Sample): what bounds the pipeline's rows.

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
FLOORS = {"handlers alone": False, "handlers + a hop's bytes": True}  # a loop's floor rows: hop or not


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


def hop_bytes(type_name: str):
    """What any hop between two operators of this Operator API must do to a sample of ``type_name`` besides the
    handlers (a handler sees data and payload), in no engine at all: the emit's side (data, event time -> header,
    payload: the payload encoded, a header packed) and the consumer's (key, header, payload -> the Sample, parsed and
    validated from those bytes)."""
    message_type = messages.get(type_name)
    encode, read, pack, unpack = message_type.encode, message_type.read, HEADER.pack, HEADER.unpack

    def sent(data, time_ns: int) -> tuple[bytes, bytes]:
        return pack(DATA, time_ns, 0, 0), encode(data)

    def taken(key: str, header: bytes, payload: bytes) -> Sample:
        return Sample(key, key, unpack(header)[1], read(payload), payload)

    return sent, taken


def halving_floor_iterations(iterations: int, hop: bool) -> float:
    """The halving loop's two handlers (test_halver, test_integrator) called in a bare Python loop, 30 Hz targets
    held over 1 ms steps. ``hop`` False: prepared samples and an emit that only keeps what it is given; True: each
    sample handed on goes through :func:`hop_bytes`."""
    handed, (sent, taken) = [], hop_bytes("Scalar")

    def emit(port: str, data, time_ns: int | None = None) -> None:
        handed.append(sent(data, time_ns or 0) if hop else data)

    def received(key: str) -> Sample:
        if not hop:
            handed.pop()
            return prepared[key]
        return taken(key, *handed.pop())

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


def pd_floor_iterations(seconds: float, hop: bool) -> float:
    """pipelines/closed_loop.yaml's two operators (``joint_pd``, ``mujoco``: the PD + gravity controller and the
    torque-driven arm, their adapters and all) called in a bare Python loop on the plain loop's targets: each state
    the arm emits handed to the controller, each command to the arm, the target given every 1/30 s, no one taking the
    arm's pose (as in the pipeline). ``hop`` False: a handler is given a Sample of the data as it was emitted; True:
    each sample goes through :func:`hop_bytes`."""
    handed, (sent, taken), now = [], hop_bytes("JointState"), [0]

    def emit(port: str, data, time_ns: int | None = None) -> None:
        time_ns = now[0] if time_ns is None else time_ns
        handed.append(sent(data, time_ns) if hop else (time_ns, data))

    def take(key: str, given: tuple) -> Sample:
        return taken(key, *given) if hop else Sample(key, key, *given, b"")

    nodes = {node.name: node for node in closed_loop_pipeline(seconds, "floor").nodes}  # the shipped parameters
    controller = nodes["controller"].cls(nodes["controller"].params, emit=emit)
    arm = nodes["arm"].cls(nodes["arm"].params, emit=emit, wanted=lambda port: port == "state")
    controller.setup(), arm.setup()  # the arm's setup emits its initial state
    steps, every = round(seconds * 1000), round(1000 / 30)
    positions, velocities = sinusoid_targets(arm.sim.robot, np.arange(0, steps, every) / 1000, amplitude=0.4)
    targets = [  # each at the event time of the step it is given at
        sent(target, index * every * 1_000_000) if hop else (index * every * 1_000_000, target)
        for index, target in enumerate(
            {"name": controller.joint_names, "position": p, "velocity": v} for p, v in zip(positions, velocities)
        )
    ]
    start = time.perf_counter()
    for step in range(steps):
        state = take("state", handed.pop())
        now[0] = state.time_ns
        if step % every == 0:
            controller.on_sample("target", take("target", targets[step // every]))
        controller.on_sample("state", state)
        arm.on_sample("command", take("command", handed.pop()))
    rate = steps / (time.perf_counter() - start)
    if arm.steps != steps or controller.counters or arm.counters:  # each command answered, nothing refused
        raise RuntimeError(
            f"the PD floor's loop went wrong: {arm.steps} steps of {steps}, {controller.counters}, {arm.counters}"
        )
    return rate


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
            # (its floor over 20 times the pipeline's steps)
            ("plain halving loop", plain_halving_iterations, 200 * round(args.seconds * 1000), halving_pipeline),
            ("plain PD + mj_step loop", plain_pd_iterations, args.seconds, closed_loop_pipeline),
        )
        for plain, measure_plain, amount, make in loops:
            rate = measure_plain(amount)
            results.setdefault(plain, []).append((rate, rate))
            for floor, hop in FLOORS.items():
                floor_rate = (
                    halving_floor_iterations(amount // 10, hop)
                    if make is halving_pipeline
                    else pd_floor_iterations(amount, hop)
                )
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
    print(f"{'':50s} {'run it/s':>10s} {'x real time':>12s} {'vs plain':>9s} {'steady it/s':>12s} {'vs plain':>9s}")
    for plain in LOOP_OF:
        print(
            f"{plain:50s} {statistics.median(rate for rate, _ in results[plain]):10,.0f} "
            f"{statistics.median(rate for rate, _ in results[plain]) / 1000:12.1f}"
        )
        for place in [f" floor, {floor}" for floor in FLOORS] + [f", {place}" for place in PLACES]:
            runs = results[f"{LOOP_OF[plain]}{place}"]
            rate, steady = (statistics.median(run[which] for run in runs) for which in (0, 1))
            ratios = [
                statistics.median(ours[which] / base[0] for ours, base in zip(runs, results[plain])) for which in (0, 1)
            ]
            print(
                f"{LOOP_OF[plain] + place:50s} {rate:10,.0f} {rate / 1000:12.1f} {ratios[0]:9.3f} "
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
