<?xml version="1.0"?>
<!-- The YCB banana (README.md beside this file), scaled to 0.25 to fit River's slots. -->
<robot name="banana">
  <link name="base">
    <inertial><mass value="0.05"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
    <visual><geometry><mesh filename="banana/textured_simple_reoriented.obj" scale="0.25 0.25 0.25"/></geometry></visual>
    <collision><geometry><mesh filename="banana/collision_vhacd.obj" scale="0.25 0.25 0.25"/></geometry></collision>
  </link>
</robot>
