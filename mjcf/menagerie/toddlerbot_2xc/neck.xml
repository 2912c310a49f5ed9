<?xml version="1.0"?>
<!--
  The neck linkage of ToddlerBot 2XC, cut out of MuJoCo Menagerie's toddlerbot_2xc/toddlerbot_2xc.xml
  (toddlerbot_2xc.original.xml here, unchanged; README.md lists the source commit and every change).

  Changes from the original:
  - only the torso and the neck's bodies are kept (neck_yaw_gear_drive, neck_yaw_link, head,
    neck_pitch_plate, neck_rod, neck_rod_2); the waist, legs and arms, their joints, actuators,
    equalities, tendons and contact pairs are removed;
  - the torso's freejoint is removed: the torso is welded to the world at its shipped pose
    (pos 0 0 0.315053, quat 1 0 0 0);
  - every geom that uses a mesh is removed, and every <mesh> asset and the materials no kept
    geom uses; every moving body has an explicit <inertial> in the original, so the masses and
    inertias are unchanged;
  - the default classes no kept element uses (visual, XC430, XM430-W350, XM430-W210, 2XL430,
    2XC430) are removed; the keyframe "home" is removed (its neck entries are all 0, qpos0).
  Everything else of the neck (joints, ranges, damping, armature, frictionloss, the four
  site-form connects with their solref/solimp, the joint equality, the two motors, <compiler>)
  is as shipped. The original has no <option>: MuJoCo's defaults apply in both.
-->
<mujoco model="toddlerbot_2xc_neck">
  <compiler angle="radian" meshdir="assets" autolimits="true"/>

  <default>
    <default class="toddlerbot">
      <geom condim="1" contype="0" conaffinity="0"/>
      <joint damping="0.01" armature="0" frictionloss="0.01"/>
      <default class="collision">
        <geom group="3"/>
      </default>
      <default class="XC330">
        <joint damping="0.001" armature="0.0048" frictionloss="0.006"/>
      </default>
      <motor ctrlrange="-10 10"/>
    </default>
  </default>

  <worldbody>
    <body name="torso" pos="0 0 0.315053" quat="1 0 0 0" childclass="toddlerbot">
      <inertial pos="-0.0185985 -0.00416082 0.0626827" mass="1.11503"
        fullinertia="0.00278052 0.00218904 0.0022486 7.15333e-05 4.19135e-06 -6.41579e-05"/>
      <geom type="box" class="collision" pos="-0.025508 0 0.06" quat="1 0 0 0" size="0.045 0.065 0.06"
        name="torso_collision_0" material="torso_visual_material"/>
      <geom type="box" class="collision" pos="-0.093008 0 0.01425" quat="1 0 0 0" size="0.0225 0.01425 0.01425"
        name="torso_collision_1" material="torso_visual_material"/>
      <body name="neck_yaw_gear_drive" pos="-0.0215079 0 0.119" quat="1 0 0 0">
        <joint axis="0 0 -1" name="neck_yaw_drive" range="-2.8797932657906435 2.8797932657906435" class="XC330"/>
        <inertial pos="0 0 0.0033841" mass="0.003"
          fullinertia="8.71388e-08 8.71388e-08 1.55295e-07 -1.01369e-37 6.75285e-37 1.49136e-36"/>
      </body>
      <body name="neck_yaw_link" pos="-0.00050787 0 0.124" quat="1 0 0 0">
        <joint name="neck_yaw_driven" range="-2.6179938779914944 2.6179938779914944"/>
        <inertial pos="-3.41e-06 0 0.00821562" mass="0.006"
          fullinertia="4.77698e-07 6.2064e-07 3.29073e-07 -3.8855e-15 2.24356e-09 -2.43334e-14"/>
        <site group="3" name="closing_neck_pitch_front_2" pos="0.00724444 -0.004 0.0169411"
          quat="0 0 0.70710678 0.70710678"/>
        <site group="3" name="closing_neck_pitch_front_2_z" pos="0.00724444 0.096 0.0169411"
          quat="0 0 0.70710678 0.70710678"/>
        <site group="3" name="closing_neck_pitch_back_2" pos="-0.00724444 -0.004 0.0130589"
          quat="0 0 0.70710678 0.70710678"/>
        <site group="3" name="closing_neck_pitch_back_2_z" pos="-0.00724444 0.096 0.0130589"
          quat="0 0 0.70710678 0.70710678"/>
        <body name="head" pos="0 0.004 0.015" quat="1 0 0 0">
          <joint axis="0 1 0" name="neck_pitch" range="-0.6108652381980767 1.3962634015954023"/>
          <inertial pos="-0.0104852 0.00111009 0.0447856" mass="0.143321"
            fullinertia="0.000108706 0.00012191 9.64039e-05 9.11996e-07 1.06384e-05 -1.64047e-06"/>
          <geom type="box" class="collision" pos="-0.0105 -0.0035 0.046416" quat="1 0 0 0" size="0.035 0.042 0.03"
            name="head_collision" material="head_visual_material"/>
          <body name="neck_pitch_plate" pos="-0.027 -0.0025 0.0326157" quat="1 0 0 0">
            <joint axis="0 -1 0" name="neck_pitch_act" range="-0.6108652381980207 1.3962634015954583" class="XC330"/>
            <inertial pos="0 -0.00282818 0" mass="0.002"
              fullinertia="6.09113e-08 5.6539e-08 1.08464e-07 1.28339e-09 7.13565e-37 -2.11158e-36"/>
            <body name="neck_rod" pos="0.00723736 -0.0055 0.0019674" quat="1 0 0 0">
              <joint axis="0 -1 0" name="neck_pitch_front" range="-18.488883882036344 6.643857346682001"/>
              <inertial pos="0.01348121 -0.00159086 -0.01631763" mass="0.00297389"
                fullinertia="9.56038e-07 1.72714e-08 9.68778e-07 4.62807e-10 -8.9204e-13 9.9499e-13"/>
              <site group="3" name="closing_neck_pitch_front_1" pos="0.02700705 0 -0.03264198"
                quat="0.30139095 -0.30139095 -0.63965889 -0.63965889"/>
              <site group="3" name="closing_neck_pitch_front_1_z" pos="0.02700705 0.1 -0.03264198"
                quat="0.30139095 -0.30139095 -0.63965889 -0.63965889"/>
            </body>
            <body name="neck_rod_2" pos="-0.00723736 -0.0055 -0.0019674" quat="1 0 0 0">
              <joint axis="0 -1 0" name="neck_pitch_back" range="-12.206419459589227 12.926321769129117"/>
              <inertial pos="0.01348682 -0.00159086 -0.01630248" mass="0.00297389"
                fullinertia="9.55017e-07 1.72711e-08 9.67757e-07 3.79503e-10 7.32906e-13 -1.0247e-14"/>
              <site group="3" name="closing_neck_pitch_back_1" pos="0.02699292 0 -0.03258941"
                quat="-0.30115987 0.30115987 0.63976772 0.63976772"/>
              <site group="3" name="closing_neck_pitch_back_1_z" pos="0.02699292 0.1 -0.03258941"
                quat="-0.30115987 0.30115987 0.63976772 0.63976772"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <asset>
    <material name="head_visual_material" rgba="0.628184 0.794414 0.875689 1"/>
    <material name="torso_visual_material" rgba="0.638217 0.79375 0.902047 1"/>
  </asset>

  <actuator>
    <motor name="neck_yaw_drive" joint="neck_yaw_drive"/>
    <motor name="neck_pitch_act" joint="neck_pitch_act"/>
  </actuator>

  <equality>
    <connect site1="closing_neck_pitch_front_1" site2="closing_neck_pitch_front_2" solref="0.004 1"
      solimp="0.9999 0.9999 0.001 0.5 2"/>
    <connect site1="closing_neck_pitch_front_1_z" site2="closing_neck_pitch_front_2_z" solref="0.004 1"
      solimp="0.9999 0.9999 0.001 0.5 2"/>
    <connect site1="closing_neck_pitch_back_1" site2="closing_neck_pitch_back_2" solref="0.004 1"
      solimp="0.9999 0.9999 0.001 0.5 2"/>
    <connect site1="closing_neck_pitch_back_1_z" site2="closing_neck_pitch_back_2_z" solref="0.004 1"
      solimp="0.9999 0.9999 0.001 0.5 2"/>
    <joint joint1="neck_yaw_driven" joint2="neck_yaw_drive" polycoef="0 -0.9090909091 0 0 0"/>
  </equality>
</mujoco>
