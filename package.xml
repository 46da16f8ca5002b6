<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>piezo_bench</name>
  <version>0.1.0</version>
  <description>
    Virtual test bench for piezoelectric energy harvesting in vehicle suspensions: ISO 8608 road,
    quarter car, PE two-port transducer (LPEM with Prandtl-Ishlinskii hysteresis), resistive
    harvester, UTM excitation, dSpace-style measurement chain and efficiency monitor as ROS 2 nodes.
  </description>
  <maintainer email="piezo-bench@example.org">piezo_bench developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <!-- rosbags, foxglove-sdk, dask, distributed and pyarrow have no rosdep key for Ubuntu
       24.04 (rosdistro's rosdep/python.yaml): the README's full-install section installs
       them with pip. -->
  <!-- the launch files -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ros2launch</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <!-- the live view's protocol tests read it as a Foxglove client would, and the sweep
       tests watch the local cluster's processes; mcap (the exported file's reader) has no
       rosdep key: pip, as the README's full-install section says -->
  <test_depend>python3-websockets</test_depend>
  <test_depend>python3-psutil</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
