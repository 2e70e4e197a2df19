<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>smc_plant_sim</name>
  <version>0.1.0</version>
  <description>Simulated mechatronic actuators (EGR valve, series elastic actuator, spherical motor), reference trajectories, and their ROS 2 nodes.</description>
  <!-- a placeholder: the project has no public mail address yet (.invalid, RFC 2606, never delivers) -->
  <maintainer email="maintainers@smc-actuators.invalid">smc-actuators maintainers</maintainer>
  <license file="LICENSE">Apache-2.0</license>
  <!-- every dependency by its rosdep key; tests/test_packages.py checks them against the code's imports -->
  <exec_depend>smc_msgs_py</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
