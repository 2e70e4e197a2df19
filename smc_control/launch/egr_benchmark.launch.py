"""The EGR benchmark through the nodes: ``ros2 launch smc_control egr_benchmark.launch.py [bag_path:=DIR]``.

Starts the plant (``egr``), the reference (``egr_benchmark``), the controller (super-twisting on the surface S2,
both changeable with ``law:=`` / ``surface:=``) and the recorder (every topic, into ``bag_path``; by default
``runs/egr_benchmark_<date>-<time>`` under the working directory). Stop with Ctrl-C: the recorder closes the bag.

The reference waits for two subscriptions to ``/reference`` (controller and recorder) before it fixes the
experiment time origin, so the bag holds the whole run. DDS discovery stays on this machine
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) unless the variable is already set.

Needs a full ROS 2 Jazzy install (``launch``, ``launch_ros``). Without one, ``smc demo`` / ``smc run`` start the
same four processes (docs/runtime.md).
"""

import time

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, SetEnvironmentVariable
from launch.substitutions import EnvironmentVariable, LaunchConfiguration
from launch_ros.actions import Node

PLANT = "egr"
TRAJECTORY = "egr_benchmark"


def generate_launch_description() -> LaunchDescription:
    bag_path = LaunchConfiguration("bag_path")
    law = LaunchConfiguration("law")
    surface = LaunchConfiguration("surface")
    return LaunchDescription(
        [
            # keep an explicit choice, else LOCALHOST
            SetEnvironmentVariable(
                "ROS_AUTOMATIC_DISCOVERY_RANGE",
                EnvironmentVariable("ROS_AUTOMATIC_DISCOVERY_RANGE", default_value="LOCALHOST"),
            ),
            DeclareLaunchArgument(
                "bag_path",
                default_value=time.strftime("runs/egr_benchmark_%Y%m%d-%H%M%S"),
                description="bag folder the recorder creates (must not exist)",
            ),
            DeclareLaunchArgument("law", default_value="super_twisting", description="control law"),
            DeclareLaunchArgument("surface", default_value="s2", description="sliding surface"),
            Node(
                package="smc_control",
                executable="recorder",
                name="recorder",
                output="screen",
                parameters=[{"bag_path": bag_path}],
            ),
            Node(
                package="smc_plant_sim",
                executable="plant",
                name="plant",
                output="screen",
                parameters=[{"plant": PLANT}],
            ),
            Node(
                package="smc_control",
                executable="controller",
                name="controller",
                output="screen",
                parameters=[{"plant": PLANT, "law": law, "surface": surface}],
            ),
            Node(
                package="smc_plant_sim",
                executable="reference",
                name="reference",
                output="screen",
                parameters=[{"plant": PLANT, "trajectory": TRAJECTORY, "wait_subscribers": 2}],
            ),
        ]
    )
