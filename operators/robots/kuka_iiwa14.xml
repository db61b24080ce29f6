<!--
  KUKA LBR iiwa 14 R820 (7-DoF SRS arm), zero configuration upright: the kuka_lwr4 arm with iiwa 14 dimensions.

  Kinematics: base-shoulder 0.36 m, shoulder-elbow 0.42 m, elbow-wrist 0.40 m, wrist-flange 0.126 m, joint axes
  z, -y, z, y, z, -y, z (as kuka_lwr4), position limits +-170/120/170/120/170/120/175 deg, velocity limits
  85/85/100/75/130/135/135 deg/s and torque limits 320/320/176/176/110/40/40 N m from KUKA's data sheet. Link masses
  (5.76/6.35/3.5/3.5/3.5/1.8/1.2 kg) and inertias are approximate public values, not identified parameters.
  Sites: shoulder (A2), elbow (A4), wrist (A6) and ee (flange centre).

  File conventions (explicit inertials, custom numeric "velocity_limit" in rad/s, servo + damper actuators with
  gravity compensation): see kuka_lwr4.xml.
-->
<mujoco model="kuka_iiwa14">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast">
    <flag contact="disable"/>
  </option>
  <custom>
    <numeric name="velocity_limit" data="1.4835298641951802 1.4835298641951802 1.7453292519943295 1.3089969389957472 2.2689280275926285 2.356194490192345 2.356194490192345"/>
  </custom>
  <default>
    <joint armature="0.2" actuatorgravcomp="true"/>
    <geom type="capsule" rgba="1 0.45 0 1"/>
    <site size="0.01"/>
  </default>

  <worldbody>
    <geom name="link0" fromto="0 0 0 0 0 0.1575" size="0.08" rgba="0.5 0.5 0.5 1"/>
    <body name="link1" pos="0 0 0.1575" gravcomp="1">
      <inertial pos="0 -0.03 0.12" mass="5.76" diaginertia="0.0333 0.033 0.0123"/>
      <!-- +-170 deg -->
      <joint name="a1" axis="0 0 1" range="-2.9670597283903604 2.9670597283903604" actuatorfrcrange="-320 320"/>
      <geom fromto="0 0 0 0 0 0.2025" size="0.07"/>
      <body name="link2" pos="0 0 0.2025" gravcomp="1">
        <inertial pos="0 0.04 0.06" mass="6.35" diaginertia="0.0305 0.0304 0.011"/>
        <!-- +-120 deg -->
        <joint name="a2" axis="0 -1 0" range="-2.0943951023931953 2.0943951023931953" actuatorfrcrange="-320 320"/>
        <geom fromto="0 0 0 0 0 0.2045" size="0.07"/>
        <site name="shoulder"/>
        <body name="link3" pos="0 0 0.2045" gravcomp="1">
          <inertial pos="0 0.03 0.13" mass="3.5" diaginertia="0.025 0.0238 0.0076"/>
          <joint name="a3" axis="0 0 1" range="-2.9670597283903604 2.9670597283903604" actuatorfrcrange="-176 176"/>
          <geom fromto="0 0 0 0 0 0.2155" size="0.065"/>
          <body name="link4" pos="0 0 0.2155" gravcomp="1">
            <inertial pos="0 -0.034 0.067" mass="3.5" diaginertia="0.017 0.0164 0.006"/>
            <joint name="a4" axis="0 1 0" range="-2.0943951023931953 2.0943951023931953" actuatorfrcrange="-176 176"/>
            <geom fromto="0 0 0 0 0 0.1845" size="0.06"/>
            <site name="elbow"/>
            <body name="link5" pos="0 0 0.1845" gravcomp="1">
              <inertial pos="0 0.021 0.076" mass="3.5" diaginertia="0.01 0.0087 0.00449"/>
              <joint name="a5" axis="0 0 1" range="-2.9670597283903604 2.9670597283903604" actuatorfrcrange="-110 110"/>
              <geom fromto="0 0 0 0 0 0.2155" size="0.055"/>
              <body name="link6" pos="0 0 0.2155" gravcomp="1">
                <inertial pos="0 0.0006 0.0004" mass="1.8" diaginertia="0.0049 0.0047 0.0036"/>
                <joint name="a6" axis="0 -1 0" range="-2.0943951023931953 2.0943951023931953" armature="0.1" actuatorfrcrange="-40 40"/>
                <geom fromto="0 -0.06 0 0 0.06 0" size="0.055"/>
                <site name="wrist"/>
                <body name="link7" pos="0 0 0.081" gravcomp="1">
                  <inertial pos="0 0 0.02" mass="1.2" diaginertia="0.001 0.001 0.001"/>
                  <!-- +-175 deg -->
                  <joint name="a7" axis="0 0 1" range="-3.0543261909900767 3.0543261909900767" armature="0.1" actuatorfrcrange="-40 40"/>
                  <geom fromto="0 0 -0.03 0 0 0.035" size="0.045" rgba="0.3 0.3 0.3 1"/>
                  <site name="ee" pos="0 0 0.045"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <intvelocity name="a1_servo" joint="a1" kp="20000" actrange="-2.9670597283903604 2.9670597283903604"/>
    <intvelocity name="a2_servo" joint="a2" kp="20000" actrange="-2.0943951023931953 2.0943951023931953"/>
    <intvelocity name="a3_servo" joint="a3" kp="10000" actrange="-2.9670597283903604 2.9670597283903604"/>
    <intvelocity name="a4_servo" joint="a4" kp="10000" actrange="-2.0943951023931953 2.0943951023931953"/>
    <intvelocity name="a5_servo" joint="a5" kp="4000" actrange="-2.9670597283903604 2.9670597283903604"/>
    <intvelocity name="a6_servo" joint="a6" kp="3000" actrange="-2.0943951023931953 2.0943951023931953"/>
    <intvelocity name="a7_servo" joint="a7" kp="3000" actrange="-3.0543261909900767 3.0543261909900767"/>
    <velocity name="a1_damper" joint="a1" kv="400"/>
    <velocity name="a2_damper" joint="a2" kv="400"/>
    <velocity name="a3_damper" joint="a3" kv="200"/>
    <velocity name="a4_damper" joint="a4" kv="200"/>
    <velocity name="a5_damper" joint="a5" kv="80"/>
    <velocity name="a6_damper" joint="a6" kv="40"/>
    <velocity name="a7_damper" joint="a7" kv="40"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 0.5 0 -1.2 0 0.8 0"/>
  </keyframe>
</mujoco>
