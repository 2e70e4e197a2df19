"""Node and topic names every process of the project agrees on.

The data flow (see ``docs/runtime.md``, which has the table of every topic with its type and QoS)::

    reference --(reference: preview)--> controller --(controller/commands)--> plant
                                            ^                                   |
                                            +----------(joint_states)-----------+

plus ``controller/state`` (the controller's per-sample signals), ``plant/diagnostics`` (watchdog and command
freshness), the nodes' ``~/input_faults`` counts and the standard ``/diagnostics``.

Names (ROS 2 naming conventions): every node uses **relative** names, resolved in its own namespace, so that
``--ros-args -r __ns:=/bench1`` on every node (or ``smc run --namespace bench1``, or the launch file's
``namespace:=``) moves a whole bench and its loop stays closed. The controller publishes ``~/commands`` and
``~/state`` (private names: they follow the node's name, the ros2_control convention); the plant's command input
is the relative name of its ``command_topic`` parameter (default :data:`COMMAND_INPUT`, i.e. the controller
named ``controller`` in the same namespace), which a remap (``-r controller/commands:=st_ctrl/commands``) or the
parameter points at any controller. ``/diagnostics`` is absolute, as the diagnostics convention wants (one
aggregator for a whole system), and ``/clock`` too (the lockstep mode: one bench per domain).

The constants below are the names **resolved in the root namespace** (what a bench without a namespace records,
and what bag readers look for); :func:`relative` gives the name a node uses and :func:`in_namespace` the name in
a bench's namespace.

Nothing here imports ROS: the names are plain strings (the core and the tests use them too).
"""

from __future__ import annotations

import re
from collections.abc import Iterable

__all__ = [
    "COMMAND_INPUT",
    "CONTROLLER_COMMANDS",
    "CONTROLLER_NODE",
    "CONTROLLER_STATE",
    "DIAGNOSTICS",
    "EXPERIMENT_TOPICS",
    "JOINT_STATES",
    "PLANT_DIAGNOSTICS",
    "PLANT_NODE",
    "RECORDER_NODE",
    "REFERENCE",
    "REFERENCE_NODE",
    "TOPIC_TYPES",
    "bench_namespaces",
    "check_namespace",
    "in_namespace",
    "node_fqn",
    "relative",
]

PLANT_NODE = "plant"
REFERENCE_NODE = "reference"
CONTROLLER_NODE = "controller"
RECORDER_NODE = "recorder"

JOINT_STATES = "/joint_states"
"""sensor_msgs/msg/JointState from the plant (relative ``joint_states``): position (rad), velocity (rad/s), effort
(N m, applied motor torque); header.stamp = the time the state holds at (ROS clock)."""

CONTROLLER_COMMANDS = f"/{CONTROLLER_NODE}/commands"
"""std_msgs/msg/Float64MultiArray, the controller's ``~/commands``: one value per plant input, the layout's first
dimension labelled with the unit (``layouts.COMMAND_UNIT_LABELS``), its second with the stamp of the sample the
command answers (``layouts.COMMAND_STAMP_PREFIX``). The plant also takes a plain array
without a layout (``ros2 topic pub``, a ros2_control forward command controller): one value per input, in its
``input_mode`` unit."""

COMMAND_INPUT = f"{CONTROLLER_NODE}/commands"
"""The plant's ``command_topic`` default: the ``~/commands`` of the controller named ``controller`` beside it."""

CONTROLLER_STATE = f"/{CONTROLLER_NODE}/state"
"""std_msgs/msg/Float64MultiArray record (``layouts.CONTROLLER_STATE_FIELDS``), one per control step."""

REFERENCE = "/reference"
"""std_msgs/msg/Float64MultiArray reference preview (``layouts.PREVIEW_*``): stamped samples ahead of time."""

PLANT_DIAGNOSTICS = "/plant/diagnostics"
"""std_msgs/msg/Float64MultiArray record (``layouts.PLANT_DIAGNOSTICS_FIELDS``): watchdog and freshness; the
plant's ``~/diagnostics``."""

DIAGNOSTICS = "/diagnostics"
"""diagnostic_msgs/msg/DiagnosticArray, 1 Hz from the plant and the controller (absolute: the ROS convention)."""

TOPIC_TYPES: dict[str, str] = {
    JOINT_STATES: "sensor_msgs/msg/JointState",
    CONTROLLER_COMMANDS: "std_msgs/msg/Float64MultiArray",
    CONTROLLER_STATE: "std_msgs/msg/Float64MultiArray",
    REFERENCE: "std_msgs/msg/Float64MultiArray",
    PLANT_DIAGNOSTICS: "std_msgs/msg/Float64MultiArray",
}
"""Every topic an experiment publishes for its record, with its ROS type (``pkg/msg/Name``)."""

EXPERIMENT_TOPICS: tuple[str, ...] = tuple(TOPIC_TYPES)
"""What ``smc run`` asks the recorder to record (as relative names: :func:`relative`)."""

_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def relative(topic: str) -> str:
    """The relative form of a root-namespace name (``/joint_states`` -> ``joint_states``): what a node uses."""
    return topic.lstrip("/")


def check_namespace(namespace: str) -> str:
    """``namespace`` in canonical form (``''``/``'/'`` -> ``'/'``, ``'a/b'`` -> ``'/a/b'``); ValueError naming it
    if a token is not a ROS name token (letters, digits, underscores, not starting with a digit)."""
    text = namespace.strip()
    tokens = [t for t in text.strip("/").split("/")] if text.strip("/") else []
    bad = [t for t in tokens if not _TOKEN.fullmatch(t)]
    if bad or "//" in text:
        raise ValueError(f"namespace {namespace!r}: each part must be letters, digits or '_', not starting with a "
                         "digit (e.g. bench1 or lab/bench1)")
    return "/" + "/".join(tokens)


def in_namespace(topic: str, namespace: str = "/") -> str:
    """A root-namespace name as it resolves in ``namespace`` (``/joint_states``, ``/a`` -> ``/a/joint_states``)."""
    ns = check_namespace(namespace)
    return ("" if ns == "/" else ns) + "/" + relative(topic)


def node_fqn(node: str, namespace: str = "/") -> str:
    """The fully qualified name of a node in ``namespace`` (``plant``, ``/a`` -> ``/a/plant``)."""
    return in_namespace(node, namespace)


def bench_namespaces(topic_names: Iterable[str]) -> list[str]:
    """The namespaces of the benches whose samples are among ``topic_names`` (each ``NS/joint_states``), sorted."""
    tail = JOINT_STATES
    out = set()
    for name in topic_names:
        if name == tail:
            out.add("/")
        elif name.endswith(tail):
            out.add(name[: -len(tail)])
    return sorted(out)
