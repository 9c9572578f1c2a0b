<?xml version="1.0"?>
<!-- umm 6-DOF underwater arm: a plausible electric work-class arm (yaw, shoulder pitch, elbow pitch,
     wrist roll, wrist pitch, tool roll), links as aluminium cylinders slightly heavier than the water they
     displace. Uniform-cylinder inertias about the centre of mass. Hydrodynamics: arm6_hydro.yaml. -->
<robot name="arm6">
  <link name="base_link"/>
  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14159" upper="3.14159" effort="200" velocity="3"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0 0 0.075" rpy="0 0 0"/>
      <mass value="1.3"/>
      <inertia ixx="0.00309562" ixy="0" ixz="0" iyy="0.00309562" iyz="0" izz="0.00131625"/>
    </inertial>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0.15" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.14159" upper="3.14159" effort="200" velocity="3"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.2 0 0" rpy="0 0 0"/>
      <mass value="2.6"/>
      <inertia ixx="0.00208" ixy="0" ixz="0" iyy="0.0357067" iyz="0" izz="0.0357067"/>
    </inertial>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.14159" upper="3.14159" effort="200" velocity="3"/>
  </joint>
  <link name="link3">
    <inertial>
      <origin xyz="0.175 0 0" rpy="0 0 0"/>
      <mass value="1.8"/>
      <inertia ixx="0.0011025" ixy="0" ixz="0" iyy="0.0189262" iyz="0" izz="0.0189262"/>
    </inertial>
  </link>
  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0.35 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3.14159" upper="3.14159" effort="200" velocity="3"/>
  </joint>
  <link name="link4">
    <inertial>
      <origin xyz="0.05 0 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.000225" ixy="0" ixz="0" iyy="0.000529167" iyz="0" izz="0.000529167"/>
    </inertial>
  </link>
  <joint name="joint5" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0.1 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.14159" upper="3.14159" effort="200" velocity="3"/>
  </joint>
  <link name="link5">
    <inertial>
      <origin xyz="0.05 0 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.000225" ixy="0" ixz="0" iyy="0.000529167" iyz="0" izz="0.000529167"/>
    </inertial>
  </link>
  <joint name="joint6" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0.1 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3.14159" upper="3.14159" effort="200" velocity="3"/>
  </joint>
  <link name="link6">
    <inertial>
      <origin xyz="0.04 0 0" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="9.375e-05" ixy="0" ixz="0" iyy="0.000206875" iyz="0" izz="0.000206875"/>
    </inertial>
  </link>
  <joint name="tool_joint" type="fixed">
    <parent link="link6"/>
    <child link="tool"/>
    <origin xyz="0.08 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tool"/>
</robot>
