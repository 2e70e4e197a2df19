"""Start-up check of a node's parameter overrides: an entry that names no parameter of the node is refused.

ROS 2 ignores an override (``--ros-args -p`` or a ``--params-file`` entry for the node) that the node never
declares, so a misspelt gain would run silently with its default. The project's nodes call
:func:`refuse_unknown_overrides` after declaring everything: the process then ends with exit code 2 and one line
naming the entries (:func:`smc_msgs_py.node_util.run_node` turns the ParameterError into that). Invalid values of
declared parameters are refused by :func:`smc_msgs_py.ros_params.declare_specs` already.
"""

from __future__ import annotations

from typing import Any

from smc_msgs_py.schema import ParameterError

__all__ = ["refuse_unknown_overrides", "unknown_overrides"]


def unknown_overrides(node: Any) -> list[str]:
    """Names given to the node at start-up that it has not declared (sorted)."""
    overrides = getattr(node, "_parameter_overrides", {}) or {}
    return sorted(name for name in overrides if not node.has_parameter(name))


def refuse_unknown_overrides(node: Any) -> None:
    """ParameterError naming every override the node does not declare."""
    unknown = unknown_overrides(node)
    if unknown:
        raise ParameterError(f"{node.get_name()}: unknown parameter(s) {', '.join(unknown)} given at start-up "
                             "(parameters file or -p); not a parameter of this node")
