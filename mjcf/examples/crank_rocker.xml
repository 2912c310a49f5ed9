<mujoco model="crank_rocker">
  <!-- A crank-rocker four-bar in the vertical x-z plane, written as a user of MuJoCo
       would write it: an open tree (crank -> coupler; rocker) with the loop closed by a
       site-form connect, default solref/solimp, implicitfast at 2 ms. For
       `harness validate --mjcf mjcf/examples/crank_rocker.xml --ctrl drive=0.05`.
       Crank 0.1 m, coupler 0.3 m, rocker 0.25 m, ground link 0.35 m (Grashof: the crank
       turns fully). The rocker's joint range is wide enough that a run from the default
       region does not reach it; `range` narrows it to see the limit become active. -->
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" gravity="0 0 -9.81"/>
  <default>
    <joint axis="0 1 0" damping="0.002" armature="1e-4"/>
    <geom type="capsule" size="0.008" contype="0" conaffinity="0"/>
  </default>
  <worldbody>
    <body name="crank" pos="0 0 0">
      <joint name="crank" type="hinge"/>
      <geom fromto="0 0 0 0.1 0 0"/>
      <inertial pos="0.05 0 0" mass="0.2" diaginertia="1e-4 2e-4 1.5e-4"/>
      <body name="coupler" pos="0.1 0 0" euler="0 -0.9272952180016122 0">
        <joint name="coupler" type="hinge"/>
        <geom fromto="0 0 0 0.3 0 0"/>
        <inertial pos="0.15 0 0" mass="0.3" diaginertia="3e-4 2.3e-3 2e-3"/>
        <site name="coupler_end" pos="0.3 0 0"/>
      </body>
    </body>
    <body name="rocker" pos="0.35 0 0" euler="0 -1.8545904360032244 0">
      <joint name="rocker" type="hinge" range="-2.5 2.5" stiffness="0.4" springref="0"/>
      <geom fromto="0 0 0 0.25 0 0"/>
      <inertial pos="0.125 0 0" mass="0.25" diaginertia="2e-4 1.4e-3 1.2e-3"/>
      <site name="rocker_end" pos="0.25 0 0"/>
    </body>
  </worldbody>
  <equality>
    <connect name="pin" site1="coupler_end" site2="rocker_end"/>
  </equality>
  <actuator>
    <motor name="drive" joint="crank" ctrlrange="-0.2 0.2"/>
  </actuator>
</mujoco>
