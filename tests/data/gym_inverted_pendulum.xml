<!-- Gymnasium's InvertedPendulum-v5 model (gymnasium/envs/mujoco/assets/inverted_pendulum.xml, unchanged) plus an
     empbench channel block, so gymnasium.make("InvertedPendulum-v5", xml_file=this) gets the intrinsic reward from
     empbench.rl.gym_reward.EmpowermentReward (tests/test_gym.py). control_dt = frame_skip 2 x timestep 0.02. -->
<mujoco model="inverted pendulum">
	<compiler inertiafromgeom="true"/>
	<default>
		<joint armature="0" damping="1" limited="true"/>
		<geom contype="0" friction="1 0.1 0.1" rgba="0.7 0.7 0 1"/>
		<tendon/>
		<motor ctrlrange="-3 3"/>
	</default>
	<option gravity="0 0 -9.81" integrator="RK4" timestep="0.02"/>
	<size nstack="3000"/>
	<worldbody>
		<geom name="rail" pos="0 0 0" quat="0.707 0 0.707 0" rgba="0.3 0.3 0.7 1" size="0.02 1" type="capsule"/>
		<body name="cart" pos="0 0 0">
			<joint axis="1 0 0" limited="true" name="slider" pos="0 0 0" range="-1 1" type="slide"/>
			<geom name="cart" pos="0 0 0" quat="0.707 0 0.707 0" size="0.1 0.1" type="capsule"/>
			<body name="pole" pos="0 0 0">
				<joint axis="0 1 0" name="hinge" pos="0 0 0" range="-90 90" type="hinge"/>
				<geom fromto="0 0 0 0.001 0 0.6" name="cpole" rgba="0 0.7 0.7 1" size="0.049 0.3" type="capsule"/>
			</body>
		</body>
	</worldbody>
	<actuator>
		<motor ctrllimited="true" ctrlrange="-3 3" gear="100" joint="slider" name="slide"/>
	</actuator>
	<custom>
		<numeric name="empbench:control_dt" data="0.04"/>
		<numeric name="empbench:horizon" data="5"/>
		<numeric name="empbench:action_low" data="-3"/>
		<numeric name="empbench:action_high" data="3"/>
		<numeric name="empbench:noise_std" data="0.05"/>
		<numeric name="empbench:power" data="15"/>
		<text name="empbench:state" data="slider.pos hinge.pos slider.vel hinge.vel"/>
		<numeric name="empbench:state_scale" data="1 1.5708 5 8"/>
		<numeric name="empbench:state_wrap" data="0 0 0 0"/>
		<numeric name="empbench:grid_low" data="0 -0.5 0 -2"/>
		<numeric name="empbench:grid_high" data="0 0.5 0 2"/>
		<numeric name="empbench:grid_shape" data="1 5 1 5"/>
		<text name="empbench:grid_mask" data="none"/>
		<numeric name="empbench:reset_low" data="-0.01 -0.01 -0.01 -0.01"/>
		<numeric name="empbench:reset_high" data="0.01 0.01 0.01 0.01"/>
		<numeric name="empbench:start" data="0 0 0 0"/>
		<numeric name="empbench:episode_steps" data="1000"/>
	</custom>
</mujoco>
