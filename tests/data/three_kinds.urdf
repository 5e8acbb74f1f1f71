<?xml version="1.0"?>
<!-- A revolute, a prismatic (unaligned axis) and a continuous joint, then a 3-beam laser module. -->
<robot name="three_kinds">
  <link name="screen"/>
  <link name="base"/>
  <link name="slider"/>
  <link name="wrist"/>
  <link name="laser_module"/>
  <link name="l1"/><link name="l2"/><link name="l3"/>
  <joint name="yaw" type="revolute">
    <parent link="screen"/><child link="base"/>
    <origin xyz="-1 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-0.4" upper="0.4" effort="1" velocity="1"/>
  </joint>
  <joint name="lift" type="prismatic">
    <parent link="base"/><child link="slider"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 0.6 0.8"/>
    <limit lower="-0.2" upper="0.2" effort="1" velocity="1"/>
  </joint>
  <joint name="pitch" type="continuous">
    <parent link="slider"/><child link="wrist"/>
    <origin xyz="0.1 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
  </joint>
  <joint name="lm" type="fixed">
    <parent link="wrist"/><child link="laser_module"/>
    <origin xyz="0.05 0 0" rpy="0 1.5707963267948966 0"/>
  </joint>
  <joint name="b1" type="fixed"><parent link="laser_module"/><child link="l1"/><origin rpy="-0.5235987755982988 0 0"/></joint>
  <joint name="b2" type="fixed"><parent link="laser_module"/><child link="l2"/><origin rpy="0 -0.5235987755982988 0"/></joint>
  <joint name="b3" type="fixed"><parent link="laser_module"/><child link="l3"/><origin rpy="0.5235987755982988 0 0"/></joint>
</robot>
