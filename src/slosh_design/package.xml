<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>slosh_design</name>
  <version>0.1.0</version>
  <description>Design toolchain of the slosh bench: design model, identification, LFT, weights, mu and fixed-order synthesis, analysis, export (no rclpy)</description>
  <maintainer email="bench@slosh-bench.org">Slosh bench team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>slosh_common</exec_depend>
  <exec_depend>slosh_model</exec_depend>
  <exec_depend>slosh_controller</exec_depend>
  <exec_depend>slosh_sim</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
