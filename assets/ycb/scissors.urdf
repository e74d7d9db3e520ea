<?xml version="1.0"?>
<!-- The YCB scissors (README.md beside this file), scaled to 0.25 to fit River's slots, its frame
     moved off its body (36 mm beside it, 22 mm below it). -->
<robot name="scissors">
  <link name="base">
    <inertial><mass value="0.05"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
    <visual><origin xyz="0.03 0.02 0"/><geometry><mesh filename="scissors/textured_simple_reoriented.obj" scale="0.25 0.25 0.25"/></geometry></visual>
    <collision><origin xyz="0.03 0.02 0"/><geometry><mesh filename="scissors/collision_vhacd.obj" scale="0.25 0.25 0.25"/></geometry></collision>
  </link>
</robot>
