"""The recorder's parameters that ``smc run --param recorder.NAME=VALUE`` sets (the others are the run's own).

- ``max_bag_bytes``: the bag's budget; the recorder stops at it with a clear line (exit 4).
- ``max_message_bytes``: the largest message recorded; a larger one is refused and counted.
"""

from __future__ import annotations

from smc_msgs_py.schema import FieldSpec

__all__ = ["DEFAULT_MAX_BAG_BYTES", "DEFAULT_MAX_MESSAGE_BYTES", "MAX_BAG_BYTES_RANGE", "MAX_MESSAGE_BYTES_RANGE",
           "recorder_parameter_specs"]

DEFAULT_MAX_BAG_BYTES = 2 * 1024**3
MAX_BAG_BYTES_RANGE = (64 * 1024, 2**50)
DEFAULT_MAX_MESSAGE_BYTES = 256 * 1024
MAX_MESSAGE_BYTES_RANGE = (1024, 2**31 - 1)


def recorder_parameter_specs() -> dict[str, FieldSpec]:
    """The recorder's parameters ``smc run --param recorder.NAME=VALUE`` sets (the others are the run's own)."""
    return {
        "max_bag_bytes": FieldSpec("max_bag_bytes", int, DEFAULT_MAX_BAG_BYTES, *MAX_BAG_BYTES_RANGE,
                                   "bytes", "the bag's budget", None, True),
        "max_message_bytes": FieldSpec("max_message_bytes", int, DEFAULT_MAX_MESSAGE_BYTES,
                                       *MAX_MESSAGE_BYTES_RANGE, "bytes", "largest message recorded", None,
                                       True),
    }
