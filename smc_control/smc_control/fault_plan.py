"""Fault injection under ``smc run --fault NODE:ACTION@T``, and the two topics a supervised run records.

``NODE`` is ``plant``, ``controller`` or ``reference`` (the recorder is never a fault target: it keeps the record
of the fault). ``T`` is experiment time (s, from the origin). ``ACTION``:

- ``kill``: SIGKILL; the node stays dead (the plant's watchdog must take over when it is the controller).
- ``stop:D``: SIGSTOP, then SIGCONT ``D`` seconds later (a stalled process: scheduler, swap, debugger).
- ``restart`` or ``restart:D``: SIGKILL, then the same node started again ``D`` seconds later (default 0).

What the run records (both ``std_msgs/msg/String``, one JSON object per message, published reliable and transient
local by the run's monitor and recorded like every experiment topic):

- :data:`EXPERIMENT_TOPIC` (one message at start): plant, law, surface, trajectory, duration, start delay,
  lockstep, the typed parameters of every node and the faults planned.
- :data:`FAULTS_TOPIC` (one message per step of a fault): ``node``, ``action``, ``phase`` (``inject``,
  ``continue`` after a stop, ``restart``), ``t_s`` (planned experiment time), ``t_exp_s`` (when it was done,
  experiment time), ``wall_ns`` (the same, ROS/Unix time in ns: the scale of the plant's stamps), ``pid``.

Pure Python (no rclpy at import).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

from smc_msgs_py import topics
from smc_msgs_py.schema import ParameterError

__all__ = [
    "ACTIONS",
    "EXPERIMENT_TOPIC",
    "FAULTS_TOPIC",
    "FAULT_TARGETS",
    "RUN_TOPICS",
    "FaultSpec",
    "decode",
    "encode",
    "parse_fault",
    "parse_faults",
]

EXPERIMENT_TOPIC = "/smc_run/experiment"
FAULTS_TOPIC = "/smc_run/faults"
RUN_TOPICS = (EXPERIMENT_TOPIC, FAULTS_TOPIC)
FAULT_TARGETS = (topics.PLANT_NODE, topics.CONTROLLER_NODE, topics.REFERENCE_NODE)
ACTIONS = ("kill", "stop", "restart")
MAX_STOP_S = 600.0
_SYNTAX = re.compile(r"^(?P<node>[a-z_]+):(?P<action>[a-z]+)(?::(?P<arg>[^@]+))?@(?P<t>.+)$")


@dataclass(frozen=True)
class FaultSpec:
    """One planned fault: ``action`` on ``node`` at experiment time ``t_s``; ``duration_s`` for stop/restart."""

    node: str
    action: str
    t_s: float
    duration_s: float = 0.0

    @property
    def text(self) -> str:
        arg = f":{self.duration_s:g}" if self.action == "stop" or self.duration_s else ""
        return f"{self.node}:{self.action}{arg}@{self.t_s:g}"


def _seconds(text: str, what: str, item: str, lo: float, hi: float) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ParameterError(f"--fault {item!r}: {what} {text!r} is not a number of seconds") from None
    if not (math.isfinite(value) and lo <= value <= hi):
        raise ParameterError(f"--fault {item!r}: {what} {value:g} s out of range [{lo:g}, {hi:g}]")
    return value


def parse_fault(item: str) -> FaultSpec:
    """``"controller:kill@2"`` -> FaultSpec; ParameterError (one line, the accepted forms) otherwise."""
    match = _SYNTAX.match(item.strip())
    if not match:
        raise ParameterError(f"--fault {item!r}: expected NODE:ACTION@T, e.g. controller:kill@2, "
                             "controller:stop:0.8@3, plant:restart@4")
    node, action, arg = match["node"], match["action"], match["arg"]
    if node not in FAULT_TARGETS:
        raise ParameterError(f"--fault {item!r}: node {node!r} cannot be faulted; accepted: {', '.join(FAULT_TARGETS)}")
    if action not in ACTIONS:
        raise ParameterError(f"--fault {item!r}: action {action!r} unknown; accepted: kill, stop:D, restart[:D]")
    t_s = _seconds(match["t"], "time", item, 0.0, 1.0e6)
    if action == "kill":
        if arg is not None:
            raise ParameterError(f"--fault {item!r}: kill takes no duration")
        return FaultSpec(node, action, t_s)
    if action == "stop" and arg is None:
        raise ParameterError(f"--fault {item!r}: stop needs its duration, e.g. controller:stop:0.8@3")
    duration = 0.0 if arg is None else _seconds(arg, "duration", item, 0.0, MAX_STOP_S)
    if action == "stop" and duration <= 0.0:
        raise ParameterError(f"--fault {item!r}: a stop lasts more than 0 s")
    return FaultSpec(node, action, t_s, duration)


def parse_faults(items: Sequence[str]) -> tuple[FaultSpec, ...]:
    """Every ``--fault``, in time order; two faults of one node overlapping in time are refused."""
    faults = sorted((parse_fault(i) for i in items), key=lambda f: f.t_s)
    busy: dict[str, float] = {}
    for f in faults:
        if f.t_s < busy.get(f.node, -math.inf):
            raise ParameterError(f"--fault {f.text}: {f.node} is still under an earlier fault at {f.t_s:g} s")
        busy[f.node] = math.inf if f.action == "kill" else f.t_s + f.duration_s
    return tuple(faults)


def encode(record: dict[str, Any]) -> str:
    """One record as the JSON text of a ``std_msgs/String``."""
    return json.dumps(record, sort_keys=True, default=lambda v: asdict(v) if isinstance(v, FaultSpec) else str(v))


def decode(text: str) -> dict[str, Any]:
    """A record back; ValueError when the text is not a JSON object."""
    value = json.loads(text)
    if not isinstance(value, dict):
        raise ValueError("not a JSON object")
    return value
