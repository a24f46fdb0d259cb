<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fracid_ros</name>
  <version>0.1.0</version>
  <description>Single-run relay identification of fractional-order TITO models with Haar wavelet operational matrices: numerical core, recorder, identifier and offline tools.</description>
  <maintainer email="team@fracid.dev">fracid team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- the demo runs the simulator and the controller and takes the shipped experiments;
       fracid with the option plant takes the exact elements of the built-in plants -->
  <exec_depend>trms_sim</exec_depend>
  <exec_depend>relay_pid</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- the report and validation figures of fracid -->
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- launch/g1_graph.launch.py, on a ROS 2 install -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>domain_coordinator</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
