<?xml version="1.0"?>
<!-- The paper's 3-DOF PUMA-like underwater arm (Filaretov et al. 2021, section 6; NOTES.md section 5).
     joint1 about +z at the base; link1 along +z (0.05 m); joint2 about +y at the tip of link1;
     link2 along +x (0.5 m); joint3 about +y at the tip of link2; link3 along +x (0.5 m); tool at its tip.
     Zero configuration: links 2 and 3 horizontal along +x. Inertias about the centre of mass,
     "axial" = the link's own axis. Hydrodynamics: paper_arm_hydro.yaml. -->
<robot name="paper_arm">
  <link name="base_link"/>
  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14159" upper="3.14159" effort="100" velocity="5"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0 0 0.025" rpy="0 0 0"/>
      <mass value="0.4"/>
      <inertia ixx="4e-4" ixy="0" ixz="0" iyy="4e-4" iyz="0" izz="6e-4"/>
    </inertial>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0.05" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.14159" upper="3.14159" effort="100" velocity="5"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.25 0 0" rpy="0 0 0"/>
      <mass value="3.925"/>
      <inertia ixx="5e-3" ixy="0" ixz="0" iyy="8.4e-2" iyz="0" izz="8.4e-2"/>
    </inertial>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.5 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.14159" upper="3.14159" effort="100" velocity="5"/>
  </joint>
  <link name="link3">
    <inertial>
      <origin xyz="0.25 0 0" rpy="0 0 0"/>
      <mass value="3.925"/>
      <inertia ixx="5e-3" ixy="0" ixz="0" iyy="8.4e-2" iyz="0" izz="8.4e-2"/>
    </inertial>
  </link>
  <joint name="tool_joint" type="fixed">
    <parent link="link3"/>
    <child link="tool"/>
    <origin xyz="0.5 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tool"/>
</robot>
