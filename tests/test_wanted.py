"""An operator asks whether anyone takes an output (``Operator.wanted``), and the runtime answers for now: an operator
of the pipeline takes its key, a tap records it, or a Zenoh subscriber matches it. The arm of
pipelines/closed_loop.yaml computes its end-effector pose only then."""

import threading
from collections import Counter

import zenoh
from mcap.reader import make_reader

from conftest import closed_loop_text, load_text, subscribed_outside, wait_for
from flowcore import pipeline
from flowcore.runtime import Runtime
from flowcore.testing import OperatorHarness
from flowcore.wire import DATA, HEADER
from operators.mujoco_op import MujocoOperator


def counting_emits(runtime: Runtime, name: str) -> Counter:
    """What operator ``name`` of ``runtime`` emits from now on, counted by port."""
    operator = next(runner.operator for runner in runtime.runners if runner.name == name)
    counts, emit = Counter(), operator.emit

    def counted(port, data, time_ns=None):
        counts[port] += 1
        emit(port, data, time_ns)

    operator.emit = counted
    return counts


def closed_loop(tmp_path, namespace: str, seconds: float = 0.2, record: bool = False) -> pipeline.Pipeline:
    text = closed_loop_text(namespace, seconds)
    if record:
        text = text.replace("operators:", f"record: {{path: {tmp_path / 'loop.mcap'}}}\noperators:", 1)
    return load_text(tmp_path, text, "closed_loop.yaml")


def arm_alone(tmp_path, namespace: str, params: str, outputs: str) -> pipeline.Pipeline:
    """A pipeline of the mujoco arm alone (zeno_arm, effort control, ``params`` besides), its commands from outside
    and its ``outputs`` wired as given."""
    params = f", {params}" if params else ""
    return load_text(
        tmp_path,
        f"""
name: wanted
namespace: {namespace}
external: {{robot/command: JointState}}
operators:
  - {{name: arm, type: mujoco, params: {{robot: zeno_arm, control: effort{params}}},
     inputs: {{command: robot/command}}, outputs: {outputs}}}
""",
    )


def test_the_arm_computes_no_pose_that_nothing_takes(tmp_path, namespace):
    runtime = Runtime(closed_loop(tmp_path, namespace), log=lambda line: None)
    emits = counting_emits(runtime, "arm")
    assert runtime.run() == 0
    assert emits["state"] > 150 and emits["ee_pose"] == 0, emits


def test_a_recorded_pose_is_computed_for_every_state(tmp_path, namespace):
    runtime = Runtime(closed_loop(tmp_path, namespace, record=True), log=lambda line: None)
    emits = counting_emits(runtime, "arm")
    assert runtime.run() == 0
    with open(tmp_path / "loop.mcap", "rb") as file:
        recorded = Counter(channel.topic.rsplit("/", 1)[-1] for _, channel, _ in make_reader(file).iter_messages())
    assert emits["state"] > 150 and emits["ee_pose"] == emits["state"], emits
    assert recorded["ee_pose"] == recorded["state"] == emits["state"], recorded


def test_a_subscribed_pose_is_computed_and_heard(tmp_path, namespace):
    runtime = Runtime(closed_loop(tmp_path, namespace), log=lambda line: None)
    emits = counting_emits(runtime, "arm")
    heard = runtime.session.declare_subscriber(f"{namespace}/robot/ee_pose", zenoh.handlers.FifoChannel(10_000))
    assert wait_for(lambda: subscribed_outside(runtime, "arm", "ee_pose"), 10)
    assert runtime.run() == 0
    poses = 0
    while True:
        try:
            sample = heard.try_recv()
        except zenoh.ZError:  # all taken, and closed with the run's session
            break
        poses += HEADER.unpack(sample.attachment.to_bytes())[0] == DATA
    assert emits["state"] > 150 and emits["ee_pose"] == poses == emits["state"], (emits, poses)


def test_a_subscriber_that_comes_during_a_run_gets_the_pose_from_then_on(tmp_path, namespace):
    pipe = arm_alone(
        tmp_path,
        namespace,
        "mode: wallclock, rate_hz: 100, initial_state: true",
        "{state: robot/state, ee_pose: robot/ee_pose}",
    )
    runtime = Runtime(pipe, log=lambda line: None)
    emits = counting_emits(runtime, "arm")
    run = threading.Thread(target=runtime.run)
    run.start()
    try:
        assert wait_for(lambda: emits["state"] >= 5, 10)
        assert emits["ee_pose"] == 0  # nobody takes it yet: not computed
        heard = runtime.session.declare_subscriber(f"{namespace}/robot/ee_pose", zenoh.handlers.FifoChannel(1000))
        assert wait_for(lambda: emits["ee_pose"] >= 5, 10)  # asked at each state: computed once someone came
        poses = 0
        while (sample := heard.try_recv()) is not None:
            poses += HEADER.unpack(sample.attachment.to_bytes())[0] == DATA
    finally:
        runtime.stop()
        run.join(10)
    assert poses >= 4, (poses, emits)


def test_an_output_is_wanted_when_an_operator_of_another_group_takes_it(tmp_path, namespace):
    """(That consumer's process may not have subscribed yet: the pipeline says it takes the key.)"""
    pipe = load_text(
        tmp_path,
        f"""
name: wanted
namespace: {namespace}
operators:
  - {{name: gen, type: generator, params: {{message: Scalar, count: 3}}, outputs: {{out: x}}}}
  - {{name: double, type: map, params: {{message: Scalar, gain: 2}}, inputs: {{in: x}}, outputs: {{out: y}}}}
  - {{name: sink, type: print, group: far, inputs: {{in: y}}}}
""",
    )
    runtime = Runtime(pipe, groups=["main"], log=lambda line: None)
    try:
        operators = {runner.name: runner.operator for runner in runtime.runners}
        assert set(operators) == {"gen", "double"}
        assert operators["gen"].wanted("out")  # taken by an operator of this process
        assert operators["double"].wanted("out")  # by one of group far, not running here
    finally:
        runtime.stop()


def test_an_unwired_output_is_not_wanted_outside_the_runtime_every_output_is(tmp_path, namespace):
    pipe = arm_alone(tmp_path, namespace, "", "{state: robot/state}")
    runtime = Runtime(pipe, log=lambda line: None)
    try:
        arm = runtime.runners[0].operator
        assert not arm.wanted("ee_pose") and not arm.wanted("state")  # ee_pose not wired; nothing takes the state
        heard = runtime.session.declare_subscriber(f"{namespace}/robot/state", zenoh.handlers.FifoChannel(16))
        assert wait_for(lambda: arm.wanted("state"), 10)  # an answer is for now: a subscriber came
        heard.undeclare()
        assert wait_for(lambda: not arm.wanted("state"), 10)  # and went
        try:
            arm.wanted("pose")
        except KeyError as error:
            assert "no output port 'pose'" in str(error) and "ee_pose" in str(error)
        else:
            raise AssertionError("an unknown port is not a KeyError")
    finally:
        runtime.stop()
    harnessed = OperatorHarness(MujocoOperator, robot="zeno_arm", control="effort", initial_state=True)
    assert harnessed.operator.wanted("ee_pose")  # a harness keeps everything
    assert [emitted.port for emitted in harnessed.emitted] == ["state", "ee_pose"]
    harnessed.operator.retire()
    assert not harnessed.operator.wanted("ee_pose")  # a retired instance's emits go nowhere
