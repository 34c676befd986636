<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>active_controller</name>
  <version>0.1.0</version>
  <description>Discretised dynamic output-feedback controller node commanding tendon or brace actuators.</description>
  <maintainer email="maintainers@hybrid-structural-control.invalid">Hybrid structural control maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>hybrid_common</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
