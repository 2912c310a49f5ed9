<!-- A position servo that saturates: a cart on a slide (x) and its twin (y, tied to x by a
     joint equality, so the model has a constraint row; the two move as one body of 1 kg),
     no gravity, a `position` actuator with kp = 40 N/m and forcerange -1..1 N.

     From the keyframe `away` (x = 0.1 m, at rest, target 0) the servo asks for 4 N and
     gets 1: the cart accelerates at 1 m/s^2 (a parabola) until kp |x| = 1 N at
     x = 0.025 m (t = 0.387 s), moves as a harmonic oscillator (omega = 6.32 rad/s) until
     |x| = 0.025 m again on the other side, saturates again, and so on. The exact model
     clamps the force as MuJoCo does (clip(force, forcerange)), so no case ends there:

       harness validate --mjcf mjcf/examples/clamped_servo.xml --key away

     case_health.csv reports each case's clamped_time and clamp_crossings
     (tests/test_mjcf_clamp.py checks the motion against its closed form). -->
<mujoco model="clamped_servo">
  <option gravity="0 0 0" timestep="0.002" integrator="implicitfast"/>
  <worldbody>
    <body name="cart">
      <joint name="x" type="slide" axis="1 0 0"/>
      <inertial pos="0 0 0" mass="0.6" diaginertia="1e-3 1e-3 1e-3"/>
    </body>
    <body name="twin" pos="0 0.5 0">
      <joint name="y" type="slide" axis="1 0 0"/>
      <inertial pos="0 0 0" mass="0.4" diaginertia="1e-3 1e-3 1e-3"/>
    </body>
  </worldbody>
  <equality>
    <joint name="tie" joint1="y" joint2="x" polycoef="0 1 0 0 0"/>
  </equality>
  <actuator>
    <position name="servo" joint="x" kp="40" forcerange="-1 1"/>
  </actuator>
  <keyframe>
    <key name="away" qpos="0.1 0.1"/>
  </keyframe>
</mujoco>
