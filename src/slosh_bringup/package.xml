<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>slosh_bringup</name>
  <version>0.1.0</version>
  <description>Bring-up of the slosh bench: the node graph, its launch file and the shared, rig and simulation parameter files</description>
  <maintainer email="bench@slosh-bench.org">Slosh bench team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>slosh_common</exec_depend>
  <exec_depend>hexapod_driver</exec_depend>
  <exec_depend>slosh_controller</exec_depend>
  <exec_depend>slosh_sim</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
