<!--
  KUKA LWR4+ (7-DoF SRS arm), zero configuration upright.

  Kinematics: base-shoulder 0.3105 m, shoulder-elbow 0.40 m, elbow-wrist 0.39 m, wrist-flange 0.078 m, joint axes
  z, -y, z, y, z, -y, z, position limits +-170/120/170/120/170/120/170 deg, velocity limits 110/110/128/128/204/184/184
  deg/s and torque limits 176/176/100/100/100/38/38 N m, as in the public kuka-lwr description. Masses and inertias
  are approximate (about 15 kg of moving links, capsule-shaped); they are not identified parameters.
  Sites: shoulder (A2), elbow (A4), wrist (A6) and ee (flange centre) are the points of the swivel-angle geometry.

  One file for both Pinocchio (pin.buildModelFromMJCF) and MuJoCo: every body has an explicit inertial, because
  Pinocchio does not derive masses from geoms. Velocity limits (rad/s, joint order) are in the custom numeric
  "velocity_limit" because Pinocchio reads MJCF velocity limits as infinite and MuJoCo has no field for them.
  Actuation (MuJoCo only): per joint an integrated-velocity servo (its set-point is the commanded position and moves
  with the commanded velocity between commands), a velocity damper toward the commanded velocity, and gravity
  compensation routed through the actuators.
-->
<mujoco model="kuka_lwr4">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast">
    <flag contact="disable"/>
  </option>
  <custom>
    <numeric name="velocity_limit" data="1.9198621771937625 1.9198621771937625 2.234021442552742 2.234021442552742 3.5604716740684323 3.2114058236695664 3.2114058236695664"/>
  </custom>
  <default>
    <joint armature="0.1" actuatorgravcomp="true"/>
    <geom type="capsule" rgba="1 0.45 0 1"/>
    <site size="0.01"/>
  </default>

  <worldbody>
    <geom name="link0" fromto="0 0 0 0 0 0.11" size="0.07" rgba="0.5 0.5 0.5 1"/>
    <body name="link1" pos="0 0 0.11" gravcomp="1">
      <inertial pos="0 -0.03 0.12" mass="2.7" diaginertia="0.0120 0.0114 0.0049"/>
      <!-- +-170 deg -->
      <joint name="a1" axis="0 0 1" range="-2.9670597283903604 2.9670597283903604" actuatorfrcrange="-176 176"/>
      <geom fromto="0 0 0 0 0 0.2005" size="0.06"/>
      <body name="link2" pos="0 0 0.2005" gravcomp="1">
        <inertial pos="0 0.03 0.08" mass="2.7" diaginertia="0.0120 0.0114 0.0049"/>
        <!-- +-120 deg -->
        <joint name="a2" axis="0 -1 0" range="-2.0943951023931953 2.0943951023931953" actuatorfrcrange="-176 176"/>
        <geom fromto="0 0 0 0 0 0.2" size="0.06"/>
        <site name="shoulder"/>
        <body name="link3" pos="0 0 0.2" gravcomp="1">
          <inertial pos="0 0.03 0.13" mass="2.7" diaginertia="0.0120 0.0114 0.0049"/>
          <joint name="a3" axis="0 0 1" range="-2.9670597283903604 2.9670597283903604" actuatorfrcrange="-100 100"/>
          <geom fromto="0 0 0 0 0 0.2" size="0.06"/>
          <body name="link4" pos="0 0 0.2" gravcomp="1">
            <inertial pos="0 -0.03 0.07" mass="2.7" diaginertia="0.0120 0.0114 0.0049"/>
            <joint name="a4" axis="0 1 0" range="-2.0943951023931953 2.0943951023931953" actuatorfrcrange="-100 100"/>
            <geom fromto="0 0 0 0 0 0.2" size="0.055"/>
            <site name="elbow"/>
            <body name="link5" pos="0 0 0.2" gravcomp="1">
              <inertial pos="0 0.02 0.12" mass="1.7" diaginertia="0.0070 0.0065 0.0030"/>
              <joint name="a5" axis="0 0 1" range="-2.9670597283903604 2.9670597283903604" actuatorfrcrange="-100 100"/>
              <geom fromto="0 0 0 0 0 0.19" size="0.05"/>
              <body name="link6" pos="0 0 0.19" gravcomp="1">
                <inertial pos="0 0.01 0.0" mass="1.6" diaginertia="0.0030 0.0028 0.0025"/>
                <joint name="a6" axis="0 -1 0" range="-2.0943951023931953 2.0943951023931953" armature="0.05" actuatorfrcrange="-38 38"/>
                <geom fromto="0 -0.05 0 0 0.05 0" size="0.05"/>
                <site name="wrist"/>
                <body name="link7" gravcomp="1">
                  <inertial pos="0 0 0.06" mass="0.3" diaginertia="0.0003 0.0003 0.0002"/>
                  <joint name="a7" axis="0 0 1" range="-2.9670597283903604 2.9670597283903604" armature="0.05" actuatorfrcrange="-38 38"/>
                  <geom fromto="0 0 0 0 0 0.068" size="0.04" rgba="0.3 0.3 0.3 1"/>
                  <site name="ee" pos="0 0 0.078"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <intvelocity name="a1_servo" joint="a1" kp="10000" actrange="-2.9670597283903604 2.9670597283903604"/>
    <intvelocity name="a2_servo" joint="a2" kp="10000" actrange="-2.0943951023931953 2.0943951023931953"/>
    <intvelocity name="a3_servo" joint="a3" kp="5000" actrange="-2.9670597283903604 2.9670597283903604"/>
    <intvelocity name="a4_servo" joint="a4" kp="5000" actrange="-2.0943951023931953 2.0943951023931953"/>
    <intvelocity name="a5_servo" joint="a5" kp="2000" actrange="-2.9670597283903604 2.9670597283903604"/>
    <intvelocity name="a6_servo" joint="a6" kp="2000" actrange="-2.0943951023931953 2.0943951023931953"/>
    <intvelocity name="a7_servo" joint="a7" kp="2000" actrange="-2.9670597283903604 2.9670597283903604"/>
    <velocity name="a1_damper" joint="a1" kv="200"/>
    <velocity name="a2_damper" joint="a2" kv="200"/>
    <velocity name="a3_damper" joint="a3" kv="100"/>
    <velocity name="a4_damper" joint="a4" kv="100"/>
    <velocity name="a5_damper" joint="a5" kv="40"/>
    <velocity name="a6_damper" joint="a6" kv="20"/>
    <velocity name="a7_damper" joint="a7" kv="20"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 0.5 0 -1.2 0 0.8 0"/>
  </keyframe>
</mujoco>
