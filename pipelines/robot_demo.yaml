# A KUKA LWR4+ in MuJoCo following smooth joint targets, in lockstep: the same run gives the same recording.
# Change `robot` (both operators) to kuka_iiwa14, baxter_arm or zeno_arm for the other arms.
name: robot_demo
description: joint targets -> simulated arm -> measured joint state and end-effector pose, recorded and viewable
namespace: robot_demo
record: {path: out/robot_demo.mcap}
rerun: {robots: {robot/state: kuka_lwr4}}   # out/robot_demo.rrd beside the recording: `rerun out/robot_demo.rrd`
operators:
  - name: targets
    type: joint_targets
    params: {robot: kuka_lwr4, rate_hz: 100, duration_s: 10, amplitude: 0.4}
    outputs: {out: robot/command}
  - name: arm
    type: mujoco
    params: {robot: kuka_lwr4, rate_hz: 100}
    inputs: {command: robot/command}
    outputs: {state: robot/state, ee_pose: robot/ee_pose}
