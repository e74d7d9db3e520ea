<?xml version="1.0"?>
<!-- The YCB power_drill (README.md beside this file), scaled to 0.25 to fit River's slots. -->
<robot name="power_drill">
  <link name="base">
    <inertial><mass value="0.05"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
    <visual><geometry><mesh filename="power_drill/textured_simple_reoriented.obj" scale="0.25 0.25 0.25"/></geometry></visual>
    <collision><geometry><mesh filename="power_drill/textured_simple_reoriented.obj" scale="0.25 0.25 0.25"/></geometry></collision>
  </link>
</robot>
