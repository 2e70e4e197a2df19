<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>smc_control</name>
  <version>0.1.0</version>
  <description>Sliding-mode control laws, Levant differentiator, offline simulator, controller and recorder nodes, and the smc command.</description>
  <!-- a placeholder: the project has no public mail address yet (.invalid, RFC 2606, never delivers) -->
  <maintainer email="maintainers@smc-actuators.invalid">smc-actuators maintainers</maintainer>
  <license file="LICENSE">Apache-2.0</license>
  <!-- every dependency by its rosdep key; tests/test_packages.py checks them against the code's imports. The
       python3-*-pip keys that rosdistro lacks are defined in ros2_ws/rosdep.yaml (README: "On a full ROS 2 Jazzy
       install") -->
  <exec_depend>smc_msgs_py</exec_depend>
  <exec_depend>smc_plant_sim</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-ruamel.yaml</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-optuna-pip</exec_depend>
  <exec_depend>python3-distributed-pip</exec_depend>
  <exec_depend>python3-foxglove-sdk-pip</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <!-- the launch file (launch/egr_benchmark.launch.py), and the `ros2 launch` command that runs it -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ros2launch</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
