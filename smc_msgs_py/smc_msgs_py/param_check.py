"""Start-up check of a node's parameter overrides: an entry that names no parameter of the node is warned about.

ROS 2 ignores an override (``--ros-args -p`` or a ``--params-file`` entry for the node, a ``/**`` section
included) that the node never declares; a node of this project does the same, as every ROS node does, but says
so: :func:`warn_unknown_overrides`, called after declaring everything, logs ONE warning naming every such entry,
so a misspelt gain does not run silently with its default. Invalid values of declared parameters still refuse
start-up (:func:`smc_msgs_py.ros_params.declare_specs`: exit code 2, one line). ``smc run --params-file`` checks a
file against the experiment's nodes before starting any (``smc_control.runtime.spec``).
"""

from __future__ import annotations

from typing import Any

from smc_msgs_py.rclpy_private import parameter_overrides

__all__ = ["unknown_overrides", "warn_unknown_overrides"]


def unknown_overrides(node: Any) -> list[str]:
    """Names given to the node at start-up that it has not declared (sorted)."""
    return sorted(name for name in parameter_overrides(node) if not node.has_parameter(name))


def warn_unknown_overrides(node: Any) -> list[str]:
    """Log one warning naming every override the node does not declare (ignored, as ROS ignores them)."""
    unknown = unknown_overrides(node)
    if unknown:
        node.get_logger().warning(f"ignoring parameter(s) {', '.join(unknown)} given at start-up (parameters file "
                                  "or -p): not parameters of this node")
    return unknown
