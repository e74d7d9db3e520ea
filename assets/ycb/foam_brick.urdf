<?xml version="1.0"?>
<!-- The YCB foam_brick (README.md beside this file), scaled to 0.5 to fit River's slots. -->
<robot name="foam_brick">
  <link name="base">
    <inertial><mass value="0.05"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
    <visual><geometry><mesh filename="foam_brick/textured_simple_reoriented.obj" scale="0.5 0.5 0.5"/></geometry></visual>
    <collision><geometry><mesh filename="foam_brick/textured_simple_reoriented.obj" scale="0.5 0.5 0.5"/></geometry></collision>
  </link>
</robot>
