<!-- A slide-joint ball beside a wall whose contact is absurdly stiff (solref -1e14): states that touch the wall
     within the horizon produce huge accelerations, MuJoCo warns "simulation is unstable" and silently resets
     the state. States far from the wall are ordinary. Used to test that such samples are detected and dropped. -->
<mujoco model="unstable_wall">
  <option timestep="0.01" gravity="0 0 0" integrator="Euler"/>
  <worldbody>
    <geom name="wall" type="box" pos="1.2 0 0" size="0.1 1 1" solref="-1e14 0"/>
    <body name="ball">
      <joint name="x" type="slide" axis="1 0 0"/>
      <geom type="sphere" size="0.1" mass="1" solref="-1e14 0"/>
    </body>
  </worldbody>
  <actuator>
    <motor joint="x" gear="1" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
  <custom>
    <numeric name="empbench:control_dt" data="0.05"/>
    <numeric name="empbench:horizon" data="2"/>
    <numeric name="empbench:action_low" data="-1"/>
    <numeric name="empbench:action_high" data="1"/>
    <numeric name="empbench:noise_std" data="0.05"/>
    <numeric name="empbench:power" data="2"/>
    <text name="empbench:state" data="x.pos x.vel"/>
    <numeric name="empbench:state_scale" data="1 1"/>
    <numeric name="empbench:state_wrap" data="0 0"/>
    <numeric name="empbench:grid_low" data="-1 -1"/>
    <numeric name="empbench:grid_high" data="1.1 1"/>
    <numeric name="empbench:grid_shape" data="8 3"/>
    <text name="empbench:grid_mask" data="none"/>
    <numeric name="empbench:reset_low" data="-1 -1"/>
    <numeric name="empbench:reset_high" data="1.1 1"/>
    <numeric name="empbench:start" data="0 0"/>
    <numeric name="empbench:episode_steps" data="50"/>
  </custom>
</mujoco>
