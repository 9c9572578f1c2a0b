<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>umm_observer</name>
  <version>0.2.0</version>
  <description>Per-joint diagnostic sliding-mode observers of the unmodelled drive torque</description>
  <maintainer email="maintainers@umm-robotics.org">umm maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>umm_common</exec_depend>
  <exec_depend>umm_dynamics</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>umm_sim</test_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
