<!--
  Two-link planar reacher: a re-statement of dm_control's suite/reacher.xml (with its common/ skybox,
  visual and materials includes inlined) so that plain mujoco reproduces dm_control's joint trajectories
  exactly under the same torques (docs/environments.md, "Reacher").

  Dynamics-relevant facts, each checked by tests/envs/test_reacher.py:
    timestep 0.02 s, Euler integrator, contacts disabled (only the wrist limit is a constraint);
    hinges about z with damping 0.01; shoulder unlimited; wrist limited to +-160 deg;
    motors gear 0.05, ctrlrange [-1, 1];
    density 1000 (MuJoCo default) -> masses arm 0.04189, hand 0.03560, finger 0.00419 kg.
  Rendering differences from dm_control, both deliberate: shadows off (software EGL renders ~100x
  faster) and the target sphere fully transparent (it is invisible in the reference data).
  The floor keeps dm_control's reflectance 0.2; ReacherEnv skips drawing the reflection unless
  reflections=True (3x cheaper, ~1.5/255 mean image difference).
-->
<mujoco model="two-link planar reacher">
  <compiler angle="degree" inertiafromgeom="true"/>

  <option timestep="0.02" integrator="Euler">
    <flag contact="disable"/>
  </option>

  <visual>
    <headlight ambient=".4 .4 .4" diffuse=".8 .8 .8" specular="0.1 0.1 0.1"/>
    <map znear=".01"/>
    <!-- dm_control uses shadowsize 2048; shadows cost ~100x on llvmpipe and the top-down view of a
         0.01 m-high arm shows almost none of them. -->
    <quality shadowsize="0" offsamples="0"/>
    <global offwidth="640" offheight="640"/>
  </visual>

  <asset>
    <texture name="skybox" type="skybox" builtin="gradient" rgb1=".4 .6 .8" rgb2="0 0 0"
             width="800" height="800" mark="random" markrgb="1 1 1"/>
    <texture name="grid" type="2d" builtin="checker" rgb1=".1 .2 .3" rgb2=".2 .3 .4"
             width="300" height="300" mark="edge" markrgb=".2 .3 .4"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true" reflectance=".2"/>
    <material name="self" rgba=".7 .5 .3 1"/>
    <material name="effector" rgba=".7 .4 .2 1"/>
    <material name="decoration" rgba=".3 .5 .7 1"/>
    <!-- alpha 0: the target is not visible in the data nor at evaluation -->
    <material name="target" rgba=".6 .3 .3 0"/>
  </asset>

  <default>
    <joint type="hinge" axis="0 0 1" damping="0.01"/>
    <motor gear=".05" ctrlrange="-1 1" ctrllimited="true"/>
  </default>

  <worldbody>
    <light name="light" pos="0 0 1"/>
    <!-- identity orientation: looks down -z; at 0.75 m with fovy 45 it sees a 0.62 m square -->
    <camera name="fixed" pos="0 0 .75" quat="1 0 0 0" fovy="45"/>

    <!-- Arena: a 0.625 x 0.625 m ground (half-size 0.3125) and four low walls at +-0.3 m -->
    <geom name="ground" type="plane" pos="0 0 0" size=".3125 .3125 10" material="grid"/>
    <geom name="wall_x" type="plane" pos="-.3 0 .02" zaxis="1 0 0" size=".02 .3 .02" material="decoration"/>
    <geom name="wall_y" type="plane" pos="0 -.3 .02" zaxis="0 1 0" size=".3 .02 .02" material="decoration"/>
    <geom name="wall_neg_x" type="plane" pos=".3 0 .02" zaxis="-1 0 0" size=".02 .3 .02" material="decoration"/>
    <geom name="wall_neg_y" type="plane" pos="0 .3 .02" zaxis="0 -1 0" size=".3 .02 .02" material="decoration"/>

    <!-- Arm -->
    <geom name="root" type="cylinder" fromto="0 0 0 0 0 0.02" size=".011" material="decoration"/>
    <body name="arm" pos="0 0 .01">
      <geom name="arm" type="capsule" fromto="0 0 0 0.12 0 0" size=".01" material="self"/>
      <joint name="shoulder"/>
      <body name="hand" pos=".12 0 0">
        <geom name="hand" type="capsule" fromto="0 0 0 0.1 0 0" size=".01" material="self"/>
        <joint name="wrist" limited="true" range="-160 160"/>
        <body name="finger" pos=".12 0 0">
          <camera name="hand" pos="0 0 .2" mode="track"/>
          <geom name="finger" type="sphere" size=".01" material="effector"/>
        </body>
      </body>
    </body>

    <!-- Target: size 0.015 as dm_control's reacher-hard sets at reset; world-fixed, no dynamics -->
    <geom name="target" pos="0 0 .01" material="target" type="sphere" size=".015"/>
  </worldbody>

  <actuator>
    <motor name="shoulder" joint="shoulder"/>
    <motor name="wrist" joint="wrist"/>
  </actuator>
</mujoco>
