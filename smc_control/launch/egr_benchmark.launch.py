"""The EGR benchmark through the nodes: ``ros2 launch smc_control egr_benchmark.launch.py [ARG:=VALUE ...]``.

Arguments: ``namespace`` (default: none; every node and topic of the bench moves under it, so benches in
different namespaces share a domain without mixing), ``plant`` (``egr``), ``law`` (``super_twisting``),
``surface`` (``s2``), ``trajectory`` (``egr_benchmark``), ``bag_path`` (default
``runs/egr_benchmark_<date>-<time>`` under the working directory).

Starts the recorder (the bench's own topics, relative names resolved in its namespace, into ``bag_path``), the
plant, the controller and the reference. The reference waits for two subscriptions to ``reference`` (controller
and recorder) before it fixes the experiment time origin, so the bag holds the whole run.

The experiment is one whole: when ANY node exits (a refused ``law:=nonsense`` makes the controller exit 2 at
start-up, a crash, Ctrl-C), launch's on-exit handler shuts the whole launch down, so every other node gets
SIGINT and the recorder closes the bag (``metadata.yaml`` with the counts). Nothing runs on with a loop that
cannot close. DDS discovery stays on this machine (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) unless the
variable is already set.

Needs a full ROS 2 Jazzy install (``launch``, ``launch_ros``). Without one, ``smc run`` (``--namespace``,
``--law``, ...) starts the same four processes with the same rules (docs/runtime.md).
"""

import time

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, RegisterEventHandler, SetEnvironmentVariable, Shutdown
from launch.event_handlers import OnProcessExit
from launch.substitutions import EnvironmentVariable, LaunchConfiguration
from launch_ros.actions import Node

from smc_msgs_py import topics

ARGUMENTS = {
    "namespace": ("", "ROS namespace of the whole bench (empty: the root namespace)"),
    "plant": ("egr", "plant model"),
    "law": ("super_twisting", "control law"),
    "surface": ("s2", "sliding surface"),
    "trajectory": ("egr_benchmark", "reference trajectory"),
    "bag_path": (time.strftime("runs/egr_benchmark_%Y%m%d-%H%M%S"), "bag folder the recorder creates (must not exist)"),
}


def generate_launch_description() -> LaunchDescription:
    arg = {name: LaunchConfiguration(name) for name in ARGUMENTS}
    ns = arg["namespace"]
    nodes = [
        Node(package="smc_control", executable="recorder", name="recorder", namespace=ns, output="screen",
             parameters=[{"bag_path": arg["bag_path"],
                          "topics": [topics.relative(t) for t in topics.EXPERIMENT_TOPICS]}]),
        Node(package="smc_plant_sim", executable="plant", name="plant", namespace=ns, output="screen",
             parameters=[{"plant": arg["plant"]}]),
        Node(package="smc_control", executable="controller", name="controller", namespace=ns, output="screen",
             parameters=[{"plant": arg["plant"], "law": arg["law"], "surface": arg["surface"]}]),
        Node(package="smc_plant_sim", executable="reference", name="reference", namespace=ns, output="screen",
             parameters=[{"plant": arg["plant"], "trajectory": arg["trajectory"], "wait_subscribers": 2}]),
    ]
    # any node's exit ends the experiment: the others get SIGINT, the recorder closes the bag
    on_exit = [RegisterEventHandler(OnProcessExit(target_action=node, on_exit=[
        Shutdown(reason="a node of the experiment exited: the whole experiment stops")])) for node in nodes]
    return LaunchDescription(
        [
            # keep an explicit choice, else LOCALHOST
            SetEnvironmentVariable(
                "ROS_AUTOMATIC_DISCOVERY_RANGE",
                EnvironmentVariable("ROS_AUTOMATIC_DISCOVERY_RANGE", default_value="LOCALHOST"),
            ),
            *(DeclareLaunchArgument(name, default_value=default, description=text)
              for name, (default, text) in ARGUMENTS.items()),
            *nodes,
            *on_exit,
        ]
    )
