<!--
  Planar five-bar parallel manipulator (5R, as in the DexTAR robot), in the x-y plane, y up,
  gravity (0, -g, 0); every hinge turns about +z. Values: the "dextar" preset of
  reduced_model/mechanisms/fivebar.py (see its PRESET_PROVENANCE), SI units.

      A = (-a/2, 0), E = (a/2, 0)                          base joints, a = 0.1
      B = A + l1 e(theta1),  D = E + l4 e(theta4)          elbows, l1 = l4 = 0.1
      P = B + l2 e(theta2) = D + l3 e(theta3)              end-effector, l2 = l3 = 0.1
  with e(x) = (cos x, sin x) and theta1..theta4 absolute angles from +x.

  Joints and how their qpos relate to the model's coordinates (qpos in MuJoCo's order):
      qpos[0]  theta1   motor 1 at A (dcmotor "motor1")   qpos = theta1            (absolute)
      qpos[1]  elbow_B  link 2 on link 1 at B             qpos = theta2 - theta1   (relative)
      qpos[2]  theta4   motor 2 at E (dcmotor "motor2")   qpos = theta4            (absolute)
      qpos[3]  elbow_D  link 3 on link 4 at D             qpos = theta3 - theta4   (relative)
  (qvel likewise: theta1_dot, theta2_dot - theta1_dot, theta4_dot, theta3_dot - theta4_dot;
  use named access, model.joint("elbow_B").qposadr, not these indices.) Each body frame is
  written at the nominal configuration (euler = its angle relative to its parent there) and
  its hinge has ref = that same angle, so the body's rotation relative to its parent is
  R_z(ref) R_z(qpos - ref) = R_z(qpos): qpos0 is the nominal configuration itself, the
  default preset's default target P = (0, 0.15) reached in the nominal working mode (elbows
  outward: B left of A->P, D right of E->P) and assembly mode (P above BD):
      theta1 = 1.9081038082246635, theta2 = 0.5899877365718453,
      theta3 = 2.551604917017948,  theta4 = 1.2334888453651296.

  Bodies: the links are uniform rods (mass m, centre at mid-length, central inertia m l^2/12
  about z). Motion is planar about parallel z axes, so only Izz enters the dynamics; Ixx =
  Iyy = Izz/2 (a lamina in the plane) only make the inertia valid. The payload mp = 0.02 kg,
  a point at P on link 2's tip, is merged exactly into link 2's inertial: mass m2 + mp =
  0.07, centre (m2 l2/2 + mp l2)/(m2 + mp) = 0.0642857142857143 along the link, and
  Izz = m2 l2^2/12 + m2 (l2/2 - xc)^2 + mp (l2 - xc)^2 = 7.73809523809524e-05 about it (the
  point has no inertia of its own).

  Drives: rotor inertia J0 = 2e-4 is each motor joint's armature, viscous friction b0 = 1e-3
  its damping; a stock dcmotor per motor joint with its armature circuit
  La di/dt = e - Ra i - K w, torque K i (motorconst "Kt Ke" = "k2 k1"; MuJoCo uses one K =
  sqrt(Kt Ke), exact here since k1 = k2). Its activation is the current, ctrl the voltage.
  Keyframe "hold": the nominal configuration at rest with the holding currents and voltages
  (reduced_model.mechanisms.fivebar.holding_equilibrium), so the robot stays put in the viewer.

  Loop: ONE site-form <connect> pins P on link 2 (site P2) to P on link 3 (site P3). Its
  residual pos(P2) - pos(P3) is the model's F(q) wherever the configuration, with nothing
  computed at qpos0; a body-form connect would take its second anchor from qpos0, turning
  any round-off in the written qpos0 into a permanent offset. Of its three rows the z row is
  identically zero (all hinges parallel, every site at z = 0), carried along harmlessly.
  4 dofs - 2 constraints = 2 degrees of freedom. Contacts are disabled: geoms are for the eye.

  Open with:  python -m mujoco.viewer --mjcf mjcf/fivebar.xml
-->
<mujoco model="fivebar">
  <compiler angle="radian" autolimits="true" inertiafromgeom="false"/>
  <!-- implicitfast integrates the dcmotor current exactly over a step (RK4 mishandles a
       dcmotor with inductance: first order only); the loop closure's solref time constant
       is 2 * timestep (the smallest refsafe allows): keep it tied to dt. -->
  <option timestep="0.0002" integrator="implicitfast" gravity="0 -9.81 0" solver="Newton"
          tolerance="1e-12" iterations="50">
    <flag contact="disable"/>
  </option>

  <default>
    <geom contype="0" conaffinity="0" group="1"/>
    <site size="0.004" group="2"/>
    <joint type="hinge" axis="0 0 1"/>
    <equality solref="0.0004 1" solimp="0.9999 0.9999 0.001 0.5 2"/>
  </default>

  <visual>
    <global azimuth="90" elevation="-89.9"/>
  </visual>
  <statistic center="0 0.08 0" extent="0.3"/>

  <asset>
    <material name="proximal" rgba="0.2 0.45 0.85 1"/>
    <material name="distal" rgba="0.9 0.55 0.1 1"/>
    <material name="payload" rgba="0.85 0.15 0.15 1"/>
    <material name="base" rgba="0.4 0.4 0.4 1"/>
  </asset>

  <worldbody>
    <light name="key" pos="0 0.08 1" dir="0 0 -1"/>
    <geom name="base_plate" type="box" pos="0 -0.01 -0.01" size="0.09 0.01 0.002" material="base"/>
    <site name="A" pos="-0.05 0 0"/>
    <site name="E" pos="0.05 0 0"/>

    <!-- Link 1 at A: m1 = 0.08, l1 = 0.1, Izz = m1 l1^2/12 = 6.666666666666667e-05. -->
    <body name="link1" pos="-0.05 0 0" euler="0 0 1.9081038082246635">
      <joint name="theta1" ref="1.9081038082246635" armature="0.0002" damping="0.001"/>
      <inertial pos="0.05 0 0" mass="0.08"
                diaginertia="3.3333333333333335e-05 3.3333333333333335e-05 6.666666666666667e-05"/>
      <geom name="link1" type="capsule" fromto="0 0 0 0.1 0 0" size="0.005" material="proximal"/>
      <site name="B" pos="0.1 0 0"/>

      <!-- Link 2 at B, with the payload at its tip P: merged inertial (see header). -->
      <body name="link2" pos="0.1 0 0" euler="0 0 -1.3181160716528182">
        <joint name="elbow_B" ref="-1.3181160716528182"/>
        <inertial pos="0.0642857142857143 0 0" mass="0.07"
                  diaginertia="3.86904761904762e-05 3.86904761904762e-05 7.73809523809524e-05"/>
        <geom name="link2" type="capsule" fromto="0 0 0.006 0.1 0 0.006" size="0.004"
              material="distal"/>
        <geom name="payload" type="sphere" pos="0.1 0 0.006" size="0.008" material="payload"/>
        <site name="P2" pos="0.1 0 0"/>
      </body>
    </body>

    <!-- Link 4 at E: m4 = 0.08, l4 = 0.1. -->
    <body name="link4" pos="0.05 0 0" euler="0 0 1.2334888453651296">
      <joint name="theta4" ref="1.2334888453651296" armature="0.0002" damping="0.001"/>
      <inertial pos="0.05 0 0" mass="0.08"
                diaginertia="3.3333333333333335e-05 3.3333333333333335e-05 6.666666666666667e-05"/>
      <geom name="link4" type="capsule" fromto="0 0 0 0.1 0 0" size="0.005" material="proximal"/>
      <site name="D" pos="0.1 0 0"/>

      <!-- Link 3 at D: m3 = 0.05, l3 = 0.1, Izz = 4.166666666666668e-05. -->
      <body name="link3" pos="0.1 0 0" euler="0 0 1.3181160716528184">
        <joint name="elbow_D" ref="1.3181160716528184"/>
        <inertial pos="0.05 0 0" mass="0.05"
                  diaginertia="2.083333333333334e-05 2.083333333333334e-05 4.166666666666668e-05"/>
        <geom name="link3" type="capsule" fromto="0 0 -0.006 0.1 0 -0.006" size="0.004"
              material="distal"/>
        <site name="P3" pos="0.1 0 0"/>
      </body>
    </body>
  </worldbody>

  <equality>
    <connect name="loop" site1="P2" site2="P3"/>
  </equality>

  <actuator>
    <!-- Ra = 2 Ohm, k2 = k1 = 0.2 (N m/A = V s/rad), La = 2 mH; ctrl is the voltage. -->
    <dcmotor name="motor1" joint="theta1" resistance="2" motorconst="0.2 0.2"
             inductance="0.002 0"/>
    <dcmotor name="motor2" joint="theta4" resistance="2" motorconst="0.2 0.2"
             inductance="0.002 0"/>
  </actuator>

  <keyframe>
    <!-- qpos in MuJoCo's order [theta1, elbow_B, theta4, elbow_D]; act = (i1, i2) (A),
         ctrl = (e1, e2) = Ra (i1, i2) (V): gravity held at rest. -->
    <key name="hold" time="0"
         qpos="1.9081038082246635 -1.3181160716528182 1.2334888453651296 1.3181160716528184"
         qvel="0 0 0 0" act="-0.40428912871752937 0.4042891287175295"
         ctrl="-0.8085782574350587 0.808578257435059"/>
  </keyframe>
</mujoco>
