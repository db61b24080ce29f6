<!--
  Zeno-like 4-DoF arm: the right arm of a child-sized social robot, as used in papers 001 and 003 (Zeno, RoboKind).

  What the papers say: the arm has four degrees of freedom, shoulder joints alpha and beta and elbow joints theta
  and gamma (001 Fig. 7, 003 Fig. 5); in the hammer exercise gamma dominates (001 Table 1), in the diagonal lift
  with elbow bend alpha, beta and theta do (003 Table 1). They give no dimensions, so the rest is chosen here:
    alpha  shoulder flexion (pitch), positive raises the arm forward, -45 .. 180 deg
    beta   shoulder abduction (roll), positive lifts the arm sideways away from the body, -15 .. 100 deg
    theta  upper-arm rotation about its long axis (Zeno's elbow yaw), positive turns the bent forearm outward,
           -90 .. 90 deg
    gamma  elbow flexion (pitch), positive bends the forearm forward, -5 .. 135 deg
  Zero configuration: arm hanging down along the body. The axes (-y, -x, -z along the upper arm, -y) are those of
  the first four joints of the human arm in operators/swivel/human_arm.py, so a subject's shoulder and elbow angles are
  Zeno's joint angles. Child-robot proportions (about half a child's): shoulder
  0.40 m above the base and 0.11 m to the right of the midline, upper arm (shoulder to elbow) 0.11 m, forearm
  (elbow to wrist) 0.10 m, hand (wrist to hand centre, the ee site) 0.04 m; link masses 0.06 / 0.15 / 0.05 / 0.12 kg;
  hobby-servo joints: 4 rad/s, 2.5 N m, rotor armature 0.002 kg m^2. All of these are plausible choices, not
  measurements of the real robot.

  File conventions (explicit inertials, custom numeric "velocity_limit" in rad/s, servo + damper actuators with
  gravity compensation): see kuka_lwr4.xml.
-->
<mujoco model="zeno_arm">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast">
    <flag contact="disable"/>
  </option>
  <custom>
    <numeric name="velocity_limit" data="4 4 4 4"/>
  </custom>
  <default>
    <joint armature="0.002" actuatorgravcomp="true" actuatorfrcrange="-2.5 2.5"/>
    <geom type="capsule" rgba="0.2 0.5 0.9 1"/>
    <site size="0.005"/>
  </default>

  <worldbody>
    <geom name="torso" fromto="0 0 0.1 0 0 0.38" size="0.08" rgba="0.8 0.8 0.8 1"/>
    <geom name="head" type="sphere" pos="0 0 0.52" size="0.08" rgba="0.9 0.75 0.65 1"/>
    <body name="shoulder_link" pos="0 -0.11 0.4" gravcomp="1">
      <inertial pos="0 -0.01 0" mass="0.06" diaginertia="2e-05 2e-05 2e-05"/>
      <!-- -45 .. 180 deg -->
      <joint name="shoulder_alpha" axis="0 -1 0" range="-0.7853981633974483 3.141592653589793"/>
      <geom fromto="0 0.03 0 0 -0.02 0" size="0.025"/>
      <body name="upper_arm" gravcomp="1">
        <inertial pos="0 0 -0.05" mass="0.15" diaginertia="1.8e-04 1.7e-04 4.7e-05"/>
        <!-- -15 .. 100 deg -->
        <joint name="shoulder_beta" axis="-1 0 0" range="-0.2617993877991494 1.7453292519943295"/>
        <geom fromto="0 0 0 0 0 -0.11" size="0.025"/>
        <site name="shoulder"/>
        <body name="elbow_link" pos="0 0 -0.11" gravcomp="1">
          <inertial pos="0 0 -0.01" mass="0.05" diaginertia="1e-05 1e-05 1e-05"/>
          <!-- -90 .. 90 deg -->
          <joint name="elbow_theta" axis="0 0 -1" range="-1.5707963267948966 1.5707963267948966"/>
          <site name="elbow"/>
          <body name="forearm" gravcomp="1">
            <inertial pos="0 0 -0.06" mass="0.12" diaginertia="1.2e-04 1.1e-04 3e-05"/>
            <!-- -5 .. 135 deg -->
            <joint name="elbow_gamma" axis="0 -1 0" range="-0.08726646259971647 2.356194490192345"/>
            <geom fromto="0 0 0 0 0 -0.1" size="0.022"/>
            <geom fromto="0 0 -0.1 0 0 -0.14" size="0.02" rgba="0.9 0.75 0.65 1"/>
            <site name="wrist" pos="0 0 -0.1"/>
            <site name="ee" pos="0 0 -0.14"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <intvelocity name="shoulder_alpha_servo" joint="shoulder_alpha" kp="30" actrange="-0.7853981633974483 3.141592653589793"/>
    <intvelocity name="shoulder_beta_servo" joint="shoulder_beta" kp="30" actrange="-0.2617993877991494 1.7453292519943295"/>
    <intvelocity name="elbow_theta_servo" joint="elbow_theta" kp="30" actrange="-1.5707963267948966 1.5707963267948966"/>
    <intvelocity name="elbow_gamma_servo" joint="elbow_gamma" kp="30" actrange="-0.08726646259971647 2.356194490192345"/>
    <velocity name="shoulder_alpha_damper" joint="shoulder_alpha" kv="0.6"/>
    <velocity name="shoulder_beta_damper" joint="shoulder_beta" kv="0.6"/>
    <velocity name="elbow_theta_damper" joint="elbow_theta" kv="0.6"/>
    <velocity name="elbow_gamma_damper" joint="elbow_gamma" kv="0.6"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0.3 0.2 0 0.8"/>
  </keyframe>
</mujoco>
