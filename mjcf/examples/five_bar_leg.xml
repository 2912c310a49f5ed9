<mujoco model="five_bar_leg">
  <!-- A Minitaur-style leg, written as a user of MuJoCo would write it: two coaxial hip
       motors, each driving an upper link; the two lower links meet at the foot, closed
       by a site-form connect; Euler at 2 ms and MuJoCo's default solref/solimp. Upper
       links 0.1 m, lower links 0.2 m, in the vertical x-z plane. The keyframe `crouch`
       turns the left hip by 0.3 rad and leaves the knees at 0, so it does not close the
       loop (the harness refuses it without `assemble`). For
       `harness validate --mjcf mjcf/examples/five_bar_leg.xml`. -->
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="Euler" gravity="0 0 -9.81"/>
  <default>
    <joint axis="0 1 0" damping="0.05" armature="1e-4"/>
    <geom type="capsule" size="0.006" contype="0" conaffinity="0"/>
  </default>
  <worldbody>
    <body name="upper_L">
      <joint name="hip_L"/>
      <geom fromto="0 0 0 -0.05 0 -0.0866"/>
      <inertial pos="-0.025 0 -0.0433" mass="0.1" diaginertia="1e-4 1e-4 1e-5"/>
      <body name="lower_L" pos="-0.05 0 -0.0866">
        <joint name="knee_L"/>
        <geom fromto="0 0 0 0.05 0 -0.19365"/>
        <inertial pos="0.025 0 -0.0968" mass="0.08" diaginertia="3e-4 3e-4 1e-5"/>
        <site name="foot_L" pos="0.05 0 -0.19365"/>
      </body>
    </body>
    <body name="upper_R">
      <joint name="hip_R"/>
      <geom fromto="0 0 0 0.05 0 -0.0866"/>
      <inertial pos="0.025 0 -0.0433" mass="0.1" diaginertia="1e-4 1e-4 1e-5"/>
      <body name="lower_R" pos="0.05 0 -0.0866">
        <joint name="knee_R"/>
        <geom fromto="0 0 0 -0.05 0 -0.19365"/>
        <inertial pos="-0.025 0 -0.0968" mass="0.08" diaginertia="3e-4 3e-4 1e-5"/>
        <site name="foot_R" pos="-0.05 0 -0.19365"/>
      </body>
    </body>
  </worldbody>
  <equality>
    <connect name="foot" site1="foot_L" site2="foot_R"/>
  </equality>
  <actuator>
    <motor name="motor_L" joint="hip_L" ctrlrange="-2 2"/>
    <motor name="motor_R" joint="hip_R" ctrlrange="-2 2"/>
  </actuator>
  <keyframe>
    <key name="crouch" qpos="0.3 0 0 0"/>
  </keyframe>
</mujoco>
