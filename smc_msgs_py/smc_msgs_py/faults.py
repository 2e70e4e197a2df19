"""Counting refused and clamped inputs of a node, logging them at a bounded rate, and their record layout.

Every subscriber of the project's nodes checks what it receives (:mod:`smc_msgs_py.conversions`); what it
refuses or clamps is counted here by reason and published as a record on the node's ``~/input_faults`` topic
(:data:`INPUT_FAULT_TOPICS`), so that a test, ``ros2 topic echo`` or the soak bench sees the counts.

Record layout (the records of :mod:`smc_msgs_py.layouts`: one ``layout.dim`` entry per field, label = name,
size, stride = offset): ``stamp_s`` (node clock, s), ``total`` (all faults so far), then one count per reason,
named ``<topic kind>:<reason>`` (for example ``commands:wrong_unit``, ``joint_states:stamp_future``).

Logging (a choice made here): at most one line per reason every ``log_interval_s`` (default 5 s), carrying the
number of faults of that reason since the previous line; the first fault of a reason is logged at once. So a
flood of bad messages costs a few log lines, never one per message. Pure Python: no ROS import.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

from smc_msgs_py.layouts import Field, RecordLayout

__all__ = ["INPUT_FAULT_TOPICS", "LOG_INTERVAL_S", "InputFaults", "input_faults_layout"]

INPUT_FAULT_TOPICS: dict[str, str] = {
    "plant": "/plant/input_faults",
    "controller": "/controller/input_faults",
}
"""Node -> the topic its input fault counts are published on (std_msgs/Float64MultiArray record)."""

LOG_INTERVAL_S = 5.0


def input_faults_layout(keys: Sequence[str]) -> RecordLayout:
    """``stamp_s``, ``total`` and one field per fault key."""
    return RecordLayout([Field("stamp_s", 1, "s"), Field("total", 1)] + [Field(k, 1) for k in keys])


class InputFaults:
    """Counts of refused/clamped inputs by key (``kind:reason``), with rate-bounded logging.

    ``log(text)`` is called for the lines to print (a node passes its logger's ``warning``); ``clock()`` gives
    the time in seconds (a node passes its ROS clock; tests pass a fake one).
    """

    def __init__(self, keys: Sequence[str], log: Callable[[str], object], clock: Callable[[], float],
                 log_interval_s: float = LOG_INTERVAL_S) -> None:
        self.keys = tuple(keys)
        self.layout = input_faults_layout(self.keys)
        self.counts: dict[str, int] = dict.fromkeys(self.keys, 0)
        self.total = 0
        self.lines_logged = 0
        self._log = log
        self._clock = clock
        self._interval = float(log_interval_s)
        self._last_log: dict[str, float] = {}
        self._unlogged: dict[str, int] = dict.fromkeys(self.keys, 0)

    def count(self, key: str, text: str, n: int = 1) -> None:
        """``n`` faults of ``key`` (must be one of ``keys``), described by ``text``."""
        self.counts[key] += n
        self.total += n
        self._unlogged[key] += n
        now = self._clock()
        last = self._last_log.get(key, -math.inf)
        if now - last >= self._interval:
            n = self._unlogged[key]
            self._unlogged[key] = 0
            self._last_log[key] = now
            self.lines_logged += 1
            self._log(f"input fault {key} ({n} since the last report, {self.counts[key]} in all): {text}")

    def record(self) -> list[float]:
        """The record's data (:attr:`layout`) at the clock's time."""
        return [self._clock(), float(self.total)] + [float(self.counts[k]) for k in self.keys]
