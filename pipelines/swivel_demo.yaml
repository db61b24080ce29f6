# A human demonstration replayed onto a robot: the swivel recording's arm (the human-arm model of Su et al.,
# "An Incremental Learning Framework for Human-like Redundancy Optimization of Anthropomorphic Manipulators";
# train trajectory) drives a KUKA LWR4+ in MuJoCo, joint for joint. Leaves out/swivel_demo.mcap and
# out/swivel_demo.rrd (the skeleton, the robot in 3-D, the swivel angle and joint plots): `rerun out/swivel_demo.rrd`.
name: swivel_demo
description: replayed human arm -> joint retargeting -> simulated KUKA LWR4+, recorded and shown in Rerun
record: {path: out/swivel_demo.mcap}
rerun:
  robots: {robot/state: kuka_lwr4}
operators:
  - name: demonstration
    type: replay
    params: {path: recordings/swivel.mcap, keys: [swivel/train/joints, swivel/train/arm, swivel/train/swivel_angle], rate: max}
  - name: retarget
    type: joint_map
    params:
      targets: [a1, a2, a3, a4, a5, a6, a7]
      sources: [shoulder_abduction, shoulder_flexion, shoulder_rotation, elbow_flexion, forearm_rotation, wrist_flexion, wrist_deviation]
      scale: [1, 1, 1, 1, 1, 1, 1]
    inputs: {in: swivel/train/joints}
    outputs: {out: robot/command}
  - name: arm
    type: mujoco
    params: {robot: kuka_lwr4, rate_hz: 30}
    inputs: {command: robot/command}
    outputs: {state: robot/state, ee_pose: robot/ee_pose}
