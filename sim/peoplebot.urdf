<?xml version="1.0"?>
<!--
  Simplified MobileRobots PeopleBot for growsnn-torch (see docs/sim.md).
  Base frame: centre of the footprint, 0.15 m above the floor (= centre of mass).
  +x forward, +y left. Footprint: 513 x 425 mm octagon, built from two "bumper shell" links
  (front half, rear half) so that every contact of the body with an obstacle is a bumper
  contact. Drive wheels: radius 0.095 m, track 0.333 m. Two casters (spheres of the chassis link,
  friction set to zero in code). The 1.1 m tall upper body is visual only.
-->
<robot name="peoplebot">
  <material name="red"><color rgba="0.7 0.1 0.1 1"/></material>
  <material name="black"><color rgba="0.1 0.1 0.1 1"/></material>
  <material name="grey"><color rgba="0.6 0.6 0.6 1"/></material>

  <link name="chassis">
    <inertial>
      <origin xyz="0 0 0"/>
      <mass value="16.0"/>
      <inertia ixx="0.45" ixy="0" ixz="0" iyy="0.55" iyz="0" izz="0.6"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.40"/>
      <geometry><box size="0.30 0.30 0.90"/></geometry>
      <material name="grey"/>
    </visual>
    <!-- casters: spheres on the chassis itself (friction set to zero in code); as separate
         fixed links they doubled the cost of a physics step -->
    <collision><origin xyz="0.19 0 -0.115"/><geometry><sphere radius="0.035"/></geometry></collision>
    <collision><origin xyz="-0.19 0 -0.115"/><geometry><sphere radius="0.035"/></geometry></collision>
  </link>

  <!-- drive wheels: axis along +y, so a positive joint velocity rolls the robot forward -->
  <link name="left_wheel">
    <inertial><mass value="1.0"/><inertia ixx="0.0025" ixy="0" ixz="0" iyy="0.0045" iyz="0" izz="0.0025"/></inertial>
    <visual><origin rpy="1.5707963 0 0"/><geometry><cylinder radius="0.095" length="0.04"/></geometry><material name="black"/></visual>
    <collision><origin rpy="1.5707963 0 0"/><geometry><cylinder radius="0.095" length="0.04"/></geometry></collision>
  </link>
  <joint name="left_wheel_joint" type="continuous">
    <parent link="chassis"/><child link="left_wheel"/>
    <origin xyz="0 0.1665 -0.055"/><axis xyz="0 1 0"/>
  </joint>
  <link name="right_wheel">
    <inertial><mass value="1.0"/><inertia ixx="0.0025" ixy="0" ixz="0" iyy="0.0045" iyz="0" izz="0.0025"/></inertial>
    <visual><origin rpy="1.5707963 0 0"/><geometry><cylinder radius="0.095" length="0.04"/></geometry><material name="black"/></visual>
    <collision><origin rpy="1.5707963 0 0"/><geometry><cylinder radius="0.095" length="0.04"/></geometry></collision>
  </link>
  <joint name="right_wheel_joint" type="continuous">
    <parent link="chassis"/><child link="right_wheel"/>
    <origin xyz="0 -0.1665 -0.055"/><axis xyz="0 1 0"/>
  </joint>

  

  <!-- bumper shells: z from 0.06 to 0.30 m above the floor (centre -0.03 + 0.12 in base frame) -->
  <link name="front_bumper">
    <inertial><mass value="0.5"/><inertia ixx="0.003" ixy="0" ixz="0" iyy="0.003" iyz="0" izz="0.003"/></inertial>
    <visual><origin xyz="0.08825 0 0.03"/><geometry><box size="0.1765 0.425 0.24"/></geometry><material name="red"/></visual>
    <visual><origin xyz="0.2165 0 0.03"/><geometry><box size="0.08 0.265 0.24"/></geometry><material name="red"/></visual>
    <collision><origin xyz="0.08825 0 0.03"/><geometry><box size="0.1765 0.425 0.24"/></geometry></collision>
    <collision><origin xyz="0.2165 0 0.03"/><geometry><box size="0.08 0.265 0.24"/></geometry></collision>
    <collision><origin xyz="0.1965 0.1525 0.03" rpy="0 0 -0.7853982"/><geometry><box size="0.1131 0.0566 0.24"/></geometry></collision>
    <collision><origin xyz="0.1965 -0.1525 0.03" rpy="0 0 0.7853982"/><geometry><box size="0.1131 0.0566 0.24"/></geometry></collision>
  </link>
  <joint name="front_bumper_joint" type="fixed">
    <parent link="chassis"/><child link="front_bumper"/><origin xyz="0 0 0"/>
  </joint>
  <link name="rear_bumper">
    <inertial><mass value="0.5"/><inertia ixx="0.003" ixy="0" ixz="0" iyy="0.003" iyz="0" izz="0.003"/></inertial>
    <visual><origin xyz="-0.08825 0 0.03"/><geometry><box size="0.1765 0.425 0.24"/></geometry><material name="red"/></visual>
    <visual><origin xyz="-0.2165 0 0.03"/><geometry><box size="0.08 0.265 0.24"/></geometry><material name="red"/></visual>
    <collision><origin xyz="-0.08825 0 0.03"/><geometry><box size="0.1765 0.425 0.24"/></geometry></collision>
    <collision><origin xyz="-0.2165 0 0.03"/><geometry><box size="0.08 0.265 0.24"/></geometry></collision>
    <collision><origin xyz="-0.1965 0.1525 0.03" rpy="0 0 0.7853982"/><geometry><box size="0.1131 0.0566 0.24"/></geometry></collision>
    <collision><origin xyz="-0.1965 -0.1525 0.03" rpy="0 0 -0.7853982"/><geometry><box size="0.1131 0.0566 0.24"/></geometry></collision>
  </link>
  <joint name="rear_bumper_joint" type="fixed">
    <parent link="chassis"/><child link="rear_bumper"/><origin xyz="0 0 0"/>
  </joint>
</robot>
