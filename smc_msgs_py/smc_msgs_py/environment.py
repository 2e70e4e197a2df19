"""Process environment defaults every project process applies before rclpy starts.

DDS must never leave this machine unless the user says so: discovery is limited to
localhost (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) by default. A user who wants
another range sets the variable explicitly; we never override an explicit choice.
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping

__all__ = ["DEFAULTS", "apply_defaults"]

DEFAULTS = {
    "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
    "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp",
}


def apply_defaults(env: MutableMapping[str, str] | None = None) -> MutableMapping[str, str]:
    """Fill in the project's defaults where the variable is unset (or empty)."""
    target = os.environ if env is None else env
    for key, value in DEFAULTS.items():
        if not target.get(key):
            target[key] = value
    return target
