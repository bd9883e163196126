<?xml version="1.0"?>
<!-- LEAP Hand (right), written by scripts/build_leap_urdf.py from the published kinematic numbers.
     Joint names are the official ones ("0".."15", hardware indices); the file lists joints in
     kinematic-chain order [1,0,2,3, 5,4,6,7, 9,8,10,11, 12,13,14,15]. Real motor angle = model angle + pi.
     Collision and visual geometry: one box per link (our own sizing), SI units. -->
<robot name="leap_hand_right">
  <material name="dark"><color rgba="0.2 0.2 0.22 1"/></material>
  <material name="finger"><color rgba="0.85 0.85 0.88 1"/></material>
  <material name="tip"><color rgba="0.95 0.55 0.2 1"/></material>
  <link name="palm_lower">
    <inertial><origin xyz="-0.0465 -0.03425 -0.013" rpy="0 0 0"/><mass value="0.237"/><inertia ixx="3.4792e-04" ixy="0" ixz="0" iyy="2.5132e-04" iyz="0" izz="5.1566e-04"/></inertial>
    <visual><origin xyz="-0.0465 -0.03425 -0.013" rpy="0 0 0"/><geometry><box size="0.102 0.1235 0.045"/></geometry><material name="dark"/></visual>
    <collision><origin xyz="-0.0465 -0.03425 -0.013" rpy="0 0 0"/><geometry><box size="0.103 0.1245 0.046"/></geometry></collision>
  </link>
  <link name="mcp_joint">
    <inertial><origin xyz="0.0018 0.0215 0.015" rpy="0 0 0"/><mass value="0.0318125"/><inertia ixx="2.4840e-06" ixy="0" ixz="0" iyy="2.6961e-06" iyz="0" izz="2.1261e-06"/></inertial>
    <visual><origin xyz="0.0018 0.0215 0.015" rpy="0 0 0"/><geometry><box size="0.02 0.018 0.023"/></geometry><material name="finger"/></visual>
    <collision><origin xyz="0.0018 0.0215 0.015" rpy="0 0 0"/><geometry><box size="0.021 0.019 0.024"/></geometry></collision>
  </link>
  <link name="pip">
    <inertial><origin xyz="0.0044 -0.0005 -0.014" rpy="0 0 0"/><mass value="0.0318125"/><inertia ixx="2.6961e-06" ixy="0" ixz="0" iyy="2.5715e-06" iyz="0" izz="2.9294e-06"/></inertial>
    <visual><origin xyz="0.0044 -0.0005 -0.014" rpy="0 0 0"/><geometry><box size="0.022 0.023 0.02"/></geometry><material name="finger"/></visual>
    <collision><origin xyz="0.0044 -0.0005 -0.014" rpy="0 0 0"/><geometry><box size="0.023 0.024 0.021"/></geometry></collision>
  </link>
  <link name="dip">
    <inertial><origin xyz="-0.001 -0.0184 0.0148" rpy="0 0 0"/><mass value="0.0318125"/><inertia ixx="4.4140e-06" ixy="0" ixz="0" iyy="2.6961e-06" iyz="0" izz="4.0561e-06"/></inertial>
    <visual><origin xyz="-0.001 -0.0184 0.0148" rpy="0 0 0"/><geometry><box size="0.02 0.032 0.023"/></geometry><material name="finger"/></visual>
    <collision><origin xyz="-0.001 -0.0184 0.0148" rpy="0 0 0"/><geometry><box size="0.021 0.033 0.024"/></geometry></collision>
  </link>
  <link name="fingertip">
    <inertial><origin xyz="-0.001 -0.0258 0.0146" rpy="0 0 0"/><mass value="0.0318125"/><inertia ixx="8.1546e-06" ixy="0" ixz="0" iyy="2.6961e-06" iyz="0" izz="7.7967e-06"/></inertial>
    <visual><origin xyz="-0.001 -0.0258 0.0146" rpy="0 0 0"/><geometry><box size="0.02 0.049 0.023"/></geometry><material name="tip"/></visual>
    <collision><origin xyz="-0.001 -0.0258 0.0146" rpy="0 0 0"/><geometry><box size="0.021 0.05 0.024"/></geometry></collision>
  </link>
  <link name="index_tip_head">
    <inertial><origin xyz="0 0 0"/><mass value="1e-5"/><inertia ixx="1e-9" ixy="0" ixz="0" iyy="1e-9" iyz="0" izz="1e-9"/></inertial>
  </link>
  <link name="mcp_joint_2">
    <inertial><origin xyz="0.0018 0.0216 0.0151" rpy="0 0 0"/><mass value="0.0318125"/><inertia ixx="2.4840e-06" ixy="0" ixz="0" iyy="2.6961e-06" iyz="0" izz="2.1261e-06"/></inertial>
    <visual><origin xyz="0.0018 0.0216 0.0151" rpy="0 0 0"/><geometry><box size="0.02 0.018 0.023"/></geometry><material name="finger"/></visual>
    <collision><origin xyz="0.0018 0.0216 0.0151" rpy="0 0 0"/><geometry><box size="0.021 0.019 0.024"/></geometry></collision>
  </link>
  <link name="pip_2">
    <inertial><origin xyz="0.0045 -0.0006 -0.014" rpy="0 0 0"/><mass value="0.0318125"/><inertia ixx="2.6961e-06" ixy="0" ixz="0" iyy="2.5715e-06" iyz="0" izz="2.9294e-06"/></inertial>
    <visual><origin xyz="0.0045 -0.0006 -0.014" rpy="0 0 0"/><geometry><box size="0.022 0.023 0.02"/></geometry><material name="finger"/></visual>
    <collision><origin xyz="0.0045 -0.0006 -0.014" rpy="0 0 0"/><geometry><box size="0.023 0.024 0.021"/></geometry></collision>
  </link>
  <link name="dip_2">
    <inertial><origin xyz="-0.001 -0.0185 0.0149" rpy="0 0 0"/><mass value="0.0318125"/><inertia ixx="4.4140e-06" ixy="0" ixz="0" iyy="2.6961e-06" iyz="0" izz="4.0561e-06"/></inertial>
    <visual><origin xyz="-0.001 -0.0185 0.0149" rpy="0 0 0"/><geometry><box size="0.02 0.032 0.023"/></geometry><material name="finger"/></visual>
    <collision><origin xyz="-0.001 -0.0185 0.0149" rpy="0 0 0"/><geometry><box size="0.021 0.033 0.024"/></geometry></collision>
  </link>
  <link name="fingertip_2">
    <inertial><origin xyz="-0.001 -0.0259 0.0147" rpy="0 0 0"/><mass value="0.0318125"/><inertia ixx="8.1546e-06" ixy="0" ixz="0" iyy="2.6961e-06" iyz="0" izz="7.7967e-06"/></inertial>
    <visual><origin xyz="-0.001 -0.0259 0.0147" rpy="0 0 0"/><geometry><box size="0.02 0.049 0.023"/></geometry><material name="tip"/></visual>
    <collision><origin xyz="-0.001 -0.0259 0.0147" rpy="0 0 0"/><geometry><box size="0.021 0.05 0.024"/></geometry></collision>
  </link>
  <link name="middle_tip_head">
    <inertial><origin xyz="0 0 0"/><mass value="1e-5"/><inertia ixx="1e-9" ixy="0" ixz="0" iyy="1e-9" iyz="0" izz="1e-9"/></inertial>
  </link>
  <link name="mcp_joint_3">
    <inertial><origin xyz="0.0018 0.0216 0.0152" rpy="0 0 0"/><mass value="0.0318125"/><inertia ixx="2.4840e-06" ixy="0" ixz="0" iyy="2.6961e-06" iyz="0" izz="2.1261e-06"/></inertial>
    <visual><origin xyz="0.0018 0.0216 0.0152" rpy="0 0 0"/><geometry><box size="0.02 0.018 0.023"/></geometry><material name="finger"/></visual>
    <collision><origin xyz="0.0018 0.0216 0.0152" rpy="0 0 0"/><geometry><box size="0.021 0.019 0.024"/></geometry></collision>
  </link>
  <link name="pip_3">
    <inertial><origin xyz="0.0045 -0.0007 -0.014" rpy="0 0 0"/><mass value="0.0318125"/><inertia ixx="2.6961e-06" ixy="0" ixz="0" iyy="2.5715e-06" iyz="0" izz="2.9294e-06"/></inertial>
    <visual><origin xyz="0.0045 -0.0007 -0.014" rpy="0 0 0"/><geometry><box size="0.022 0.023 0.02"/></geometry><material name="finger"/></visual>
    <collision><origin xyz="0.0045 -0.0007 -0.014" rpy="0 0 0"/><geometry><box size="0.023 0.024 0.021"/></geometry></collision>
  </link>
  <link name="dip_3">
    <inertial><origin xyz="-0.001 -0.0185 0.015" rpy="0 0 0"/><mass value="0.0318125"/><inertia ixx="4.4140e-06" ixy="0" ixz="0" iyy="2.6961e-06" iyz="0" izz="4.0561e-06"/></inertial>
    <visual><origin xyz="-0.001 -0.0185 0.015" rpy="0 0 0"/><geometry><box size="0.02 0.032 0.023"/></geometry><material name="finger"/></visual>
    <collision><origin xyz="-0.001 -0.0185 0.015" rpy="0 0 0"/><geometry><box size="0.021 0.033 0.024"/></geometry></collision>
  </link>
  <link name="fingertip_3">
    <inertial><origin xyz="-0.001 -0.0259 0.0148" rpy="0 0 0"/><mass value="0.0318125"/><inertia ixx="8.1546e-06" ixy="0" ixz="0" iyy="2.6961e-06" iyz="0" izz="7.7967e-06"/></inertial>
    <visual><origin xyz="-0.001 -0.0259 0.0148" rpy="0 0 0"/><geometry><box size="0.02 0.049 0.023"/></geometry><material name="tip"/></visual>
    <collision><origin xyz="-0.001 -0.0259 0.0148" rpy="0 0 0"/><geometry><box size="0.021 0.05 0.024"/></geometry></collision>
  </link>
  <link name="ring_tip_head">
    <inertial><origin xyz="0 0 0"/><mass value="1e-5"/><inertia ixx="1e-9" ixy="0" ixz="0" iyy="1e-9" iyz="0" izz="1e-9"/></inertial>
  </link>
  <link name="pip_4">
    <inertial><origin xyz="-0.00025 0.0037 -0.0122" rpy="0 0 0"/><mass value="0.0318125"/><inertia ixx="1.9353e-06" ixy="0" ixz="0" iyy="2.7345e-06" iyz="0" izz="2.3316e-06"/></inertial>
    <visual><origin xyz="-0.00025 0.0037 -0.0122" rpy="0 0 0"/><geometry><box size="0.0233 0.016 0.02"/></geometry><material name="finger"/></visual>
    <collision><origin xyz="-0.00025 0.0037 -0.0122" rpy="0 0 0"/><geometry><box size="0.0243 0.017 0.021"/></geometry></collision>
  </link>
  <link name="thumb_pip">
    <inertial><origin xyz="0.0008 0.00025 -0.0074" rpy="0 0 0"/><mass value="0.0318125"/><inertia ixx="2.3316e-06" ixy="0" ixz="0" iyy="1.9353e-06" iyz="0" izz="2.7345e-06"/></inertial>
    <visual><origin xyz="0.0008 0.00025 -0.0074" rpy="0 0 0"/><geometry><box size="0.02 0.0233 0.016"/></geometry><material name="finger"/></visual>
    <collision><origin xyz="0.0008 0.00025 -0.0074" rpy="0 0 0"/><geometry><box size="0.021 0.0243 0.017"/></geometry></collision>
  </link>
  <link name="thumb_dip">
    <inertial><origin xyz="0.0008 0.0229 -0.01425" rpy="0 0 0"/><mass value="0.0318125"/><inertia ixx="6.6978e-06" ixy="0" ixz="0" iyy="2.7345e-06" iyz="0" izz="6.3015e-06"/></inertial>
    <visual><origin xyz="0.0008 0.0229 -0.01425" rpy="0 0 0"/><geometry><box size="0.02 0.043 0.0233"/></geometry><material name="finger"/></visual>
    <collision><origin xyz="0.0008 0.0229 -0.01425" rpy="0 0 0"/><geometry><box size="0.021 0.044 0.0243"/></geometry></collision>
  </link>
  <link name="thumb_fingertip">
    <inertial><origin xyz="-0.0008 -0.0303 -0.01445" rpy="0 0 0"/><mass value="0.0318125"/><inertia ixx="1.0484e-05" ixy="0" ixz="0" iyy="2.7345e-06" iyz="0" izz="1.0087e-05"/></inertial>
    <visual><origin xyz="-0.0008 -0.0303 -0.01445" rpy="0 0 0"/><geometry><box size="0.02 0.057 0.0233"/></geometry><material name="tip"/></visual>
    <collision><origin xyz="-0.0008 -0.0303 -0.01445" rpy="0 0 0"/><geometry><box size="0.021 0.058 0.0243"/></geometry></collision>
  </link>
  <link name="thumb_tip_head">
    <inertial><origin xyz="0 0 0"/><mass value="1e-5"/><inertia ixx="1e-9" ixy="0" ixz="0" iyy="1e-9" iyz="0" izz="1e-9"/></inertial>
  </link>
  <joint name="1" type="revolute">
    <parent link="palm_lower"/><child link="mcp_joint"/>
    <origin xyz="-0.007 0.023 -0.0187" rpy="1.5708 1.5708 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-0.314" upper="2.23" effort="0.95" velocity="8.48"/>
  </joint>
  <joint name="0" type="revolute">
    <parent link="mcp_joint"/><child link="pip"/>
    <origin xyz="-0.0122 0.0381 0.0145" rpy="-1.5708 0 1.5708"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-1.047" upper="1.047" effort="0.95" velocity="8.48"/>
  </joint>
  <joint name="2" type="revolute">
    <parent link="pip"/><child link="dip"/>
    <origin xyz="0.015 0.0143 -0.013" rpy="1.5708 -1.5708 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-0.506" upper="1.885" effort="0.95" velocity="8.48"/>
  </joint>
  <joint name="3" type="revolute">
    <parent link="dip"/><child link="fingertip"/>
    <origin xyz="0 -0.0361 0.0002" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-0.366" upper="2.042" effort="0.95" velocity="8.48"/>
  </joint>
  <joint name="index_tip_head_joint" type="fixed">
    <parent link="fingertip"/><child link="index_tip_head"/>
    <origin xyz="0 -0.048 0.015" rpy="0 0 0"/>
  </joint>
  <joint name="5" type="revolute">
    <parent link="palm_lower"/><child link="mcp_joint_2"/>
    <origin xyz="-0.0071 -0.0224 -0.0187" rpy="1.5708 1.5708 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-0.314" upper="2.23" effort="0.95" velocity="8.48"/>
  </joint>
  <joint name="4" type="revolute">
    <parent link="mcp_joint_2"/><child link="pip_2"/>
    <origin xyz="-0.0122 0.0381 0.0145" rpy="-1.5708 0 1.5708"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-1.047" upper="1.047" effort="0.95" velocity="8.48"/>
  </joint>
  <joint name="6" type="revolute">
    <parent link="pip_2"/><child link="dip_2"/>
    <origin xyz="0.015 0.0143 -0.013" rpy="1.5708 -1.5708 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-0.506" upper="1.885" effort="0.95" velocity="8.48"/>
  </joint>
  <joint name="7" type="revolute">
    <parent link="dip_2"/><child link="fingertip_2"/>
    <origin xyz="0 -0.0361 0.0002" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-0.366" upper="2.042" effort="0.95" velocity="8.48"/>
  </joint>
  <joint name="middle_tip_head_joint" type="fixed">
    <parent link="fingertip_2"/><child link="middle_tip_head"/>
    <origin xyz="0 -0.048 0.015" rpy="0 0 0"/>
  </joint>
  <joint name="9" type="revolute">
    <parent link="palm_lower"/><child link="mcp_joint_3"/>
    <origin xyz="-0.0071 -0.0678 -0.0187" rpy="1.5708 1.5708 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-0.314" upper="2.23" effort="0.95" velocity="8.48"/>
  </joint>
  <joint name="8" type="revolute">
    <parent link="mcp_joint_3"/><child link="pip_3"/>
    <origin xyz="-0.0122 0.0381 0.0145" rpy="-1.5708 0 1.5708"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-1.047" upper="1.047" effort="0.95" velocity="8.48"/>
  </joint>
  <joint name="10" type="revolute">
    <parent link="pip_3"/><child link="dip_3"/>
    <origin xyz="0.015 0.0143 -0.013" rpy="1.5708 -1.5708 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-0.506" upper="1.885" effort="0.95" velocity="8.48"/>
  </joint>
  <joint name="11" type="revolute">
    <parent link="dip_3"/><child link="fingertip_3"/>
    <origin xyz="0 -0.0361 0.0002" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-0.366" upper="2.042" effort="0.95" velocity="8.48"/>
  </joint>
  <joint name="ring_tip_head_joint" type="fixed">
    <parent link="fingertip_3"/><child link="ring_tip_head"/>
    <origin xyz="0 -0.048 0.015" rpy="0 0 0"/>
  </joint>
  <joint name="12" type="revolute">
    <parent link="palm_lower"/><child link="pip_4"/>
    <origin xyz="-0.0693 -0.0012 -0.0216" rpy="0 1.5708 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-0.349" upper="2.094" effort="0.95" velocity="8.48"/>
  </joint>
  <joint name="13" type="revolute">
    <parent link="pip_4"/><child link="thumb_pip"/>
    <origin xyz="0 0.0143 -0.013" rpy="1.5708 -1.5708 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-0.47" upper="2.443" effort="0.95" velocity="8.48"/>
  </joint>
  <joint name="14" type="revolute">
    <parent link="thumb_pip"/><child link="thumb_dip"/>
    <origin xyz="0 0.0145 -0.017" rpy="-1.5708 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-1.2" upper="1.9" effort="0.95" velocity="8.48"/>
  </joint>
  <joint name="15" type="revolute">
    <parent link="thumb_dip"/><child link="thumb_fingertip"/>
    <origin xyz="0 0.0466 0.0002" rpy="0 0 3.14159"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-1.34" upper="1.88" effort="0.95" velocity="8.48"/>
  </joint>
  <joint name="thumb_tip_head_joint" type="fixed">
    <parent link="thumb_fingertip"/><child link="thumb_tip_head"/>
    <origin xyz="0 -0.06 -0.015" rpy="0 0 0"/>
  </joint>
</robot>
