<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hexo_can_bridge</name>
  <version>0.1.0</version>
  <description>SocketCAN bridge of the HEXO exoskeleton: decodes the bus with cantools from a DBC, publishes joint/IMU/force/shoe data, encodes signed joint references into command frames through a motion envelope, with sensor interlocks and a latched safe stop (signed operator reset).</description>
  <maintainer email="hexo@example.org">HEXO motion team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>hexo_msgs</exec_depend>
  <exec_depend>hexo_common</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-can</exec_depend>
  <exec_depend>python3-cantools</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
