"""PD joint control with gravity compensation: the controller in a closed MuJoCo loop, and the joint_pd operator."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from pydantic import ValidationError

from flowcore import pipeline, registry
from flowcore.testing import OperatorHarness
from operators.joint_pd import DEFAULT_KD, DEFAULT_KP, JointPDController, JointPDOperator, JointPDParams
from operators.joint_targets import sinusoid_targets
from operators.robots import load, names

MS = 1_000_000
SETTLED_S = 0.2
# the default gains on a kuka_lwr4 following the sinusoids of joint_targets (amplitude 0.4 rad), after SETTLED_S
MAX_ERROR_RAD = 0.015
RMS_ERROR_RAD = 0.003


def torque_driven(robot):
    """The robot's MuJoCo model with its actuators off, so only qfrc_applied drives the joints."""
    model = mujoco.MjModel.from_xml_path(str(robot.mjcf_path))
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_ACTUATION
    return model, mujoco.MjData(model)


def track(controller: JointPDController, duration_s: float = 3.0, amplitude: float = 0.4):
    """Close the loop at the model's timestep, one control update per step; return times, errors, clipped steps."""
    model, data = torque_driven(controller.robot)
    times = np.arange(round(duration_s / model.opt.timestep)) * model.opt.timestep
    positions, velocities = sinusoid_targets(controller.robot, times, amplitude=amplitude)
    data.qpos[:] = positions[0]
    mujoco.mj_forward(model, data)
    errors = np.empty_like(positions)
    clipped = []
    for index, (position, velocity) in enumerate(zip(positions, velocities)):
        errors[index] = position - data.qpos
        controller.set_target(position, velocity)
        before = controller.counts["clipped_effort"]
        data.qfrc_applied[:] = controller.effort(data.qpos, data.qvel)
        if controller.counts["clipped_effort"] != before:
            clipped.append(times[index])
        mujoco.mj_step(model, data)
    return times, errors, clipped


def test_with_actuation_disabled_the_mjcf_gravity_compensation_is_off_too():
    """The MJCF routes gravcomp through the actuators (actuatorgravcomp): disabling them drops it, the arm falls."""
    robot = load("kuka_lwr4")
    model, data = torque_driven(robot)
    assert model.jnt_actgravcomp.all() and (model.body_gravcomp[1:] == 1).all()
    data.qpos[:] = robot.home
    for _ in range(300):
        mujoco.mj_step(model, data)
    assert not data.qfrc_actuator.any()
    assert np.abs(data.qpos - robot.home).max() > 0.3


def test_default_gains_track_the_joint_targets_of_a_kuka_lwr4():
    controller = JointPDController("kuka_lwr4")
    assert controller.kp.tolist() == [DEFAULT_KP] * 7 and controller.kd.tolist() == [DEFAULT_KD] * 7
    times, errors, clipped = track(controller)
    settled = np.abs(errors[times >= SETTLED_S])
    assert settled.max() < MAX_ERROR_RAD
    assert np.sqrt(np.mean(settled**2)) < RMS_ERROR_RAD
    assert clipped == []  # the default gains stay inside the torque limits, the start included


def test_without_gravity_compensation_the_arm_sags_below_the_targets():
    times, errors, _ = track(JointPDController("kuka_lwr4", gravity_compensation=False))
    settled = np.abs(errors[times >= SETTLED_S])
    assert settled.max() > MAX_ERROR_RAD  # so the tolerance above holds only with g(q)


def test_holds_still_at_home_with_exact_gravity():
    controller = JointPDController("kuka_lwr4")
    home = controller.robot.home
    controller.set_target(home)
    model, data = torque_driven(controller.robot)
    data.qpos[:] = home
    worst = 0.0
    for _ in range(2000):
        data.qfrc_applied[:] = controller.effort(data.qpos, data.qvel)
        mujoco.mj_step(model, data)
        worst = max(worst, float(np.abs(data.qpos - home).max()))
    assert worst < 1e-9
    assert controller.counts["clipped_effort"] == 0


def test_a_constant_target_is_reached_and_held():
    """Takegaki-Arimoto: for a constant target the arm comes to rest there, with no steady-state error."""
    controller = JointPDController("kuka_lwr4")
    home = controller.robot.home
    target = home + np.array([0.1, -0.1, 0.1, 0.1, -0.1, 0.1, 0.1])
    controller.set_target(target)
    model, data = torque_driven(controller.robot)
    data.qpos[:] = home
    for _ in range(3000):
        data.qfrc_applied[:] = controller.effort(data.qpos, data.qvel)
        mujoco.mj_step(model, data)
    assert np.abs(data.qpos - target).max() < 1e-4
    assert np.abs(data.qvel).max() < 1e-3


def test_the_pd_terms_and_the_clipping_to_the_mjcf_torque_limits():
    controller = JointPDController("kuka_lwr4", kp=[10.0] * 7, kd=2.0, gravity_compensation=False)
    zero = np.zeros(7)
    controller.set_target(np.full(7, 0.1), np.full(7, 1.0))
    assert np.allclose(controller.effort(zero, zero), 10.0 * 0.1 + 2.0 * 1.0)
    controller.set_target(np.full(7, 100.0))
    assert controller.effort(zero, zero).tolist() == [176.0, 176.0, 100.0, 100.0, 100.0, 38.0, 38.0]
    assert controller.counts["clipped_effort"] == 1


@pytest.mark.parametrize("name", names())
def test_the_torque_limits_are_those_mujoco_reads_from_the_mjcf(name):
    robot = load(name)
    model = mujoco.MjModel.from_xml_path(str(robot.mjcf_path))
    expected = np.where(model.jnt_actfrclimited, model.jnt_actfrcrange[:, 1], np.inf)
    assert (model.jnt_actfrcrange[:, 0] == -model.jnt_actfrcrange[:, 1]).all()
    assert JointPDController(robot).effort_limit.tolist() == expected.tolist()


def test_the_controller_refuses_what_does_not_fit_with_clear_errors():
    controller = JointPDController("kuka_lwr4")
    with pytest.raises(RuntimeError, match="set_target"):
        controller.effort(np.zeros(7), np.zeros(7))
    with pytest.raises(ValueError, match="needs 7 values"):
        controller.set_target(np.zeros(6))
    with pytest.raises(ValueError, match="NaN"):
        controller.set_target(np.full(7, np.nan))
    controller.set_target(np.zeros(7))
    with pytest.raises(ValueError, match="NaN"):
        controller.effort(np.zeros(7), np.full(7, np.inf))
    for gain in ([1.0] * 3, -1.0, "stiff", [1.0] * 6 + [np.nan]):
        with pytest.raises(ValueError, match=r"kp must be one number >= 0 \(N m/rad\) or 7 of them"):
            JointPDController("kuka_lwr4", kp=gain)


@pytest.mark.parametrize(
    "kd, says",
    [
        (
            [1.0, 2.0],
            "kd has 2 values; it takes one number >= 0 (N m s/rad) for every joint, or a list of one per "
            "joint (7 for kuka_lwr4: a1, a2, a3, a4, a5, a6, a7)",
        ),
        (-3.0, "kd is -3.0; it takes one number >= 0"),
        ("soft", "kd is 'soft'; it takes one number >= 0"),
        (True, "kd is True"),
    ],
)
def test_the_params_refuse_gains_that_do_not_fit_the_robot(kd, says):
    with pytest.raises(ValidationError) as error:
        JointPDParams(robot="kuka_lwr4", kd=kd)
    assert says in str(error.value)


def test_the_params_take_one_gain_or_one_per_joint():
    params = JointPDParams(robot="zeno_arm", kp=[1, 2, 3, 4], kd=5)
    assert params.kp == [1.0, 2.0, 3.0, 4.0] and params.kd == 5.0
    assert JointPDParams().kp == DEFAULT_KP and JointPDParams().kd == DEFAULT_KD
    with pytest.raises(ValidationError, match="kp has 7 values"):
        JointPDParams(robot="zeno_arm", kp=[1.0] * 7)


# --- the operator ---------------------------------------------------------------------------------------------------


def operator(**params) -> tuple[OperatorHarness, list]:
    op = OperatorHarness(JointPDOperator, **params)
    return op, op.emitted


def feed(op: OperatorHarness, port: str, time_ns: int, data: dict) -> None:
    op.feed(port, data, time_ns, as_is=True)  # as it is: some are malformed on purpose, for the operator's guard


HOME = load("kuka_lwr4").home.tolist()
STILL = {"name": list(load("kuka_lwr4").joint_names), "position": HOME, "velocity": [0.0] * 7}


def test_one_command_per_state_with_the_latest_target_held():
    op, out = operator(hold="position")
    target = [h + 0.01 for h in HOME]
    feed(op, "target", 0, {"position": target, "velocity": [0.1] * 7})
    assert out == []  # a target alone emits nothing
    for t_ms in range(5):
        feed(op, "state", t_ms * MS, STILL)
    feed(op, "target", 5 * MS, {"position": HOME})
    feed(op, "state", 6 * MS, STILL)
    assert [port for port, _, _ in out] == ["command"] * 6
    assert [time_ns for _, _, time_ns in out] == [0, MS, 2 * MS, 3 * MS, 4 * MS, 6 * MS]  # each state's own
    first, last = out[0].data, out[-1].data
    assert first["name"] == list(op.operator.controller.joint_names)
    assert first["position"].tolist() == target and first["velocity"].tolist() == [0.1] * 7
    expected = op.operator.controller.robot.gravity(np.array(HOME)) + DEFAULT_KP * 0.01 + DEFAULT_KD * 0.1
    assert np.allclose(first["effort"], expected)
    assert last["position"].tolist() == HOME and last["velocity"].tolist() == [0.0] * 7
    assert np.allclose(last["effort"], op.operator.controller.robot.gravity(np.array(HOME)))
    assert not op.counters


@pytest.mark.parametrize("hold, moved", [("velocity", 0.1 * 0.004), ("position", 0.0)])
def test_the_held_target_moves_on_with_its_velocity_unless_the_hold_is_position(hold, moved):
    op, out = operator(hold=hold)
    feed(op, "target", 2 * MS, {"position": HOME, "velocity": [0.1] * 7})
    feed(op, "state", 6 * MS, STILL)  # 4 ms after the target
    assert np.allclose(out[0].data["position"], np.array(HOME) + moved, rtol=0, atol=1e-15)
    assert out[0].data["velocity"].tolist() == [0.1] * 7


def test_a_state_before_any_target_is_answered_when_the_first_target_comes():
    op, out = operator()
    moved = dict(STILL, position=[h + 0.005 for h in HOME])
    feed(op, "state", 0, STILL)
    feed(op, "state", 1 * MS, moved)  # replaces the unanswered one
    assert out == []
    feed(op, "target", 2 * MS, {"position": HOME})
    assert len(out) == 1
    assert np.allclose(out[0].data["effort"], op.operator.controller.effort(moved["position"], moved["velocity"]))
    feed(op, "target", 3 * MS, {"position": HOME})
    assert len(out) == 1  # answered once only
    assert op.counters == {"dropped_before_target": 1, "waited_for_target": 1}


def test_a_state_that_no_target_ever_came_for_is_counted_at_the_end():
    op, out = operator()
    feed(op, "state", 0, STILL)
    op.end()
    assert out == [] and op.counters == {"dropped_before_target": 1}


def test_names_in_any_order():
    op, out = operator()
    order = [6, 0, 5, 1, 4, 2, 3]
    names = [STILL["name"][k] for k in order]
    target = [h + 0.01 * k for k, h in enumerate(HOME)]
    feed(op, "target", 0, {"name": names, "position": [target[k] for k in order], "velocity": []})
    feed(op, "state", 0, {"name": names, "position": [HOME[k] for k in order], "velocity": [0.0] * 7})
    reference = JointPDController("kuka_lwr4")
    reference.set_target(target)
    assert out[0].data["position"].tolist() == target
    assert np.allclose(out[0].data["effort"], reference.effort(HOME, np.zeros(7)))


@pytest.mark.parametrize(
    "port, data, counter",
    [
        ("target", {"position": HOME[:6]}, "refused_malformed"),
        ("target", {"position": HOME, "velocity": [0.0] * 6}, "refused_malformed"),
        ("target", {"name": ["x"] * 7, "position": HOME}, "refused_malformed"),
        ("target", {"name": STILL["name"][:6] + ["a1"], "position": HOME}, "refused_malformed"),
        ("target", {"velocity": [0.0] * 7}, "refused_malformed"),
        ("target", {"position": [float("nan")] + HOME[1:]}, "refused_nan"),
        ("target", {"position": HOME, "velocity": [float("inf")] * 7}, "refused_nan"),
        ("state", {"position": HOME}, "refused_malformed"),
        ("state", {"position": HOME, "velocity": []}, "refused_malformed"),
        ("state", {"position": HOME + [0.0], "velocity": [0.0] * 8}, "refused_malformed"),
        ("state", {"name": ["b1"] + STILL["name"][1:], "position": HOME, "velocity": [0.0] * 7}, "refused_malformed"),
        ("state", {"position": HOME, "velocity": [float("nan")] * 7}, "refused_nan"),
    ],
)
def test_what_does_not_fit_the_robot_is_counted_and_not_used(port, data, counter):
    op, out = operator()
    feed(op, "target", 0, {"position": HOME})
    feed(op, port, 1 * MS, data)
    feed(op, "state", 2 * MS, STILL)
    assert op.counters == {counter: 1}
    assert len(out) == 1  # only the good state is answered, under the good target
    assert out[0].data["position"].tolist() == HOME
    assert np.allclose(out[0].data["effort"], op.operator.controller.robot.gravity(np.array(HOME)))


def test_clipped_commands_are_counted():
    op, out = operator()
    feed(op, "target", 0, {"position": [h + 1.0 for h in HOME]})
    feed(op, "state", 0, STILL)
    feed(op, "state", 1 * MS, STILL)
    assert op.counters == {"clipped_effort": 2}
    assert np.abs(out[0].data["effort"]).tolist() == op.operator.controller.effort_limit.tolist()


def test_joint_pd_is_a_registered_operator_type():
    assert registry.resolve("joint_pd") is JointPDOperator
    assert list(JointPDOperator.inputs) == ["target", "state"]  # a target at the time of a state is taken first
    spec = pipeline.loads(
        "name: pd\n"
        "external: {arm/state: JointState}\n"
        "operators:\n"
        "  - {name: targets, type: joint_targets, outputs: {out: arm/target}}\n"
        "  - {name: pd, type: joint_pd, params: {kp: [1, 2, 3, 4, 5, 6, 7]},\n"
        "     inputs: {target: arm/target, state: arm/state}, outputs: {command: arm/command}}\n"
    )
    assert [node.params.kp for node in spec.nodes if node.cls is JointPDOperator] == [
        [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]
    ]
