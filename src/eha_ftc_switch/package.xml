<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>eha_ftc_switch</name>
  <version>0.1.0</version>
  <description>The seed's flag switch (Nahian et al. 2016, Section 4, Fig. 6): controller feedback from the position sensor or, once the fault flag is set, from the observer's estimate; stale, non-finite and observer-loss rules; the ftc_switch node.</description>
  <maintainer email="maintainers@eha-ftc.invalid">eha-ftc maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>eha_common</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
