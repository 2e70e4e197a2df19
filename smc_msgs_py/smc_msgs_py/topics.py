"""Node and topic names every process of the project agrees on.

The data flow (see ``docs/runtime.md``)::

    reference --(/reference: preview)--> controller --(/controller/commands)--> plant
                                             ^                                    |
                                             +----------(/joint_states)-----------+

plus ``/controller/state`` (the controller's per-sample signals) and ``/plant/diagnostics``
(watchdog and command freshness). Names are absolute so that a node namespace given with
``--ros-args -r __ns:=...`` moves nodes without breaking the wiring only when remapped
explicitly; the project itself runs in the root namespace.

Nothing here imports ROS: the names are plain strings (the core and the tests use them too).
"""

from __future__ import annotations

__all__ = [
    "CONTROLLER_COMMANDS",
    "CONTROLLER_NODE",
    "CONTROLLER_STATE",
    "EXPERIMENT_TOPICS",
    "JOINT_STATES",
    "PLANT_DIAGNOSTICS",
    "PLANT_NODE",
    "RECORDER_NODE",
    "REFERENCE",
    "REFERENCE_NODE",
    "TOPIC_TYPES",
]

PLANT_NODE = "plant"
REFERENCE_NODE = "reference"
CONTROLLER_NODE = "controller"
RECORDER_NODE = "recorder"

JOINT_STATES = "/joint_states"
"""sensor_msgs/msg/JointState from the plant: position (rad), velocity (rad/s), effort (N m, applied motor
torque); header.stamp = the time the state holds at (ROS clock)."""

CONTROLLER_COMMANDS = f"/{CONTROLLER_NODE}/commands"
"""std_msgs/msg/Float64MultiArray, the controller's ``~/commands``: one value per plant input, the layout's
single dimension labelled with the unit (``layouts.COMMAND_UNIT_LABELS``)."""

CONTROLLER_STATE = f"/{CONTROLLER_NODE}/state"
"""std_msgs/msg/Float64MultiArray record (``layouts.CONTROLLER_STATE_FIELDS``), one per control step."""

REFERENCE = "/reference"
"""std_msgs/msg/Float64MultiArray reference preview (``layouts.PREVIEW_*``): stamped samples ahead of time."""

PLANT_DIAGNOSTICS = "/plant/diagnostics"
"""std_msgs/msg/Float64MultiArray record (``layouts.PLANT_DIAGNOSTICS_FIELDS``): watchdog and freshness."""

TOPIC_TYPES: dict[str, str] = {
    JOINT_STATES: "sensor_msgs/msg/JointState",
    CONTROLLER_COMMANDS: "std_msgs/msg/Float64MultiArray",
    CONTROLLER_STATE: "std_msgs/msg/Float64MultiArray",
    REFERENCE: "std_msgs/msg/Float64MultiArray",
    PLANT_DIAGNOSTICS: "std_msgs/msg/Float64MultiArray",
}
"""Every topic an experiment publishes, with its ROS type (``pkg/msg/Name``)."""

EXPERIMENT_TOPICS: tuple[str, ...] = tuple(TOPIC_TYPES)
"""What ``smc run`` asks the recorder to record."""
