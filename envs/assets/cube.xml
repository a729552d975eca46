<!--
  Cube pick-and-place: the "faithful smaller model" of OGBench cube-single (docs/environments.md,
  "Cube"). The UR5e arm and its IK are replaced by a floating hand (x, y, z slides + yaw hinge, PD
  position servos, gravity partly compensated) with two coupled sliding fingers. The servo gains
  below and the per-direction target gains in envs/cube.py (TARGET_GAIN_PLUS / _MINUS) are fitted
  (tests/envs/test_cube.py checks them) so that one 0.05 s control step from rest reproduces the
  reference arm measured at the workspace centre (0.425, 0, 0.25), saturated action, mm per step:
             first step   steady (3rd)          first step   steady (3rd)
    +x        19.4 (19.6)  20.9 (20.9)     -x    22.6 (22.4)  24.5 (24.5)
    +y        19.0 (19.1)  21.4 (21.4)     -y    18.9 (18.7)  21.3 (21.3)
    +z        15.9 (15.1)  18.5 (18.5)     -z    18.1 (18.8)  21.0 (21.0)   (reference in brackets)
    +-z also move x by -3.9 / +4.8 mm per step (the reference arm's vertical leans toward its base)
    zero action: the hand sags 1.4 mm / step (the reference arm is not gravity compensated)
    yaw (saturated): 0.056 rad in the first step, then 0.066 rad / step (reference: the same)
    closure holding +1     0, .35, .60, .76, .85, .91, .95;  holding -1 from closed .65, .40, .24, .15
  Kept from the reference: physics options, the 4 cm cube (density 1240, friction 1 0.005 0.0001,
  solref 0.004 1, free joint), the workspace, the camera "front_pixels", floor, light and colours.

  Conventions: the hand body origin is the pinch point between the finger pads (the reference's
  "effector" / TCP); hand slide qpos are world coordinates (body pos 0 0 0). Finger slide qpos is the
  inward travel of each finger, 0 (open, 8.5 cm between pads as the Robotiq 2F-85) to 0.0425 (closed);
  closure = travel / 0.0425, so a 4 cm cube is held at closure ~0.53.
-->
<mujoco model="aniso cube (floating gripper)">
  <compiler angle="radian" autolimits="true"/>

  <!-- reference physics: 0.002 s x 25 substeps = 0.05 s control step -->
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10">
    <!-- Without warm start the solver result depends only on (qpos, qvel, ctrl): a state restored
         from a dataset row continues bit-for-bit like the recorded trajectory. Measured cost: ~20 %
         of the physics time (~0.15 ms per 25-substep step), small next to rendering. -->
    <flag warmstart="disable"/>
  </option>

  <visual>
    <headlight ambient=".3 .3 .3" diffuse=".4 .4 .4" specular=".1 .1 .1"/>
    <map znear="0.1" zfar="10"/>
    <!-- shadows off: software EGL renders ~100x faster without them -->
    <quality shadowsize="0" offsamples="0"/>
    <global offwidth="640" offheight="640"/>
  </visual>

  <asset>
    <texture name="floor" type="2d" builtin="checker" rgb1=".08 .11 .16" rgb2=".15 .18 .25"
             width="256" height="256"/>
    <!-- texuniform: 4 repeats per metre, 2x2 squares per repeat -> 12.5 cm checker squares -->
    <material name="floor" texture="floor" texrepeat="4 4" texuniform="true"/>
    <material name="cube" rgba="0.96 0.26 0.33 1"/>
    <!-- the target copy is invisible in data and at evaluation -->
    <material name="target" rgba="0.96 0.26 0.33 0"/>
    <material name="gripper" rgba="0.61 0.28 0.82 1"/>
    <!-- the reference renders its arm links nearly transparent (alpha 0.1) in pixel observations -->
    <material name="arm" rgba="0.61 0.28 0.82 0.1"/>
  </asset>

  <default>
    <default class="hand">
      <!-- PD servos, overdamped (hand + fingers 1.3 kg; damping ratios 1.5-1.7); per-axis kp / kv on
           the actuators below -->
      <position forcelimited="false"/>
    </default>
    <default class="pad">
      <geom type="box" material="gripper" friction="1 0.005 0.0001" condim="4" solref="0.004 1"/>
    </default>
  </default>

  <worldbody>
    <light name="sun" pos="0 0 2" dir="0 0 -1" directional="true" diffuse=".7 .7 .7" specular=".1 .1 .1"/>
    <camera name="front_pixels" pos="1.053 -0.014 0.639" xyaxes="0 1 0 -0.628 0.001 0.778" fovy="45"/>
    <geom name="floor" type="plane" size="3 3 0.1" material="floor"/>

    <!-- Hand. gravcomp 0.678 leaves 0.322 x 1.3 kg x g = 4.1 N of weight on the z servo: the
         reference's arm is not gravity compensated and its hand sinks 1.4 mm per step under a zero
         action (each step re-targets the current, sagged pose). A held cube (0.079 kg) adds
         0.78 N. -->
    <body name="hand" pos="0 0 0" gravcomp="0.678">
      <joint name="hand_x" type="slide" axis="1 0 0"/>
      <joint name="hand_y" type="slide" axis="0 1 0"/>
      <joint name="hand_z" type="slide" axis="0 0 1"/>
      <joint name="hand_yaw" type="hinge" axis="0 0 1"/>
      <site name="pinch" pos="0 0 0" size="0.004" rgba="1 1 1 0"/>
      <geom name="palm" type="box" pos="0 0 0.062" size="0.018 0.055 0.012" material="gripper" mass="0.5"/>
      <!-- visual stand-in for the arm's wrist links: it rises out of the view like the reference arm -->
      <geom name="wrist" type="cylinder" fromto="0 0 0.074 0 0 0.30" size="0.03" material="arm"
            contype="0" conaffinity="0" mass="0"/>
      <!-- Fingers weigh 0.4 kg each on purpose. The closing curve depends only on kp/m and kv/m (an
           overdamped 2nd-order fit to the reference curve has poles 9.9 and 155 /s); heavy fingers
           allow kp = 1224 N/m, so a grasp squeezes ~24 N at full command and ~3 N once the closure
           target is 0.06 past contact (the 2F-85 drive saturates at 5 N about as early), which keeps
           the cube through moderate gripper noise. -->
      <body name="finger_left" pos="0 0.0475 0" gravcomp="0.678">
        <!-- axis -y: positive travel closes -->
        <joint name="finger_left" type="slide" axis="0 -1 0" range="0 0.0425" damping="0"/>
        <geom name="pad_left" class="pad" pos="0 0 0.01" size="0.011 0.005 0.02" mass="0.32"/>
        <geom name="link_left" type="box" pos="0 0.002 0.042" size="0.008 0.003 0.012"
              material="gripper" mass="0.08"/>
      </body>
      <body name="finger_right" pos="0 -0.0475 0" gravcomp="0.678">
        <joint name="finger_right" type="slide" axis="0 1 0" range="0 0.0425" damping="0"/>
        <geom name="pad_right" class="pad" pos="0 0 0.01" size="0.011 0.005 0.02" mass="0.32"/>
        <geom name="link_right" type="box" pos="0 -0.002 0.042" size="0.008 0.003 0.012"
              material="gripper" mass="0.08"/>
      </body>
    </body>

    <!-- Cube: 4 cm, density 1240 -> 0.0794 kg -->
    <body name="cube" pos="0.425 0 0.02">
      <freejoint name="cube"/>
      <geom name="cube" type="box" size="0.02 0.02 0.02" density="1240" material="cube"
            friction="1 0.005 0.0001" solref="0.004 1"/>
    </body>

    <!-- Target: a non-colliding, invisible copy (mocap: moved without dynamics) -->
    <body name="target" mocap="true" pos="0.425 0 0.02">
      <geom name="target" type="box" size="0.02 0.02 0.02" material="target" contype="0" conaffinity="0"/>
    </body>
  </worldbody>

  <contact>
    <exclude body1="finger_left" body2="finger_right"/>
  </contact>

  <equality>
    <!-- the two fingers move as one (the 2F-85 linkage): right travel = left travel -->
    <joint name="finger_coupling" joint1="finger_right" joint2="finger_left" polycoef="0 1 0 0 0"
           solref="0.004 1"/>
  </equality>

  <actuator>
    <!-- kp, kv per axis (inertia 1.3 kg) set how much shorter the first step from rest is than the
         steady step (x 0.93, y 0.89, z 0.86 of it) and, with target gains ~1 (envs/cube.py), the steady
         step; fitted together to the reference's first and third steps per direction (table above) -->
    <position name="hand_x" class="hand" joint="hand_x" kp="2126" kv="180.8" ctrlrange="0.25 0.6"/>
    <position name="hand_y" class="hand" joint="hand_y" kp="1474" kv="136.3" ctrlrange="-0.35 0.35"/>
    <position name="hand_z" class="hand" joint="hand_z" kp="1167" kv="119.0" ctrlrange="0.02 0.35"/>
    <!-- kp / kv = 4.9 /s: ~22 % of the commanded 0.3 rad per step = 0.066 rad; the inertia against
         kp sets the first step from rest, 0.056 rad (the reference's) -->
    <position name="hand_yaw" joint="hand_yaw" kp="1.238" kv="0.2508" ctrlrange="-3.14159265359 3.14159265359"/>
    <position name="gripper" joint="finger_left" kp="1224" kv="131.6" ctrlrange="0 0.0425"/>
  </actuator>
</mujoco>
