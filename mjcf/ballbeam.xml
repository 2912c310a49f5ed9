<!--
  Ball-and-Beam stand (Krasinskiy), planar, in the x-z plane (z up).
  Values are the "quanser" preset; harness/mechanisms/ballbeam.py (_mjcf_spec) rebuilds this file
  through mujoco.MjSpec for any parameter set (never by copying XML).

    O  = (0, 0, 0)                       chute hinge            joint "alpha"
    O1 = (L - d, 0, -l)                  drive-wheel axis       joint "theta" (dcmotor)
    B  = O1 + d (cos theta, 0, sin theta) lever hinge on rim    joint "lever"
    A  = (L cos alpha, 0, L sin alpha)   loop closed here       equality "loop"

  Every hinge turns about -y, so a positive angle lifts +x towards +z (the
  paper's sign convention). The ball slides along the chute axis (joint "r");
  its rolling inertia J/R^2 is the slide's armature: the paper's kinetic energy
  (10) exactly. Contacts are disabled: the geoms are for the eye only.
  Open with:  python -m mujoco.viewer --mjcf mjcf/ballbeam.xml
-->
<mujoco model="ballbeam">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.0005" integrator="implicitfast" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>

  <default>
    <geom contype="0" conaffinity="0"/>
    <!-- solref time constant = 2 * timestep (the builder keeps it tied to dt). -->
    <equality solref="0.001 1" solimp="0.9999 0.9999 0.001 0.5 2"/>
  </default>

  <visual>
    <global azimuth="90" elevation="-10"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256"
             rgb1="0.25 0.27 0.3" rgb2="0.3 0.32 0.35"/>
    <material name="grid" texture="grid" texrepeat="8 8"/>
    <material name="chute" rgba="0.75 0.75 0.8 1"/>
    <material name="lever" rgba="0.9 0.55 0.1 1"/>
    <material name="wheel" rgba="0.2 0.45 0.85 1"/>
    <material name="ball" rgba="0.85 0.15 0.15 1"/>
    <material name="post" rgba="0.4 0.4 0.4 1"/>
  </asset>

  <worldbody>
    <light name="key" pos="0.2 -1 1" dir="0 1 -1"/>
    <geom name="floor" type="plane" pos="0.2 0 -0.2" size="0.6 0.3 0.01" material="grid"/>
    <geom name="post" type="box" pos="0 0.02 -0.1" size="0.01 0.01 0.1" material="post"/>
    <site name="O" pos="0 0 0" size="0.005"/>

    <body name="beam" pos="0 0 0">
      <joint name="alpha" type="hinge" axis="0 -1 0"/>
      <inertial pos="0.21275 0 0" mass="0.001" diaginertia="1e-10 1.5087e-05 1.5087e-05"/>
      <geom name="chute" type="box" pos="0.21275 0 -0.0177" size="0.21275 0.008 0.005"
            material="chute"/>
      <site name="A" pos="0.4255 0 0" size="0.004"/>
      <body name="ball" pos="0 0 0">
        <joint name="r" type="slide" axis="1 0 0" armature="0.0256"/>
        <inertial pos="0 0 0" mass="0.064" diaginertia="1e-10 1e-10 1e-10"/>
        <geom name="ball" type="sphere" size="0.0127" material="ball"/>
      </body>
    </body>

    <body name="wheel" pos="0.4001 0 -0.15">
      <joint name="theta" type="hinge" axis="0 -1 0" damping="0.015"/>
      <inertial pos="0 0 0" mass="0.1" diaginertia="1.04e-3 2.08e-3 1.04e-3"/>
      <geom name="wheel_disk" type="cylinder" size="0.03 0.004" euler="1.5707963 0 0"
            material="wheel"/>
      <geom name="crank" type="capsule" fromto="0 -0.005 0 0.0254 -0.005 0" size="0.003"
            material="wheel"/>
      <site name="O1" pos="0 0 0" size="0.004"/>
      <body name="lever" pos="0.0254 0 0">
        <joint name="lever" type="hinge" axis="0 -1 0"/>
        <inertial pos="0 0 0.075" mass="0.001" diaginertia="1.875e-06 1.875e-06 1e-10"/>
        <geom name="lever_rod" type="capsule" fromto="0 -0.01 0 0 -0.01 0.15" size="0.003"
              material="lever"/>
        <site name="B" pos="0 0 0" size="0.004"/>
        <site name="A_lever" pos="0 0 0.15" size="0.004"/>
      </body>
    </body>
  </worldbody>

  <equality>
    <connect name="loop" site1="A" site2="A_lever"/>
  </equality>

  <actuator>
    <!-- Armature circuit (14): La di/dt + Ra i + k theta_dot = e, torque k i; k = k1 = k2. -->
    <dcmotor name="motor" joint="theta" resistance="2.6" motorconst="0.5369 0.5369"
             inductance="0.00018 0" ctrlrange="-10 10"/>
  </actuator>
  <!-- What a real stand measures: jointpos for the ball (resistive strip) and the
       wheel (encoder), and for completeness the chute angle and the rates. Noise,
       quantization and delay come from the command line (validate's --sensors, --noise,
       --quantization, --delay): the harness sets each sensor's delay (MuJoCo's history buffer) and noise attribute (MuJoCo's
       record of the standard deviation only; the harness applies the noise and quantization). -->
  <sensor>
    <jointpos name="r" joint="r"/>
    <jointpos name="theta" joint="theta"/>
    <jointpos name="alpha" joint="alpha"/>
    <jointvel name="r_dot" joint="r"/>
    <jointvel name="theta_dot" joint="theta"/>
    <jointvel name="alpha_dot" joint="alpha"/>
  </sensor>
</mujoco>
