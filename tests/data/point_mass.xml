<!-- A free point mass in 2-D pushed by two motors: linear dynamics, so the k-step channel is linear and its
     capacity has a closed form (tests/test_analytic.py). Semi-implicit Euler, no gravity, no contacts. -->
<mujoco model="point_mass">
  <option timestep="0.05" gravity="0 0 0" integrator="Euler"/>
  <worldbody>
    <body name="mass">
      <joint name="x" type="slide" axis="1 0 0"/>
      <joint name="y" type="slide" axis="0 1 0"/>
      <geom type="sphere" size="0.1" mass="2" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <actuator>
    <motor joint="x" gear="1" ctrllimited="true" ctrlrange="-1 1"/>
    <motor joint="y" gear="3" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
  <custom>
    <numeric name="empbench:control_dt" data="0.1"/>
    <numeric name="empbench:horizon" data="3"/>
    <numeric name="empbench:action_low" data="-1 -1"/>
    <numeric name="empbench:action_high" data="1 1"/>
    <numeric name="empbench:noise_std" data="0.02"/>
    <numeric name="empbench:power" data="2"/>
    <text name="empbench:state" data="x.pos y.pos x.vel y.vel"/>
    <numeric name="empbench:state_scale" data="1 1 2 2"/>
    <numeric name="empbench:state_wrap" data="0 0 0 0"/>
    <numeric name="empbench:grid_low" data="-1 -1 -1 0"/>
    <numeric name="empbench:grid_high" data="1 1 1 0"/>
    <numeric name="empbench:grid_shape" data="5 4 3 1"/>
    <text name="empbench:grid_mask" data="none"/>
    <numeric name="empbench:reset_low" data="-1 -1 -1 -1"/>
    <numeric name="empbench:reset_high" data="1 1 1 1"/>
    <numeric name="empbench:start" data="0 0 0 0"/>
    <numeric name="empbench:episode_steps" data="50"/>
  </custom>
</mujoco>
