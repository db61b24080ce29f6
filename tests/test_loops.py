"""Loops of keys closed by feedback inputs: validated, run deterministically at rate max, ended cleanly, in one
process and across groups."""

from __future__ import annotations

import threading
import time

import numpy as np
import orjson
import pytest

from conftest import closed_loop_text, load_text, meeting_at, run, run_groups, run_within, wait_for
from flowcore.pipeline import PipelineError
from flowcore.recording import read
from flowcore.runtime import Runtime, watchdog
from operators.joint_targets import sinusoid_targets
from operators.robots import load

MS = 1_000_000


def loop_text(
    namespace: str,
    targets: int,
    record: str = "",
    plant: str = "",
    groups: tuple[str, str] = ("main", "main"),
    rate_hz: float = 100.0,
    zenoh: str = "",
) -> str:
    """A source of ``targets`` Scalar targets at ``rate_hz``, a controller that halves the error and a plant that
    integrates (1 ms a step), the plant's state fed back to the controller; ``zenoh``: its zenoh: line, if any."""
    return f"""
name: halving
namespace: {namespace}
{record}
{zenoh}
operators:
  - {{name: targets, type: generator, group: {groups[0]}, params: {{message: Scalar, count: {targets}, rate_hz: {rate_hz}}},
     outputs: {{out: target}}}}
  - name: controller
    type: test_halver
    group: {groups[0]}
    inputs: {{target: target, state: {{key: state, feedback: true}}}}
    outputs: {{command: command}}
  - {{name: plant, type: test_integrator, group: {groups[1]}, params: {{{plant}}}, inputs: {{command: command}},
     outputs: {{state: state}}}}
"""


def closed_form(
    targets: list[tuple[int, float]], step_ns: int = MS
) -> tuple[list[tuple[int, float]], list[tuple[int, float]]]:
    """The commands and states of the halving loop, worked out by hand: at each step k the controller sees the
    state x_k and the latest target r (a target at the same time comes first), commands u_k = (r - x_k) / 2, and the
    plant answers x_{k+1} = x_k + u_k one step later; the loop runs until the last target's time."""
    commands, states, x, index, end = [], [(0, 0.0)], 0.0, 0, targets[-1][0]
    for time_ns in range(0, end + 1, step_ns):
        while index + 1 < len(targets) and targets[index + 1][0] <= time_ns:
            index += 1
        u = (targets[index][1] - x) / 2
        commands.append((time_ns, u))
        x += u
        states.append((time_ns + step_ns, x))
    return commands, states


def by_key(path) -> dict[str, list[tuple[bytes, int, int]]]:
    """What a recording holds, channel by channel: payload, log time and sequence number, in order."""
    channels: dict[str, list] = {}
    for message in read(path):
        channels.setdefault(message.key.rsplit("/", 1)[-1], []).append(
            (message.payload, message.time_ns, message.sequence)
        )
    return channels


def values(channel: list[tuple[bytes, int, int]]) -> list[tuple[int, float]]:
    """The channel's (event time, value) of Scalars."""
    return [(time_ns, orjson.loads(payload)["value"]) for payload, time_ns, _ in channel]


def runner(runtime: Runtime, name: str):
    """The runtime's runner of the operator ``name``."""
    return next(runner for runner in runtime.runners if runner.name == name)


def failed(tmp_path, namespace: str, plant: str) -> tuple[Runtime, str]:
    """The halving loop with the plant's parameters ``plant``, run to the failure it must end in, and what it said."""
    lines: list[str] = []
    runtime = Runtime(load_text(tmp_path, loop_text(namespace, 5, plant=plant)), log=lines.append)
    assert run_within(runtime, 30, f"a loop whose plant has {plant} hung") == 1
    return runtime, "\n".join(lines)


# --- validation --------------------------------------------------------------------------------------------------


def test_a_feedback_input_makes_the_loop_valid_and_marks_who_is_on_it(tmp_path, namespace):
    pipe = load_text(tmp_path, loop_text(namespace, 3))
    nodes = {node.name: node for node in pipe.nodes}
    assert nodes["controller"].feedback == {"state"} and nodes["controller"].loop_outputs == {"command"}
    assert [nodes[name].in_loop for name in ("targets", "controller", "plant")] == [False, True, True]


@pytest.mark.parametrize(
    "edit, messages",
    [
        (
            lambda text: text.replace("state: {key: state, feedback: true}", "state: state"),
            [
                "operators form a loop with no feedback input: controller -> plant -> controller (plant.command takes command, "
                "controller.state takes state); mark the input that closes it, the one that takes what the loop's outputs "
                "caused (a measured state): 'inputs: {state: {key: state, feedback: true}}'"
            ],
        ),
        (
            lambda text: text.replace("target: target, state", "target: {key: target, feedback: true}, state"),
            [
                "operator 'controller': every input is feedback; an operator ends when its other inputs end, so at least one "
                "must not be feedback",
                "operator 'controller' input 'target' is feedback but closes no loop: nothing it emits comes back on key",
                "operator 'controller': its feedback inputs come from plant, targets; an operator's feedback inputs come from "
                "one producer",
            ],
        ),
        (
            lambda text: text.replace("feedback: true", "feedbak: true"),
            ["unknown field 'feedbak'; did you mean 'feedback'?"],
        ),
    ],
    ids=["no feedback input", "feedback that closes no loop", "misspelt"],
)
def test_loops_that_cannot_run_are_refused_with_their_line_and_the_fix(tmp_path, namespace, edit, messages):
    with pytest.raises(PipelineError) as refused:
        load_text(tmp_path, edit(loop_text(namespace, 3)))
    found = [str(problem) for problem in refused.value.problems]
    assert len(found) == len(messages) and all(any(message in line for line in found) for message in messages), found
    assert all(line.startswith(f"{tmp_path / 'p.yaml'}:") and line.split(":")[1].isdigit() for line in found), found


def test_a_loop_still_shows_every_other_problem_at_once(tmp_path, namespace):
    text = (
        loop_text(namespace, 3)
        .replace("state: {key: state, feedback: true}", "state: state")
        .replace("type: generator", "type: generatr")
    )
    with pytest.raises(PipelineError) as refused:
        load_text(tmp_path, text)
    found = [str(problem) for problem in refused.value.problems]
    assert len(found) == 2 and "unknown operator type 'generatr'" in found[0], found
    assert "operators form a loop with no feedback input: controller -> plant -> controller" in found[1], found


def test_the_input_a_refused_loop_should_mark_is_the_controllers_whatever_the_order_of_the_operators(
    tmp_path, namespace
):
    text = loop_text(namespace, 3).replace("state: {key: state, feedback: true}", "state: state")
    first, plant = text.index("  - {name: targets"), text.index("  - {name: plant")
    text = text[:first] + text[plant:] + text[first:plant]  # the plant first of all
    with pytest.raises(PipelineError) as refused:
        load_text(tmp_path, text)
    assert "'inputs: {state: {key: state, feedback: true}}'" in str(refused.value)


# --- running -----------------------------------------------------------------------------------------------------


def test_the_halving_loop_gives_exactly_the_closed_form_trajectory_and_ends_with_its_source(tmp_path, namespace):
    out = tmp_path / "loop.mcap"
    pipe = load_text(tmp_path, loop_text(namespace, 20, record=f"record: {{path: '{out}'}}"))
    code, ops, runtime = run(pipe)
    assert code == 0
    recorded = by_key(out)
    commands, states = closed_form(values(recorded["target"]))
    assert values(recorded["command"]) == commands
    assert values(recorded["state"]) == states
    controller = runner(runtime, "controller")
    loop = controller.loop
    assert (loop.after_end, loop.early_feedback, loop.late_emits) == (1, 0, 0)  # the last state came after the end
    assert loop.answered == len(commands)
    assert controller.stats.received == 20 + len(states) and controller.stats.emitted == len(commands)
    summary = runtime.summary()
    assert "loop at 'controller': round trip p50" in summary and f"over {len(commands)} outputs answered" in summary
    assert "1 feedback sample after the end of the other inputs, dropped" in summary


def test_a_loop_driven_by_10k_targets_gives_the_same_recording_on_every_run_in_one_process_or_two(tmp_path, namespace):
    recordings = []
    for attempt, groups in enumerate((("main", "main"), ("main", "main"), ("main", "plant"), ("main", "plant"))):
        out = tmp_path / f"run{attempt}.mcap"
        pipe = load_text(
            tmp_path,
            loop_text(
                f"{namespace}x{attempt}", 10_000, record=f"record: {{path: '{out}'}}", groups=groups, rate_hz=1000.0
            ),
            name=f"p{attempt}.yaml",
        )
        runtimes = [Runtime(pipe, groups=[group], log=lambda line: None) for group in sorted(set(groups))]
        hung = f"a group of the loop did not end (groups {groups})"
        assert run_groups(*runtimes, seconds=120, hung=hung) == [0] * len(runtimes)
        recordings.append(by_key(out))
    assert recordings[1] == recordings[0], "two runs in one process differ"
    assert recordings[2] == recordings[3] == recordings[0], "split over two groups, the loop recorded otherwise"
    assert [len(recordings[0][key]) for key in ("target", "command", "state")] == [10_000, 10_000, 10_001]
    commands, states = closed_form(values(recordings[0]["target"]))
    assert values(recordings[0]["command"]) == commands and values(recordings[0]["state"]) == states


def test_a_plant_that_answers_at_the_commands_own_time_is_refused_and_the_run_says_why(tmp_path, namespace):
    runtime, said = failed(tmp_path, namespace, "step_ns: 0")
    assert runner(runtime, "controller").loop.early_feedback == 1
    assert "feedback input 'state' key" in said
    assert "no later than the oldest output still waiting for its answer (event time 0)" in said
    assert "each waits on the next, so none can go on. A loop must always have a sample on its way" in said


def test_a_loop_whose_plant_says_nothing_first_fails_saying_it_needs_an_initial_sample(tmp_path, namespace):
    _, said = failed(tmp_path, namespace, "emit_first: false")
    assert "'controller' waits for feedback input 'state'" in said and "initial_state: true" in said


def test_an_emit_earlier_than_the_sample_handled_is_refused_in_a_loop(tmp_path, namespace):
    runtime, said = failed(tmp_path, namespace, "step_ns: -1000000")
    assert runner(runtime, "plant").loop.late_emits >= 1
    assert "output 'state': an emit at event time -1000000, earlier than the sample it handles (event time 0)" in said


def test_ctrl_c_stops_a_live_loop_within_2_s(tmp_path, namespace):
    pipe = load_text(
        tmp_path, loop_text(namespace, 100_000).replace("rate_hz: 100.0", "rate_hz: 100.0, realtime: true")
    )
    runtime = Runtime(pipe, log=lambda line: None)
    thread = threading.Thread(target=runtime.run)
    thread.start()
    try:
        controller = runner(runtime, "controller")
        assert wait_for(lambda: controller.loop.answered >= 20, 20), "the live loop did not go round"
    finally:
        stopped = time.monotonic()
        runtime.stop()
        thread.join(5)
    assert not thread.is_alive() and time.monotonic() - stopped < 2.0


def test_the_pd_loop_through_the_real_mujoco_operator_at_1_khz_ends_and_holds_the_arm_on_its_targets(
    tmp_path, namespace
):
    """pipelines/closed_loop.yaml for 2 s: 30 Hz targets, a PD + gravity controller answering every 1 ms state of a
    torque-driven KUKA LWR4+. Once the start has settled (0.2 s) every joint stays within 0.015 rad of the smooth
    targets (the controller's own tests measure 0.006)."""
    out = tmp_path / "closed_loop.mcap"
    text = f"record: {{path: '{out}'}}\n" + closed_loop_text(namespace, 2)
    code, _, runtime = run(load_text(tmp_path, text))
    assert code == 0
    arm = runner(runtime, "arm")
    controller = runner(runtime, "controller")
    assert controller.stats.emitted == arm.stats.received == 1967  # a command a millisecond up to the last target
    assert arm.stats.emitted == 2 * 1968 and controller.loop.after_end == 1 and not arm.operator.counters
    states = [(m.time_ns, orjson.loads(m.payload)["position"]) for m in read(out) if m.key.endswith("/state")]
    times = np.array([t for t, _ in states])
    assert times.tolist() == [k * MS for k in range(1968)]
    targets, _ = sinusoid_targets(load("kuka_lwr4"), times / 1e9, 0.4)
    error = np.abs(np.array([position for _, position in states]) - targets)[times >= 200 * MS]
    assert error.max() < 0.015, f"the arm strayed {error.max():.4f} rad from its targets"


def test_the_same_loop_runs_live_on_the_wall_clock_and_the_summary_shows_its_round_trip(tmp_path, namespace):
    """pipelines/closed_loop.yaml with the arm in wallclock mode, the targets paced in real time and the controller
    taking its inputs as they arrive: it ends with its targets (not waiting for the commands still on their way
    round), and the commands came back."""
    text = closed_loop_text(namespace, 0.5, live=True)
    runtime = Runtime(load_text(tmp_path, text), log=lambda line: None)
    assert run_within(runtime, 30, "the live loop did not end with its targets") == 0
    controller = runner(runtime, "controller")
    assert controller.stats.emitted > 100 and controller.loop.answered > controller.stats.emitted // 2
    assert "loop at 'controller': round trip p50" in runtime.summary()


def test_a_plant_whose_group_starts_first_keeps_its_initial_state_for_the_controller_that_starts_later(
    tmp_path, namespace, router
):
    """What setup emits (the initial state) goes out only once every group is subscribed: sent before the
    controller's group was there, it would be lost, and the loop would never start."""
    pipe = load_text(tmp_path, loop_text(namespace, 20, groups=("main", "plant"), zenoh=meeting_at(router)))
    plant = Runtime(pipe, groups=["plant"], log=lambda line: None)
    codes: dict[str, int] = {}
    first = threading.Thread(target=lambda: codes.__setitem__("plant", plant.run()))
    first.start()
    try:
        assert wait_for(lambda: plant.runners[0].ready.is_set(), 20), "the plant's group did not set up"
        controller = Runtime(pipe, groups=["main"], log=lambda line: None)
        codes["main"] = run_within(controller, 60, "the controller's group never got the plant's initial state")
        first.join(30)
    finally:
        plant.stop()
    assert codes == {"plant": 0, "main": 0}
    assert runner(controller, "controller").stats.emitted == 191


def test_split_over_groups_a_loop_with_nothing_on_its_way_says_so_instead_of_waiting_silently(
    tmp_path, namespace, monkeypatch, router
):
    monkeypatch.setattr(watchdog, "STALL_NOTICE_S", 0.5)
    pipe = load_text(
        tmp_path, loop_text(namespace, 5, plant="emit_first: false", groups=("main", "plant"), zenoh=meeting_at(router))
    )
    lines: list[str] = []
    controller = Runtime(pipe, groups=["main"], log=lines.append)
    plant = Runtime(pipe, groups=["plant"], log=lambda line: None)
    threads = [threading.Thread(target=runtime.run) for runtime in (controller, plant)]
    for thread in threads:
        thread.start()
    try:
        assert wait_for(lambda: any("waited" in line for line in lines), 30), lines
    finally:
        controller.stop()
        plant.stop()
        for thread in threads:
            thread.join(10)
    said = next(line for line in lines if "waited" in line)
    assert "for feedback input 'state'" in said and "its first sample (the operator has sent nothing yet)" in said
    assert "in group plant" in said and "initial_state: true" in said
