<!--
  TEST COPY of envs_xml/pendulum.xml with a 9 x 9 landscape grid (fast end-to-end tests).
  empbench pendulum: the inverted pendulum of Salge et al. (2013) and Zhao, Tiomkin & Abbeel (2019).

  Physics (gym convention): theta = 0 is upright, a point mass of 1 kg on a massless rod of length 1 m,
  g = 10 m/s^2, no damping, max torque 2 N m (ctrlrange +-1, gear 2), control dt 0.1 s (10 physics steps of
  0.01 s, semi-implicit Euler: mjd_transitionFD refuses RK4 and the analytic estimator needs it).
  Horizon k = 5 (0.5 s), as in Tiomkin's analytic pendulum and the follow-up's code.

  Channel (empbench:* custom fields): state = (theta, theta_dot), normalised as (theta/pi wrapped, theta_dot/8);
  final-state noise sigma = 0.05 in that normalised space; Gaussian power P = k*nu/3 = 5/3, the mean power of
  actions uniform on [-1, 1]^(k*nu); landscape grid theta in [-pi, pi] x theta_dot in [-8, 8], 21 x 21.

  Rendering for learning: orthographic side camera, thick dark rod and a red bob on a light background that fill
  most of the 64x64 frame; shadows and multisampling off (quality shadowsize=0 offsamples=0) for ~100x faster
  software rendering.
-->
<mujoco model="empbench_pendulum_small_grid">
  <compiler angle="radian"/>
  <option timestep="0.01" gravity="0 0 -10" integrator="Euler"/>
  <visual>
    <quality shadowsize="0" offsamples="0"/>
    <headlight ambient="0.7 0.7 0.7" diffuse="0.3 0.3 0.3" specular="0 0 0"/>
    <global offwidth="64" offheight="64"/>
  </visual>
  <default>
    <geom contype="0" conaffinity="0"/>
  </default>
  <worldbody>
    <!-- plain light background plate behind the pendulum -->
    <geom name="backdrop" type="box" pos="0 0.6 0" size="2 0.01 2" rgba="0.92 0.92 0.88 1"/>
    <camera name="side" mode="fixed" pos="0 -3 0" xyaxes="1 0 0 0 0 1" projection="orthographic" fovy="2.5"/>
    <body name="pole" pos="0 0 0">
      <!-- a point mass of 1 at length 1: inertia about the hinge is exactly m l^2 = 1 -->
      <inertial pos="0 0 1" mass="1" diaginertia="1e-9 1e-9 1e-9"/>
      <joint name="hinge" type="hinge" axis="0 -1 0" damping="0"/>
      <geom name="rod" type="capsule" fromto="0 0 0 0 0 1" size="0.09" rgba="0.12 0.12 0.15 1"/>
      <geom name="bob" type="sphere" pos="0 0 1" size="0.2" rgba="0.85 0.1 0.1 1"/>
    </body>
    <geom name="pivot" type="sphere" pos="0 -0.1 0" size="0.07" rgba="0.4 0.4 0.4 1"/>
  </worldbody>
  <actuator>
    <motor name="torque" joint="hinge" gear="2" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
  <custom>
    <numeric name="empbench:control_dt" data="0.1"/>
    <numeric name="empbench:horizon" data="5"/>
    <numeric name="empbench:action_low" data="-1"/>
    <numeric name="empbench:action_high" data="1"/>
    <numeric name="empbench:noise_std" data="0.05"/>
    <numeric name="empbench:power" data="1.6666666666666667"/>
    <text name="empbench:state" data="hinge.pos hinge.vel"/>
    <numeric name="empbench:state_scale" data="3.141592653589793 8"/>
    <numeric name="empbench:state_wrap" data="1 0"/>
    <numeric name="empbench:grid_low" data="-3.141592653589793 -8"/>
    <numeric name="empbench:grid_high" data="3.141592653589793 8"/>
    <numeric name="empbench:grid_shape" data="9 9"/>
    <text name="empbench:grid_mask" data="none"/>
    <numeric name="empbench:reset_low" data="-3.141592653589793 -8"/>
    <numeric name="empbench:reset_high" data="3.141592653589793 8"/>
    <numeric name="empbench:start" data="3.141592653589793 0"/>
    <numeric name="empbench:episode_steps" data="200"/>
    <numeric name="empbench:frames" data="2"/>
    <text name="empbench:camera" data="side"/>
    <numeric name="empbench:region:upright_rest" data="-0.4 -1 0.4 1"/>
    <numeric name="empbench:region:hanging_rest" data="2.74 -1 3.15 1"/>
  </custom>
</mujoco>
