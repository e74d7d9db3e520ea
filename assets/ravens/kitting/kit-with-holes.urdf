<?xml version="1.0" ?>
<!-- Ravens' kit (kit.urdf, copied beside this file) with the five hole markers
     CLIPort's assembling-kits-seq adds per episode (object-template.urdf filled
     with COLOR 0.2 0.2 0.2 and SCALE 0.003 0.003 0.0001), here on fixed joints
     at its target positions, turned 20, 75, 130, 200 and 300 degrees. -->
<robot name="kit.urdf">
  <link name="baseLink">
    <contact>
      <lateral_friction value="1.0"/>
      <rolling_friction value="0.0001"/>
      <inertia_scaling value="3.0"/>
    </contact>
    <inertial>
      <origin rpy="0 0 0" xyz="0 0 0"/>
       <mass value=".1"/>
       <inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/>
    </inertial>
    <visual>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <geometry>
        <box size=".28 .2 .005"/>
      </geometry>
      <material name="brown">
        <color rgba="0.61176471 0.45882353 0.37254902 1"/>
      </material>
    </visual>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <geometry>
        <box size=".28 .2 .005"/>
      </geometry>
    </collision>
  </link>
  <link name="hole_letter_r">
    <visual>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <geometry>
        <mesh filename="00.obj" scale="0.003 0.003 0.0001"/>
      </geometry>
      <material name="hole"><color rgba="0.2 0.2 0.2 1"/></material>
    </visual>
  </link>
  <link name="hole_letter_a">
    <visual>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <geometry>
        <mesh filename="01.obj" scale="0.003 0.003 0.0001"/>
      </geometry>
      <material name="hole"><color rgba="0.2 0.2 0.2 1"/></material>
    </visual>
  </link>
  <link name="hole_triangle">
    <visual>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <geometry>
        <mesh filename="02.obj" scale="0.003 0.003 0.0001"/>
      </geometry>
      <material name="hole"><color rgba="0.2 0.2 0.2 1"/></material>
    </visual>
  </link>
  <link name="hole_plus">
    <visual>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <geometry>
        <mesh filename="04.obj" scale="0.003 0.003 0.0001"/>
      </geometry>
      <material name="hole"><color rgba="0.2 0.2 0.2 1"/></material>
    </visual>
  </link>
  <link name="hole_star">
    <visual>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <geometry>
        <mesh filename="10.obj" scale="0.003 0.003 0.0001"/>
      </geometry>
      <material name="hole"><color rgba="0.2 0.2 0.2 1"/></material>
    </visual>
  </link>
  <joint name="kit-hole_letter_r" type="fixed">
    <parent link="baseLink"/>
    <child link="hole_letter_r"/>
    <origin xyz="-0.09 0.045 0.0014" rpy="0 0 0.349066"/>
  </joint>
  <joint name="kit-hole_letter_a" type="fixed">
    <parent link="baseLink"/>
    <child link="hole_letter_a"/>
    <origin xyz="0.0 0.045 0.0014" rpy="0 0 1.308997"/>
  </joint>
  <joint name="kit-hole_triangle" type="fixed">
    <parent link="baseLink"/>
    <child link="hole_triangle"/>
    <origin xyz="0.09 0.045 0.0014" rpy="0 0 2.268928"/>
  </joint>
  <joint name="kit-hole_plus" type="fixed">
    <parent link="baseLink"/>
    <child link="hole_plus"/>
    <origin xyz="-0.045 -0.045 0.0014" rpy="0 0 3.490659"/>
  </joint>
  <joint name="kit-hole_star" type="fixed">
    <parent link="baseLink"/>
    <child link="hole_star"/>
    <origin xyz="0.045 -0.045 0.0014" rpy="0 0 5.235988"/>
  </joint>
</robot>
