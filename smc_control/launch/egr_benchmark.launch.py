"""The EGR benchmark through the nodes: ``ros2 launch smc_control egr_benchmark.launch.py [ARG:=VALUE ...]``.

Arguments: ``namespace`` (default: none; every node and topic of the bench moves under it, so benches in
different namespaces share a domain without mixing), ``plant`` (``egr``), ``law`` (``super_twisting``),
``surface`` (``s2``), ``trajectory`` (``egr_benchmark``), ``bag_path`` (default
``runs/egr_benchmark_<date>-<time>`` under the working directory). ``plant``, ``law``, ``surface`` and
``trajectory`` take the registered names only (``--show-args`` lists them): launch refuses any other value before
a node starts (``law:=nonsense``: exit 1). ``live`` (``false`` or ``true``) starts the live view too (the
``live`` node, docs/live.md: the Foxglove WebSocket protocol) on ``live_address``:``live_port`` (default
127.0.0.1:8765, loopback unless another address is named).

Starts the recorder (the bench's own topics, relative names resolved in its namespace, into ``bag_path``), the
plant, the controller and the reference (and, with ``live:=true``, the live node). The reference waits for two
subscriptions to ``reference`` (controller and recorder) before it fixes the experiment time origin, so the bag
holds the whole run.

The experiment is one whole: when ANY of its nodes exits (a crash, a refused parameter, Ctrl-C), the whole launch
shuts down, so every other node gets SIGINT and the recorder closes the bag (``metadata.yaml`` with the counts).
Nothing runs on with a loop that cannot close. The live node is no part of the loop: its exit ends nothing. A node
that exits with a non-zero code (a parameter refused at start-up exits 2) fails the launch: ``ros2 launch`` logs
"node 'NAME' exited with code N" and exits 1. DDS discovery stays on this machine
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) unless the variable is already set.

The file imports only ``launch``, ``launch_ros`` and the standard library, so it loads on any ROS install with the
packages' prefix alone (``AMENT_PREFIX_PATH=.venv``, no colcon, the project's modules not on the path): the
accepted names, the recorded topics and the live view's defaults come from ``names.json``, installed beside it
(written from the project's registries by ``python tests/test_launch.py``; ``tests/test_launch.py`` fails when it
is stale). Without a ROS install, ``smc run`` (``--namespace``, ``--law``, ``--live``, ...) starts the same
processes with the same rules
(docs/runtime.md).
"""

import json
import time
from pathlib import Path

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, RegisterEventHandler, SetEnvironmentVariable, Shutdown
from launch.conditions import IfCondition
from launch.event_handlers import OnProcessExit
from launch.substitutions import EnvironmentVariable, LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

NAMES = json.loads(Path(__file__).with_name("names.json").read_text())
CHOICES: dict = {**NAMES["choices"], "live": ["false", "true"]}
LIVE: dict = NAMES["live"]

ARGUMENTS = {
    "namespace": ("", "ROS namespace of the whole bench (empty: the root namespace)"),
    "plant": ("egr", "plant model"),
    "law": ("super_twisting", "control law"),
    "surface": ("s2", "sliding surface"),
    "trajectory": ("egr_benchmark", "reference trajectory"),
    "bag_path": (time.strftime("runs/egr_benchmark_%Y%m%d-%H%M%S"), "bag folder the recorder creates (must not exist)"),
    "live": ("false", "start the live view (Foxglove WebSocket protocol) beside the bench"),
    "live_address": (LIVE["address"], "address the live view listens on (loopback unless named)"),
    "live_port": (str(LIVE["port"]), "TCP port of the live view (0: any free port, logged)"),
}


def stop_experiment(name: str):
    """The handler of node ``name``'s exit: the whole launch stops. A clean exit shuts it down (exit 0); a non-zero
    exit raises, which is launch's way to a failed run: ``LaunchService.run`` logs the message, shuts everything
    down as ``Shutdown`` does and returns 1, the exit code of ``ros2 launch``."""

    def on_exit(event, context):
        if event.returncode != 0:
            raise RuntimeError(f"node '{name}' exited with code {event.returncode}: the experiment stops")
        return [Shutdown(reason=f"node '{name}' exited: the whole experiment stops")]

    return on_exit


def generate_launch_description() -> LaunchDescription:
    arg = {name: LaunchConfiguration(name) for name in ARGUMENTS}

    def node(package: str, name: str, parameters: dict) -> Node:
        return Node(package=package, executable=name, name=name, namespace=arg["namespace"], output="screen",
                    parameters=[parameters])

    nodes = {
        "recorder": node("smc_control", "recorder", {"bag_path": arg["bag_path"], "topics": NAMES["recorder_topics"]}),
        "plant": node("smc_plant_sim", "plant", {"plant": arg["plant"]}),
        "controller": node("smc_control", "controller",
                           {"plant": arg["plant"], "law": arg["law"], "surface": arg["surface"]}),
        "reference": node("smc_plant_sim", "reference",
                          {"plant": arg["plant"], "trajectory": arg["trajectory"], "wait_subscribers": 2}),
    }
    # any node's exit ends the experiment: the others get SIGINT, the recorder closes the bag
    on_exit = [RegisterEventHandler(OnProcessExit(target_action=n, on_exit=stop_experiment(name)))
               for name, n in nodes.items()]
    # the live view watches the bench; its exit ends nothing
    live = Node(package="smc_control", executable="live", name="live", namespace=arg["namespace"], output="screen",
                condition=IfCondition(arg["live"]),
                parameters=[{"address": arg["live_address"], "port": ParameterValue(arg["live_port"], value_type=int)}])
    return LaunchDescription(
        [
            # keep an explicit choice, else LOCALHOST
            SetEnvironmentVariable(
                "ROS_AUTOMATIC_DISCOVERY_RANGE",
                EnvironmentVariable("ROS_AUTOMATIC_DISCOVERY_RANGE", default_value="LOCALHOST"),
            ),
            *(DeclareLaunchArgument(name, default_value=default, description=text, choices=CHOICES.get(name))
              for name, (default, text) in ARGUMENTS.items()),
            *nodes.values(),
            live,
            *on_exit,
        ]
    )
