"""The live view's rules, without ROS: what the live node (:mod:`smc_control.nodes.live_node`) serves over the
Foxglove WebSocket protocol, and how much a client may cost.

* **Decimation by taking samples** (:class:`Decimator`): a sample is kept or dropped whole, at most
  ``live_rate_hz`` a second by its arrival time; nothing is averaged. A rate above the loop's (``live_rate_hz:
  2000`` for the 1 kHz bench) keeps every sample.
* **Channels with named fields**: one JSON schema per channel, built from the project's record layouts
  (:data:`~smc_msgs_py.layouts.CONTROLLER_STATE_FIELDS`, :data:`~smc_msgs_py.layouts.PLANT_DIAGNOSTICS_FIELDS`), and
  the functions that turn a decoded record into its message (NaN, "none yet", is sent as null: JSON has no NaN).
* **The bound on a client**: the server keeps at most :data:`BACKLOG_MESSAGES` messages queued per client (the
  oldest is dropped when a client does not read) and no message is longer than :data:`MAX_MESSAGE_BYTES` (a longer
  one is not sent, and counted), so a client that never reads holds at most :data:`QUEUED_BYTES_BOUND` bytes.
* **Status messages** (:class:`StatusTracker`): a watchdog trip is a warning, two command sources on the plant's
  input an error, new input faults a warning, a ``/diagnostics`` status its own level.
* **Parameters as ``NODE.NAME``** (:func:`split_parameter`, :func:`coerce`): the project's one name of a parameter
  (docs/architecture.md, "The parameter path"), so the panel shows ``controller.super_twisting.k1`` as
  ``smc param`` and ``smc run --param`` write it.
"""

from __future__ import annotations

import json
import math
import time
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

from smc_control.laws import LAWS
from smc_msgs_py import topics
from smc_msgs_py.layouts import (
    CONTROLLER_STATE_FIELDS,
    DIAGNOSTIC_EVENTS,
    GAIN_PREFIX,
    PLANT_DIAGNOSTICS_FIELDS,
)
from smc_msgs_py.param_specs import node_spec
from smc_msgs_py.schema import FieldSpec, ParameterError, shown

__all__ = [
    "BACKLOG_MESSAGES",
    "DEFAULT_ADDRESS",
    "DEFAULT_PORT",
    "ERROR",
    "INFO",
    "LIVE_NODE",
    "MAX_MESSAGE_BYTES",
    "MAX_SETS_PER_S",
    "PARAMETER_NODES",
    "QUEUED_BYTES_BOUND",
    "WARNING",
    "Decimator",
    "RateLimit",
    "StatusChange",
    "StatusTracker",
    "coerce",
    "controller_state_message",
    "diagnostics_message",
    "encode",
    "faults_message",
    "joint_state_message",
    "live_parameter_specs",
    "parse_address",
    "plant_diagnostics_message",
    "reference_message",
    "schemas",
    "split_parameter",
]

LIVE_NODE = "live"
DEFAULT_ADDRESS = "127.0.0.1"
DEFAULT_PORT = 8765
DEFAULT_RATE_HZ = 100.0
BACKLOG_MESSAGES = 256
"""Messages the server queues per client (``foxglove.start_server(message_backlog_size=...)``); the oldest data
message is dropped when the queue is full."""
MAX_MESSAGE_BYTES = 16384
"""Longest message sent (the controller's state record is about 1 KB as JSON)."""
QUEUED_BYTES_BOUND = BACKLOG_MESSAGES * MAX_MESSAGE_BYTES
"""What a client that never reads can hold in the server (4 MiB), whatever the rate."""
PARAMETER_NODES = (topics.CONTROLLER_NODE, topics.PLANT_NODE, topics.REFERENCE_NODE)
"""The nodes whose parameters the panel reads and sets, as ``NODE.NAME``."""
MAX_SETS_PER_S = 20
"""Parameter sets taken from the panel in any second (all clients together); more are refused with a status: a
flood of sets would otherwise rebuild the controller's law hundreds of times a second."""
INFO, WARNING, ERROR = 0, 1, 2
"""Status levels (the protocol's: info, warning, error)."""


def live_parameter_specs() -> dict[str, FieldSpec]:
    """The live node's parameters."""
    return {
        "live_rate_hz": node_spec("live_rate_hz", DEFAULT_RATE_HZ, lo=0.1, hi=10000.0, unit="Hz",
                                  doc="samples a second sent on the 1 kHz channels (taken, never averaged; above "
                                      "the loop's rate: every sample)"),
        "address": node_spec("address", DEFAULT_ADDRESS, read_only=True,
                             doc="address the WebSocket server listens on (loopback unless named)"),
        "port": node_spec("port", DEFAULT_PORT, lo=0, hi=65535, read_only=True,
                          doc="TCP port of the WebSocket server (0: any free port)"),
    }


def parse_address(text: str, where: str = "--live") -> tuple[str, int]:
    """``[HOST:]PORT`` -> (host, port); the host defaults to loopback. ParameterError (one line) otherwise."""
    host, sep, port_text = text.strip().rpartition(":")
    host = host.strip("[]") if sep else DEFAULT_ADDRESS
    try:
        port = int(port_text)
    except ValueError:
        port = -1
    if not 0 < port <= 65535 or (sep and not host):
        raise ParameterError(f"{where} {text!r}: expected [HOST:]PORT with PORT in 1..65535 (e.g. 8765 or "
                             f"{DEFAULT_ADDRESS}:{DEFAULT_PORT})")
    return host, port


BURST_S = 0.05
"""How much of a late burst of samples the decimator lets through (s of ``live_rate_hz``): samples that arrive
bunched after a pause of the loop or of the live node still count towards the rate."""


class Decimator:
    """Keeps at most ``rate_hz`` samples a second by arrival time (ns), each kept or dropped whole, never averaged.

    A token bucket: credit for one sample accrues every ``1 / rate_hz``, up to ``max(1, rate_hz * BURST_S)``
    samples (it starts full); a sample that finds a whole credit is kept. So a stream faster than the rate gives
    one sample per period, and one at or below it, with jitter or bunched arrivals, is kept whole."""

    def __init__(self, rate_hz: float) -> None:
        self.rate_hz = 1.0
        self.capacity = 1.0
        self.credit = 1.0
        self.last_ns: int | None = None
        self.kept = 0
        self.dropped = 0
        self.set_rate(rate_hz)

    def set_rate(self, rate_hz: float) -> None:
        self.rate_hz = float(rate_hz)
        self.capacity = max(1.0, self.rate_hz * BURST_S)
        self.credit = self.capacity
        self.last_ns = None

    def take(self, t_ns: int) -> bool:
        if self.last_ns is not None and t_ns > self.last_ns:
            self.credit = min(self.capacity, self.credit + (t_ns - self.last_ns) * 1.0e-9 * self.rate_hz)
        if self.last_ns is None or t_ns > self.last_ns:
            self.last_ns = t_ns
        if self.credit >= 1.0:
            self.credit -= 1.0
            self.kept += 1
            return True
        self.dropped += 1
        return False


# -- messages ---------------------------------------------------------------------------------------------------


def _num(x: Any) -> float | None:
    f = float(x)
    return f if math.isfinite(f) else None


def _values(a: Any) -> list[float | None]:
    return [_num(x) for x in a]


def _first(a: Any) -> float | None:
    return _num(a[0]) if len(a) else None


def encode(message: Mapping[str, Any]) -> bytes | None:
    """The message as JSON bytes, or None if longer than :data:`MAX_MESSAGE_BYTES` (not sent)."""
    data = json.dumps(message, separators=(",", ":"), allow_nan=False).encode()
    return data if len(data) <= MAX_MESSAGE_BYTES else None


_SCALAR = {"stamp_s", "t_s", "dt_s", "law_switches"}
_FLAGS = {"reference_ok", "saturated"}


def controller_state_message(fields: Mapping[str, Any], command_unit: str) -> dict[str, Any]:
    """A ``/controller/state`` record (decoded by its own layout: field -> array) as named values, with the law's
    name, the tracking error (reference - position), the command's unit and the law's gains by name."""
    out: dict[str, Any] = {}
    for name, size, _, _ in CONTROLLER_STATE_FIELDS:
        if name not in fields or name == "law_index":
            continue
        value = fields[name]
        if name in _FLAGS:
            out[name] = [bool(v > 0.5) for v in value] if size != "1" else bool(value[0] > 0.5)
        else:
            out[name] = _first(value) if size == "1" else _values(value)
    index = fields.get("law_index")
    names = list(LAWS)
    i = _first(index) if index is not None else None
    out["law"] = names[int(i)] if i is not None and 0 <= int(i) < len(names) else None
    if "position_rad" in fields and "reference_rad" in fields:
        out["error_rad"] = _values(r - p for r, p in zip(fields["reference_rad"], fields["position_rad"], strict=True))
    out["command_unit"] = command_unit
    out["gains"] = {k[len(GAIN_PREFIX):]: _values(v) for k, v in fields.items() if k.startswith(GAIN_PREFIX)}
    return out


def joint_state_message(stamp_ns: int, names: Sequence[str], position: Sequence[float], velocity: Sequence[float],
                        effort: Sequence[float]) -> dict[str, Any]:
    return {"stamp_s": stamp_ns * 1.0e-9, "name": list(names), "position_rad": _values(position),
            "velocity_rad_s": _values(velocity), "effort_nm": _values(effort)}


DERIVATIVE_NAMES = ("reference_rad", "rate_rad_s", "acceleration_rad_s2", "jerk_rad_s3")


def _derivative_name(k: int) -> str:
    return DERIVATIVE_NAMES[k] if k < len(DERIVATIVE_NAMES) else f"derivative_{k}_rad_s{k}"


def reference_message(t_first_s: float, dt_s: float, n_samples: int, first_sample: Sequence[Sequence[float]]
                      ) -> dict[str, Any]:
    """A reference preview: its first sample (the reference and its derivatives, per joint, at ``t_first_s``)."""
    n_der = len(first_sample[0]) if first_sample else 0
    out: dict[str, Any] = {"t_first_s": _num(t_first_s), "dt_s": _num(dt_s), "n_samples": int(n_samples)}
    for k in range(n_der):
        out[_derivative_name(k)] = _values(joint[k] for joint in first_sample)
    return out


def plant_diagnostics_message(fields: Mapping[str, Any]) -> dict[str, Any]:
    """A ``/plant/diagnostics`` record as named values, with the event's name and the watchdog's state."""
    out: dict[str, Any] = {}
    for name, size, _, _ in PLANT_DIAGNOSTICS_FIELDS:
        if name in fields:
            out[name] = _first(fields[name]) if size == "1" else _values(fields[name])
    event = out.get("event")
    names = {v: k for k, v in DIAGNOSTIC_EVENTS.items()}
    out["event_name"] = names.get(int(event), "unknown") if event is not None else None
    active = out.get("watchdog_active")
    out["watchdog"] = None if active is None else ("tripped" if active > 0.5 else "ok")
    return out


def faults_message(node: str, fields: Mapping[str, Any], new: int) -> dict[str, Any]:
    """A node's ``~/input_faults`` record: its counts by reason, and how many are new since the previous one."""
    counts = {k: _first(v) for k, v in fields.items() if k not in ("stamp_s", "total")}
    return {"node": node, "stamp_s": _first(fields.get("stamp_s", [math.nan])),
            "total": _first(fields.get("total", [math.nan])), "new": int(new), "counts": counts}


def diagnostics_message(stamp_ns: int, statuses: Iterable[tuple[str, int, str, str, Mapping[str, str]]]
                        ) -> dict[str, Any]:
    """``/diagnostics``, (name, level, message, hardware_id, values) per status, laid out as ROS's
    ``diagnostic_msgs/msg/DiagnosticArray`` (so Foxglove's diagnostics panels read it)."""
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return {"header": {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": ""},
            "status": [{"level": int(lv), "name": n, "message": m, "hardware_id": h,
                        "values": [{"key": k, "value": v} for k, v in values.items()]}
                       for n, lv, m, h, values in statuses]}


# -- schemas ----------------------------------------------------------------------------------------------------

_NUMBERS = {"type": "array", "items": {"type": ["number", "null"]}}


def _field_schema(size: str, unit: str, doc: str, flag: bool = False) -> dict[str, Any]:
    item = {"type": "boolean"} if flag else {"type": ["number", "null"]}
    base = dict(item) if size == "1" else {"type": "array", "items": item}
    base["description"] = doc + (f" ({unit})" if unit else "")
    return base


def _object(name: str, text: str, properties: Mapping[str, Any]) -> dict[str, Any]:
    return {"title": name, "description": text, "type": "object", "properties": dict(properties)}


def schemas() -> dict[str, dict[str, Any]]:
    """Channel key -> its JSON schema (``title``: the schema's name)."""
    state = {n: _field_schema(s, u, d, n in _FLAGS) for n, s, u, d in CONTROLLER_STATE_FIELDS if n != "law_index"}
    state["law"] = {"type": ["string", "null"], "description": "the law in force"}
    state["error_rad"] = dict(_NUMBERS, description="tracking error: reference - position (rad)")
    state["command_unit"] = {"type": "string", "description": "unit of command (the plant's input unit)"}
    state["gains"] = {"type": "object", "additionalProperties": _NUMBERS,
                      "description": "the law's gains by name, one value per joint"}
    diag = {n: _field_schema(s, u, d) for n, s, u, d in PLANT_DIAGNOSTICS_FIELDS}
    diag["event_name"] = {"type": ["string", "null"], "description": ", ".join(DIAGNOSTIC_EVENTS)}
    diag["watchdog"] = {"type": ["string", "null"], "description": "ok, or tripped (the safe input is applied)"}
    joints = {"stamp_s": {"type": "number"}, "name": {"type": "array", "items": {"type": "string"}},
              "position_rad": _NUMBERS, "velocity_rad_s": _NUMBERS, "effort_nm": _NUMBERS}
    ref = {"t_first_s": {"type": ["number", "null"]}, "dt_s": {"type": ["number", "null"]},
           "n_samples": {"type": "integer"}}
    ref.update({name: dict(_NUMBERS, description="per joint at t_first_s") for name in DERIVATIVE_NAMES})
    faults = {"node": {"type": "string"}, "stamp_s": {"type": ["number", "null"]},
              "total": {"type": ["number", "null"]}, "new": {"type": "integer"},
              "counts": {"type": "object", "additionalProperties": {"type": ["number", "null"]}}}
    pair = {"type": "object", "properties": {"key": {"type": "string"}, "value": {"type": "string"}}}
    status = {"type": "object", "properties": {"level": {"type": "integer"}, "name": {"type": "string"},
                                                "message": {"type": "string"}, "hardware_id": {"type": "string"},
                                                "values": {"type": "array", "items": pair}}}
    stamp = {"type": "object", "properties": {"sec": {"type": "integer"}, "nanosec": {"type": "integer"}}}
    header = {"type": "object", "properties": {"stamp": stamp, "frame_id": {"type": "string"}}}
    diagnostics = {"header": header, "status": {"type": "array", "items": status}}
    return {
        "state": _object("smc.ControllerState", "controller state, one record per control step", state),
        "joint_states": _object("smc.JointState", "the plant's joint states", joints),
        "reference": _object("smc.ReferencePreview", "the reference preview's first sample", ref),
        "plant_diagnostics": _object("smc.PlantDiagnostics", "the plant's watchdog and freshness", diag),
        "faults": _object("smc.InputFaults", "refused and clamped inputs, by node and reason", faults),
        "diagnostics": _object("diagnostic_msgs/msg/DiagnosticArray", "/diagnostics, the nodes' standard status",
                               diagnostics),
    }


# -- status messages --------------------------------------------------------------------------------------------

StatusChange = tuple[str, int | None, str]
"""(id, level or None to remove the status, text)."""


class StatusTracker:
    """What the run's records mean as the protocol's status messages; each update returns the changes to send."""

    def __init__(self) -> None:
        self.shown: dict[str, int] = {}
        self.fault_totals: dict[str, float] = {}

    def _set(self, key: str, level: int | None, text: str = "") -> list[StatusChange]:
        if level is None:
            return [(key, None, "")] if self.shown.pop(key, None) is not None else []
        self.shown[key] = level
        return [(key, level, text)]

    def plant(self, msg: Mapping[str, Any]) -> list[StatusChange]:
        """From a ``plant_diagnostics_message``: the watchdog (warning) and the command sources (error)."""
        sources = msg.get("command_sources") or 0
        out = self._set("plant:sources", ERROR if sources > 1 or msg.get("event_name") == "foreign_source" else None,
                        f"{sources:g} command sources on the plant's input: the safe input is applied")
        age = msg.get("command_age_s")
        age_text = "never" if age is None else f"{age:.3f} s ago"
        out += self._set("plant:watchdog", WARNING if msg.get("watchdog") == "tripped" else None,
                         f"plant watchdog tripped: last command {age_text}, the safe input is applied")
        return out

    def faults(self, msg: Mapping[str, Any]) -> tuple[int, list[StatusChange]]:
        """From a ``faults_message``'s fields: (new faults since the node's previous record, the changes)."""
        node, total = str(msg["node"]), msg.get("total") or 0.0
        new = int(total - self.fault_totals.get(node, 0.0))
        self.fault_totals[node] = total
        if new <= 0:
            return 0, []
        worst = ", ".join(f"{k} {v:g}" for k, v in msg.get("counts", {}).items() if v)
        return new, self._set(f"faults:{node}", WARNING, f"{node}: {new} new input fault(s); in all: {worst}")

    def diagnostics(self, statuses: Iterable[tuple[str, int, str]]) -> list[StatusChange]:
        """(name, level, message) of each ``/diagnostics`` status: shown while above OK."""
        out = []
        for name, level, text in statuses:
            out += self._set(f"diagnostics:{name}", min(int(level), ERROR) if level > INFO else None,
                             f"{name}: {text}")
        return out


# -- parameters -------------------------------------------------------------------------------------------------


class RateLimit:
    """At most ``per_s`` events in any one second (a sliding window); :meth:`allow` says if one more may go."""

    def __init__(self, per_s: int, clock: Callable[[], float] = time.monotonic) -> None:
        self.per_s = per_s
        self.clock = clock
        self.times: deque[float] = deque()
        self.refused = 0

    def allow(self) -> bool:
        now = self.clock()
        while self.times and now - self.times[0] >= 1.0:
            self.times.popleft()
        if len(self.times) >= self.per_s:
            self.refused += 1
            return False
        self.times.append(now)
        return True


def split_parameter(full: str, nodes: Sequence[str] = PARAMETER_NODES) -> tuple[str, str]:
    """``controller.super_twisting.k1`` -> (``controller``, ``super_twisting.k1``); ParameterError otherwise."""
    node, dot, name = full.partition(".")
    if not dot or node not in nodes or not name:
        raise ParameterError(f"live: parameter {shown(full)} is not NODE.NAME with NODE one of {', '.join(nodes)}")
    return node, name


_KINDS: dict[str, type] = {"bool": bool, "integer": int, "double": float, "string": str}


def coerce(full: str, value: Any, kind: str) -> Any:
    """A value from the panel as the type the node declared (``bool``, ``integer``, ``double``, ``string``, or
    ``<kind> array``): a whole number for a double, a whole float for an integer; ParameterError otherwise (the
    node's own checks then judge the value)."""
    if kind.endswith(" array"):
        if not isinstance(value, list):
            raise ParameterError(f"{full} is of type {kind}: got {shown(value)}")
        return [coerce(full, v, kind[: -len(" array")]) for v in value]
    want = _KINDS.get(kind)
    if want is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if want is int and isinstance(value, float) and value.is_integer():
        return int(value)
    if want is None or not isinstance(value, want) or (want is int and isinstance(value, bool)):
        raise ParameterError(f"{full} is of type {kind}: got {shown(value)}")
    return value
