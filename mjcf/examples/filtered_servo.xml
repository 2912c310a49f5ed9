<mujoco model="filtered_servo">
  <!-- Actuator dynamics for `harness validate --mjcf mjcf/examples/filtered_servo.xml
       --ctrl servo=0.02,push=0.1`: two carts on parallel horizontal rails held at equal
       travel by a joint equality (one degree of freedom, one constraint row), driven by
       a position servo whose setpoint passes a first-order filter (timeconst 0.05 s:
       MuJoCo's dyntype filterexact; the exact model's activation state, da/dt =
       (ctrl - a)/0.05) and by a velocity servo with an integrated setpoint (intvelocity:
       dyntype integrator, da/dt = ctrl, held in actrange [-0.01, 0.0314] m, which a
       held ctrl of 0.1 m/s reaches at t = 0.314 s: a clamped activation, a projected
       ODE, reported per case in case_health.csv as act_range_at). No gravity, no
       contacts, no limits: everything MuJoCo does here the exact model carries. -->
  <option timestep="0.002" integrator="RK4" gravity="0 0 0"/>
  <default><geom contype="0" conaffinity="0"/></default>
  <worldbody>
    <body name="lead">
      <joint name="lead" type="slide" axis="1 0 0" damping="0.05"/>
      <geom type="box" size="0.04 0.02 0.02"/>
      <inertial pos="0 0 0" mass="0.6" diaginertia="1e-3 1e-3 1e-3"/>
    </body>
    <body name="follow" pos="0 0.1 0">
      <joint name="follow" type="slide" axis="1 0 0"/>
      <geom type="box" size="0.04 0.02 0.02"/>
      <inertial pos="0 0 0" mass="0.4" diaginertia="1e-3 1e-3 1e-3"/>
    </body>
  </worldbody>
  <equality><joint name="tie" joint1="follow" joint2="lead" polycoef="0 1 0 0 0"/></equality>
  <actuator>
    <position name="servo" joint="lead" kp="10" kv="1" timeconst="0.05"/>
    <intvelocity name="push" joint="follow" kp="4" kv="0.5" actrange="-0.01 0.0314"/>
  </actuator>
</mujoco>
