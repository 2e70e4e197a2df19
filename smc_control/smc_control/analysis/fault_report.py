"""What each fault of a run did, from its bag: ``smc analyze`` reports it (``faults`` in ``--json``).

A fault is what ``smc run --fault`` injected (:mod:`smc_control.fault_plan`, recorded on ``/smc_run/faults``).
For each one, measured from the moment it was injected (``wall_ns``, the scale of the plant's stamps):

- ``watchdog_trip_s``: until the plant's first ``watchdog_tripped`` event (``/plant/diagnostics``); None if the
  watchdog did not trip before the next fault of the run (a stop shorter than ``command_timeout_s``, a fault of
  the reference node).
- ``trip_command_age_s``: the watchdog's own measure at that trip (the plant's ``command_age_s``): how long before
  the trip its last accepted command had arrived, always more than ``command_timeout_s``. It exceeds
  ``watchdog_trip_s`` by how long before the injection that command arrived (a loaded controller that had not
  answered for a few periods when the fault came: the watchdog's count had already begun).
- ``safe_s``: until the first plant sample in the plant's safe state, for plants that have one
  (:data:`SAFE_STATES`; EGR: the valve within :data:`CLOSED_TOL_RAD` of its closed stop ``travel_min_rad``,
  where its return spring takes it once the watchdog applies 0 V). None when it was not reached.
- ``recovery_s``: until the loop is closed again, i.e. the plant stamp of the first controller record that answers
  a sample taken after the fault ended (a stopped node continued, a killed node started again); None when the
  loop never closed again (a kill), or no record came.

Times are in seconds; ``t_s`` is the experiment time the fault was injected at.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from smc_control import fault_plan as fault_mod
from smc_control.bags import FloatArraySeries, list_topics, read_float_arrays, read_joint_states, read_messages
from smc_msgs_py import topics as tp
from smc_msgs_py.layouts import DIAGNOSTIC_EVENTS

__all__ = ["CLOSED_TOL_RAD", "SAFE_STATES", "fault_lines", "fault_report", "read_fault_records"]

CLOSED_TOL_RAD = 0.01
"""EGR: a valve within this of its closed stop counts as closed (0.57 degrees; the stop is inelastic)."""
NS_PER_S = 1_000_000_000


def _egr_closed(params: Mapping[str, Any]) -> tuple[str, Callable[[NDArray[np.float64]], NDArray[np.bool_]]]:
    from smc_msgs_py.schema import fields_of
    from smc_plant_sim.registry import plant_class

    default = {f.name: f.default for f in fields_of(plant_class("egr").params_type)}["travel_min_rad"]
    closed = float(params.get("travel_min_rad", default))
    return (f"valve closed (within {CLOSED_TOL_RAD:g} rad of {closed:g} rad)",
            lambda position: position[:, 0] <= closed + CLOSED_TOL_RAD)


SAFE_STATES: dict[str, Callable[[Mapping[str, Any]], tuple[str, Callable[[NDArray[np.float64]],
                                                                          NDArray[np.bool_]]]]] = {
    "egr": _egr_closed,
}
"""Plant -> (its plant parameters -> (what safe means, joint positions (N, J) -> safe per sample))."""


def read_fault_records(path: str | Path, namespace: str = "/") -> list[dict[str, Any]]:
    """The records of ``/smc_run/faults`` of the bench in ``namespace``, in order (empty when the bag has none)."""
    topic = tp.in_namespace(fault_mod.FAULTS_TOPIC, namespace)
    if topic not in list_topics(path):
        return []
    out = []
    for _, msg in read_messages(path, topic):
        try:
            out.append(fault_mod.decode(str(msg.data)))
        except ValueError:
            continue
    return out


def _first_after(stamps: NDArray[np.int64], mask: NDArray[np.bool_], t0: int, t_end: float) -> int | None:
    """The earliest stamp in [t0, t_end) where ``mask`` holds (stamps in any order)."""
    sel = stamps[mask & (stamps >= t0) & (stamps < t_end)]
    return int(sel.min()) if sel.size else None


def _seconds(t_ns: int | None, t0: int) -> float | None:
    return None if t_ns is None else (t_ns - t0) / NS_PER_S


def _column(series: FloatArraySeries, name: str) -> NDArray[np.float64]:
    offset = 0
    for label, size in zip(series.labels, series.sizes, strict=True):
        if label == name:
            return series.data[:, offset]
        offset += size
    raise KeyError(name)


def fault_report(path: str | Path, scenario: Mapping[str, Any], namespace: str = "/",
                 span_ns: tuple[int, int] | None = None) -> list[dict[str, Any]]:
    """One entry per injected fault of the bench in ``namespace`` (see the module docstring); empty for a bag
    without faults. ``span_ns``: only the faults injected in that stretch of stamps (one experiment of several)."""
    records = read_fault_records(path, namespace)
    injects = [r for r in records if r.get("phase") == "inject"
               and (span_ns is None or span_ns[0] <= int(r["wall_ns"]) < span_ns[1])]
    if not injects:
        return []
    present = list_topics(path)
    js_t, diag_t, state_t = (tp.in_namespace(t, namespace) for t in (tp.JOINT_STATES, tp.PLANT_DIAGNOSTICS,
                                                                      tp.CONTROLLER_STATE))
    js = read_joint_states(path, js_t)
    diag_stamp = np.zeros(0, np.int64)
    trip = np.zeros(0, bool)
    age = np.zeros(0)
    if diag_t in present:
        diag = read_float_arrays(path, diag_t)
        diag_stamp = np.round(_column(diag, "stamp_s") * NS_PER_S).astype(np.int64)
        trip = _column(diag, "event") == DIAGNOSTIC_EVENTS["watchdog_tripped"]
        age = _column(diag, "command_age_s")
    rec_stamp = np.zeros(0, np.int64)
    if state_t in present:
        rec_stamp = np.round(_column(read_float_arrays(path, state_t), "stamp_s") * NS_PER_S
                             ).astype(np.int64)
    plant = str(scenario.get("plant") or "")
    safe_of = SAFE_STATES.get(plant)
    plant_params = dict((scenario.get("parameters") or {}).get(tp.PLANT_NODE) or {})
    safe_text, safe_mask = safe_of(plant_params) if safe_of else ("", None)
    out = []
    for k, fault in enumerate(injects):
        t0 = int(fault["wall_ns"])
        t_next = float(injects[k + 1]["wall_ns"]) if k + 1 < len(injects) else np.inf
        ends = [int(r["wall_ns"]) for r in records if r.get("fault") == fault.get("fault")
                and r.get("phase") in ("continue", "restart") and int(r["wall_ns"]) >= t0]
        t_trip = _first_after(diag_stamp, trip, t0, t_next)
        trip_age = None if t_trip is None else float(age[np.nonzero(trip & (diag_stamp == t_trip))[0][0]])
        t_safe = None
        if safe_mask is not None and len(js):
            t_safe = _first_after(js.t_stamp_ns, safe_mask(js.position), t0, t_next)
        t_back = None
        if ends and rec_stamp.size:
            t_back = _first_after(rec_stamp, np.ones(rec_stamp.size, bool), ends[0], np.inf)
        out.append({"fault": fault.get("fault"), "node": fault.get("node"), "action": fault.get("action"),
                    "t_s": fault.get("t_exp_s"), "watchdog_trip_s": _seconds(t_trip, t0),
                    "trip_command_age_s": trip_age,
                    "safe_s": _seconds(t_safe, t0), "safe_state": safe_text or f"none defined for {plant or '?'}",
                    "recovery_s": _seconds(t_back, t0)})
    return out


def fault_lines(entries: list[dict[str, Any]]) -> list[str]:
    """One line per fault for the text report."""

    def ms(v: Any) -> str:
        return "-" if v is None else f"{1e3 * float(v):.1f} ms"

    return [f"fault {e['fault']} at t = {float(e['t_s']):.3f} s: watchdog trip after {ms(e['watchdog_trip_s'])}, "
            f"safe ({e['safe_state']}) after {ms(e['safe_s'])}, loop closed again after {ms(e['recovery_s'])}"
            for e in entries]
