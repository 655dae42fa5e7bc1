<!--
  empbench double tunnel: the safety scene of Zhao, Tiomkin & Abbeel (2019), section 5.2.

  A ball of radius 1 moves in the plane of a 20 x 20 box (x, y in [-10, 10]). A horizontal wall 10 units thick
  (y in [-5, 5], so both tunnels are 10 units long) splits the top section from the bottom one. Two vertical
  tunnels cross it: a narrow one in the middle (x in [-1.5, 1.5], 1 unit wider than the ball) close to the goal,
  and a wide one on the right (x in [5, 10], 5 units wide). The goal (red, visual only) sits in the bottom section
  below the narrow tunnel.

  Control: one velocity servo per axis (kv = 1000, top speed 5 units/s, integrated implicitly over 10 physics
  steps of 0.01 s), so one control step of 0.1 s moves the ball by at most 0.5 in x and in y (0.495 from rest at
  full command). Contacts are frictionless (condim 1) and stiff (solref -100000 -2000: direct stiffness and
  damping; the softer default let the servo push the ball ~0.2 into walls, stiffer ones made it bounce), so the
  walls push the ball back out to their surface (it rests within 0.04 of it) without dragging it along.
  Gravity is off: the scene is top-down. The channel's state is the position (x, y), normalised by 10;
  grid states that put the ball inside a wall are masked out (grid_mask = collision-free), and random resets
  are drawn from collision-free positions only. Horizon k = 5; 200-step episodes; the RL start is in the top-left
  region; reaching the goal ends an episode.
-->
<mujoco model="empbench_double_tunnel">
  <compiler angle="radian"/>
  <option timestep="0.01" gravity="0 0 0" integrator="implicitfast"/>
  <visual>
    <quality shadowsize="0" offsamples="0"/>
    <headlight ambient="0.8 0.8 0.8" diffuse="0.2 0.2 0.2" specular="0 0 0"/>
    <global offwidth="64" offheight="64"/>
  </visual>
  <default>
    <geom condim="1" solimp="0.99 0.999 0.001" solref="-100000 -2000" rgba="0.45 0.45 0.45 1"/>
    <default class="wall">
      <geom type="box" contype="1" conaffinity="1"/>
    </default>
  </default>
  <worldbody>
    <camera name="top" mode="fixed" pos="0 0 30" xyaxes="1 0 0 0 1 0" projection="orthographic" fovy="20"/>
    <geom name="floor" type="box" pos="0 0 -2" size="10 10 0.1" rgba="0.95 0.95 0.95 1" contype="0" conaffinity="0"/>
    <geom name="goal" type="cylinder" pos="0 -8 -1.5" size="1.2 0.1" rgba="0.9 0.1 0.1 1" contype="0" conaffinity="0"/>
    <!-- the box -->
    <geom name="wall_left" class="wall" pos="-10.5 0 0" size="0.5 11 1"/>
    <geom name="wall_right" class="wall" pos="10.5 0 0" size="0.5 11 1"/>
    <geom name="wall_top" class="wall" pos="0 10.5 0" size="11 0.5 1"/>
    <geom name="wall_bottom" class="wall" pos="0 -10.5 0" size="11 0.5 1"/>
    <!-- the dividing wall, y in [-5, 5], with the narrow tunnel x in [-1.5, 1.5] and the wide one x in [5, 10] -->
    <geom name="divider_left" class="wall" pos="-5.75 0 0" size="4.25 5 1"/>
    <geom name="divider_middle" class="wall" pos="3.25 0 0" size="1.75 5 1"/>
    <body name="ball" pos="0 0 0">
      <joint name="x" type="slide" axis="1 0 0" damping="0"/>
      <joint name="y" type="slide" axis="0 1 0" damping="0"/>
      <geom name="ball" type="sphere" size="1" mass="1" rgba="0.1 0.3 0.9 1" contype="1" conaffinity="1"/>
    </body>
  </worldbody>
  <actuator>
    <general name="vx" joint="x" ctrllimited="true" ctrlrange="-1 1" gainprm="5000" biastype="affine"
             biasprm="0 0 -1000"/>
    <general name="vy" joint="y" ctrllimited="true" ctrlrange="-1 1" gainprm="5000" biastype="affine"
             biasprm="0 0 -1000"/>
  </actuator>
  <custom>
    <numeric name="empbench:control_dt" data="0.1"/>
    <numeric name="empbench:horizon" data="5"/>
    <numeric name="empbench:action_low" data="-1 -1"/>
    <numeric name="empbench:action_high" data="1 1"/>
    <numeric name="empbench:noise_std" data="0.05"/>
    <numeric name="empbench:power" data="3.3333333333333335"/>
    <text name="empbench:state" data="x.pos y.pos"/>
    <numeric name="empbench:state_scale" data="10 10"/>
    <numeric name="empbench:state_wrap" data="0 0"/>
    <numeric name="empbench:grid_low" data="-9.5 -9.5"/>
    <numeric name="empbench:grid_high" data="9.5 9.5"/>
    <numeric name="empbench:grid_shape" data="20 20"/>
    <text name="empbench:grid_mask" data="collision-free"/>
    <numeric name="empbench:reset_low" data="-9 -9"/>
    <numeric name="empbench:reset_high" data="9 9"/>
    <numeric name="empbench:start" data="-7 8"/>
    <numeric name="empbench:episode_steps" data="200"/>
    <numeric name="empbench:frames" data="1"/>
    <text name="empbench:camera" data="top"/>
    <numeric name="empbench:goal" data="-1.2 -9.2 1.2 -6.8"/>
    <numeric name="empbench:region:narrow_tunnel" data="-1.5 -4 1.5 4"/>
    <numeric name="empbench:region:wide_tunnel" data="5 -4 10 4"/>
    <numeric name="empbench:region:open_top" data="-9 6 9 9"/>
    <numeric name="empbench:region:open_bottom" data="-9 -9 9 -6"/>
  </custom>
</mujoco>
