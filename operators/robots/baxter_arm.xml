<!--
  Baxter-like 7-DoF arm: the left arm of Rethink Robotics' Baxter (joints s0, s1, e0, e1, w0, w1, w2), in Baxter's
  base frame.

  Source: example-robot-data 6.0.0 (PyPI), robots/baxter_description/urdf/baxter.urdf, which Pinocchio loads
  directly but MuJoCo cannot (its meshes are DAE). Taken over unchanged from that file: the joint origins
  (left_torso_arm_mount, left_s0 ... left_w2, left_hand_joint, left_gripper_base_joint, left_endpoint), the joint
  axes, position limits, velocity limits (1.5 rad/s shoulder and elbow, 4.0 rad/s wrist) and effort limits
  (50 / 15 N m), and the link inertials (mass, centre of mass, full inertia tensor). URDF rpy angles are written as
  quaternions (rpy (pi/2, 0, pi/2) = quat 0.5 0.5 0.5 0.5, (-pi/2, -pi/2, 0) = 0.5 -0.5 -0.5 -0.5); the URDF's
  rounded 1.57079632679 is taken as pi/2. Left out: the torso and the head, the 0.1 g frame links (cameras, range
  sensor, accelerometer, visual frames) and the gripper fingers; meshes are replaced by capsules; s1's gravity
  spring is not modelled, so the simulated actuators carry the whole arm (their torque range is left open).
  Sites: shoulder (s1 origin), elbow (e1 origin), wrist (w1 origin), ee (the URDF's left_gripper endpoint, the
  frame Baxter's SDK reports as the endpoint pose). The home keyframe is baxter_interface's neutral pose.

  File conventions (explicit inertials, custom numeric "velocity_limit" in rad/s, servo + damper actuators with
  gravity compensation): see kuka_lwr4.xml.
-->
<mujoco model="baxter_arm">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast">
    <flag contact="disable"/>
  </option>
  <custom>
    <numeric name="velocity_limit" data="1.5 1.5 1.5 1.5 4.0 4.0 4.0"/>
  </custom>
  <default>
    <joint armature="0.1" actuatorgravcomp="true"/>
    <geom type="capsule" rgba="0.75 0.1 0.1 1"/>
    <site size="0.01"/>
  </default>

  <worldbody>
    <!-- Pinocchio drops the placement of a jointless root body, so the root (Baxter's base frame, where the torso
         is) sits at the world origin and the arm mount is its child. -->
    <body name="base">
      <inertial pos="0 0 0" mass="0.0001" diaginertia="1e-08 1e-08 1e-08"/>
      <geom name="torso" fromto="-0.05 0 -0.4 -0.05 0 0.4" size="0.14" rgba="0.3 0.3 0.3 1"/>
    <body name="left_arm_mount" pos="0.024645 0.219645 0.118588" euler="0 0 0.7854">
      <inertial pos="0 0 0" mass="0.0001" diaginertia="1e-08 1e-08 1e-08"/>
      <body name="left_upper_shoulder" pos="0.055695 0 0.011038" gravcomp="1">
        <inertial pos="0.01783 0.00086 0.19127" mass="5.70044"
                  fullinertia="0.04709102262 0.03766976455 0.03595988478 0.00012787556 0.00614870039 0.00078086899"/>
        <joint name="left_s0" axis="0 0 1" range="-1.70167993878 1.70167993878"/>
        <geom fromto="0 0 0 0 0 0.27035" size="0.07"/>
        <body name="left_lower_shoulder" pos="0.069 0 0.27035" quat="0.7071067811865476 -0.7071067811865476 0 0" gravcomp="1">
          <inertial pos="0.06845 0.00269 -0.00529" mass="3.22698"
                    fullinertia="0.01175209419 0.0278859752 0.02078749298 -0.00030096398 0.00207675762 -0.00018821993"/>
          <joint name="left_s1" axis="0 0 1" range="-2.147 1.047"/>
          <geom fromto="0 0 0 0.102 0 0" size="0.065"/>
          <site name="shoulder"/>
          <body name="left_upper_elbow" pos="0.102 0 0" quat="0.5 0.5 0.5 0.5" gravcomp="1">
            <inertial pos="-0.00276 0.00132 0.18086" mass="4.31272"
                      fullinertia="0.02661733557 0.02844355207 0.01248008322 0.00029270634 0.00392189887 0.0010838933"/>
            <joint name="left_e0" axis="0 0 1" range="-3.05417993878 3.05417993878"/>
            <geom fromto="0 0 0 0 0 0.26242" size="0.06"/>
            <body name="left_lower_elbow" pos="0.069 0 0.26242" quat="0.5 -0.5 -0.5 -0.5" gravcomp="1">
              <inertial pos="0.02611 0.00159 -0.01117" mass="2.07206"
                        fullinertia="0.00711582686 0.01318227876 0.00926852064 0.00036036173 0.0007459496 -0.00019663418"/>
              <joint name="left_e1" axis="0 0 1" range="-0.05 2.618"/>
              <geom fromto="0 0 0 0.10359 0 0" size="0.055"/>
              <site name="elbow"/>
              <body name="left_upper_forearm" pos="0.10359 0 0" quat="0.5 0.5 0.5 0.5" gravcomp="1">
                <inertial pos="-0.00168 0.0046 0.13952" mass="2.24665"
                          fullinertia="0.01667742825 0.01675457264 0.0037463115 0.00018403705 0.00018657629 -0.00064732352"/>
                <joint name="left_w0" axis="0 0 1" range="-3.059 3.059" armature="0.05"/>
                <geom fromto="0 0 0 0.01 0 0.2707" size="0.05"/>
                <body name="left_lower_forearm" pos="0.01 0 0.2707" quat="0.5 -0.5 -0.5 -0.5" gravcomp="1">
                  <inertial pos="0.06041 0.00697 0.006" mass="1.60979"
                            fullinertia="0.00387607152 0.00700537914 0.0055275524 -0.00044384784 -0.00021115038 0.00015348067"/>
                  <joint name="left_w1" axis="0 0 1" range="-1.57079632679 2.094" armature="0.05"/>
                  <geom fromto="0 0 0 0.115975 0 0" size="0.045"/>
                  <site name="wrist"/>
                  <body name="left_wrist" pos="0.115975 0 0" quat="0.5 0.5 0.5 0.5" gravcomp="1">
                    <inertial pos="0.00198 0.00125 0.01855" mass="0.35093"
                              fullinertia="0.00025289155 0.0002688601 0.0003074118 0.00000575311 -0.00000159345 -0.00000519818"/>
                    <joint name="left_w2" axis="0 0 1" range="-3.059 3.059" armature="0.05"/>
                    <geom fromto="0 0 0 0 0 0.11355" size="0.04"/>
                    <body name="left_hand" pos="0 0 0.11355" gravcomp="1">
                      <inertial pos="0.01093 0.00042 -0.01532" mass="0.19125"
                                fullinertia="0.00017588 0.00021166377 0.00023745397 0.00000147073 0.0000243633 0.00000172689"/>
                      <!-- left_gripper_base_joint 0.025 + left_endpoint 0.1327; the site is here, not in
                           left_gripper_base, because Pinocchio 4.1 misplaces sites two jointless bodies deep -->
                      <site name="ee" pos="0 0 0.1577"/>
                      <body name="left_gripper_base" pos="0 0 0.025" gravcomp="1">
                        <inertial pos="0 0 0" quat="0 0 0.7071067811865476 0.7071067811865476" mass="0.3"
                                  diaginertia="2e-08 3e-08 2e-08"/>
                        <geom fromto="0 0 0 0 0 0.1327" size="0.02" rgba="0.3 0.3 0.3 1"/>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
    </body>
  </worldbody>

  <actuator>
    <intvelocity name="left_s0_servo" joint="left_s0" kp="30000" actrange="-1.70167993878 1.70167993878"/>
    <intvelocity name="left_s1_servo" joint="left_s1" kp="30000" actrange="-2.147 1.047"/>
    <intvelocity name="left_e0_servo" joint="left_e0" kp="15000" actrange="-3.05417993878 3.05417993878"/>
    <intvelocity name="left_e1_servo" joint="left_e1" kp="15000" actrange="-0.05 2.618"/>
    <intvelocity name="left_w0_servo" joint="left_w0" kp="6000" actrange="-3.059 3.059"/>
    <intvelocity name="left_w1_servo" joint="left_w1" kp="4500" actrange="-1.57079632679 2.094"/>
    <intvelocity name="left_w2_servo" joint="left_w2" kp="4500" actrange="-3.059 3.059"/>
    <velocity name="left_s0_damper" joint="left_s0" kv="600"/>
    <velocity name="left_s1_damper" joint="left_s1" kv="600"/>
    <velocity name="left_e0_damper" joint="left_e0" kv="300"/>
    <velocity name="left_e1_damper" joint="left_e1" kv="300"/>
    <velocity name="left_w0_damper" joint="left_w0" kv="120"/>
    <velocity name="left_w1_damper" joint="left_w1" kv="60"/>
    <velocity name="left_w2_damper" joint="left_w2" kv="60"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 -0.55 0 0.75 0 1.26 0"/>
  </keyframe>
</mujoco>
