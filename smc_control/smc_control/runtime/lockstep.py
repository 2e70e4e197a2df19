"""Lockstep's run-time checks: one experiment per record, and sim time that moves (docs/safety.md, docs/timing.md).

A publisher other than the bench's plant on its ``/joint_states`` or ``/clock`` (the graph's count, or a /clock
value the plant cannot have sent: :meth:`~smc_control.runtime.monitor._Monitor.foreign_publishers`) stops the
run: the bag is marked with a ``foreign_publisher`` record on ``/smc_run/faults`` and
:class:`~smc_control.runtime.errors.ForeignSourceError` is raised. After the origin, sim time standing still for
``LOCKSTEP_STALL_S`` of wall time ends the run with an ExperimentError.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn

from smc_control import fault_plan as fault_mod
from smc_control.runtime.errors import ExperimentError, ForeignSourceError
from smc_msgs_py import topics

if TYPE_CHECKING:
    from smc_control.runtime.monitor import _Monitor

__all__ = ["FOREIGN_NAME_WAIT_S", "FOREIGN_PUBLISHER", "LOCKSTEP_STALL_S", "check_stall", "foreign_sources",
           "stop_for_foreign"]

LOCKSTEP_STALL_S = 35.0
"""Lockstep: wall time (s) the bench's sim time may stand still after the origin before the run ends with exit 1
(longer than any wait of the plant: 30 s for the first answer, 2 s for the later ones)."""

FOREIGN_NAME_WAIT_S = 2.0
"""Lockstep: how long the monitor waits for the graph to name the publisher of a /clock value the bench's plant
cannot have sent (discovery shows a new endpoint about when its first sample arrives)."""

FOREIGN_PUBLISHER = "foreign_publisher"
"""``action`` of the ``/smc_run/faults`` record that marks a lockstep bag holding another source's samples."""


def foreign_sources(mon: _Monitor) -> list[str]:
    """The publishers other than the bench's plant on its ``/joint_states`` and ``/clock`` (empty: none). A /clock
    value found before the graph shows its publisher is given ``FOREIGN_NAME_WAIT_S`` to be named (a node that died
    of it is not named as the cause)."""
    found = mon.foreign_publishers()
    if not found and mon.clock_evidence:  # the run fails: first a moment for the graph to name the publisher
        while not found and time.monotonic() - mon.clock_evidence_at < FOREIGN_NAME_WAIT_S:
            mon.spin(0.05)
            found = mon.foreign_publishers()
        found = found or [f"a publisher the graph did not show ({mon.clock_evidence}) on {mon.clock_topic}"]
    return found


def stop_for_foreign(mon: _Monitor, found: list[str], record: bool) -> NoReturn:
    """Mark the bag (a ``foreign_publisher`` record on ``/smc_run/faults``, once the recorder takes it when
    ``record``) and raise ForeignSourceError naming ``found``."""
    foreign = "; ".join(found)
    t_found_ns = mon.clock_max_ns
    t_exp_s = ((t_found_ns - mon.origin_ns) * 1.0e-9 if mon.origin_ns is not None and t_found_ns
               else math.nan)
    mon.publish_fault({"action": FOREIGN_PUBLISHER, "phase": "detected", "publishers": found,
                       "t_exp_s": t_exp_s, "sim_ns": t_found_ns, "wall_ns": time.time_ns()})
    # the recorder takes the mark (transient local) before the nodes stop, also when it was not subscribed yet
    faults_topic = mon.topic(fault_mod.FAULTS_TOPIC)
    deadline = time.monotonic() + 5.0
    while record and time.monotonic() < deadline and topics.RECORDER_NODE not in {
            i.node_name for i in mon.node.get_subscriptions_info_by_topic(faults_topic)
            if i.node_namespace == mon.namespace}:
        mon.spin(0.05)
    mon.spin(0.3)
    when = "before the start" if mon.origin_ns is None else f"at t = {t_exp_s:.3f} s"
    raise ForeignSourceError(f"lockstep: foreign publisher {foreign}: one experiment per record, so the "
                             f"run stopped {when} (the bag is marked on {mon.topic(fault_mod.FAULTS_TOPIC)})")


def check_stall(mon: _Monitor, logs: Path) -> None:
    """ExperimentError when the bench's sim time stood still for ``LOCKSTEP_STALL_S`` of wall time."""
    stood_s = time.monotonic() - mon.clock_advanced_at
    if stood_s > LOCKSTEP_STALL_S:
        raise ExperimentError(f"lockstep: sim time stood still at {mon.clock_max_ns * 1e-9:.3f} s for "
                              f"{stood_s:.0f} s of wall time (the plant advanced no further; its log says "
                              f"why: {logs})")
