<?xml version="1.0"?>
<!-- A small three-finger gripper written for the tests: proves that a new hand needs only a URDF + config. -->
<robot name="tri_gripper">
  <link name="base"><inertial><mass value="0.2"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><geometry><box size="0.08 0.08 0.02"/></geometry></visual><collision><geometry><box size="0.08 0.08 0.02"/></geometry></collision></link>
  <link name="left_proximal"><inertial><mass value="0.02"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial><visual><origin xyz="0 0 -0.02"/><geometry><box size="0.015 0.015 0.04"/></geometry></visual><collision><origin xyz="0 0 -0.02"/><geometry><box size="0.015 0.015 0.04"/></geometry></collision></link>
  <link name="left_distal"><inertial><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial><visual><origin xyz="0 0 -0.015"/><geometry><box size="0.015 0.015 0.03"/></geometry></visual><collision><origin xyz="0 0 -0.015"/><geometry><box size="0.015 0.015 0.03"/></geometry></collision></link>
  <link name="left_tip"/>
  <link name="right_proximal"><inertial><mass value="0.02"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial><visual><origin xyz="0 0 -0.02"/><geometry><box size="0.015 0.015 0.04"/></geometry></visual><collision><origin xyz="0 0 -0.02"/><geometry><box size="0.015 0.015 0.04"/></geometry></collision></link>
  <link name="right_distal"><inertial><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial><visual><origin xyz="0 0 -0.015"/><geometry><box size="0.015 0.015 0.03"/></geometry></visual><collision><origin xyz="0 0 -0.015"/><geometry><box size="0.015 0.015 0.03"/></geometry></collision></link>
  <link name="right_tip"/>
  <link name="thumb_proximal"><inertial><mass value="0.02"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial><visual><origin xyz="0 0 -0.02"/><geometry><box size="0.015 0.015 0.04"/></geometry></visual><collision><origin xyz="0 0 -0.02"/><geometry><box size="0.015 0.015 0.04"/></geometry></collision></link>
  <link name="thumb_distal"><inertial><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial><visual><origin xyz="0 0 -0.015"/><geometry><cylinder radius="0.008" length="0.03"/></geometry></visual><collision><origin xyz="0 0 -0.015"/><geometry><cylinder radius="0.008" length="0.03"/></geometry></collision></link>
  <link name="thumb_tip"/>
  <joint name="left_base" type="revolute"><parent link="base"/><child link="left_proximal"/><origin xyz="0.03 0.02 -0.01" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-0.5" upper="1.5" effort="2" velocity="5"/></joint>
  <joint name="left_mid" type="revolute"><parent link="left_proximal"/><child link="left_distal"/><origin xyz="0 0 -0.04" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="0" upper="1.6" effort="2" velocity="5"/></joint>
  <joint name="left_tip_joint" type="fixed"><parent link="left_distal"/><child link="left_tip"/><origin xyz="0 0 -0.03"/></joint>
  <joint name="right_base" type="revolute"><parent link="base"/><child link="right_proximal"/><origin xyz="0.03 -0.02 -0.01" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-0.5" upper="1.5" effort="2" velocity="5"/></joint>
  <joint name="right_mid" type="revolute"><parent link="right_proximal"/><child link="right_distal"/><origin xyz="0 0 -0.04" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="0" upper="1.6" effort="2" velocity="5"/></joint>
  <joint name="right_tip_joint" type="fixed"><parent link="right_distal"/><child link="right_tip"/><origin xyz="0 0 -0.03"/></joint>
  <joint name="thumb_base" type="revolute"><parent link="base"/><child link="thumb_proximal"/><origin xyz="-0.03 0.0 -0.01" rpy="0 0 0"/><axis xyz="0 -1 0"/><limit lower="-0.5" upper="1.5" effort="2" velocity="5"/></joint>
  <joint name="thumb_mid" type="revolute"><parent link="thumb_proximal"/><child link="thumb_distal"/><origin xyz="0 0 -0.04" rpy="0 0 0"/><axis xyz="0 -1 0"/><limit lower="0" upper="1.6" effort="2" velocity="5"/></joint>
  <joint name="thumb_tip_joint" type="fixed"><parent link="thumb_distal"/><child link="thumb_tip"/><origin xyz="0 0 -0.03"/></joint>
</robot>
