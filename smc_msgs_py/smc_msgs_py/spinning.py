"""How a node's callbacks are run: the executor, a periodic clock that keeps its phase, and a reader no executor
runs.

Executor: ``rclpy.experimental.EventsExecutor`` driven by ``spin_once(timeout_sec=...)`` (environment.md: it held
995 Hz with a p99 period of 1.7 ms where the SingleThreadedExecutor gave 970 to 980 Hz; its ``spin()`` without a
timeout does not dispatch in this rclpy, so it is never called). ``executor="single"`` picks the
SingleThreadedExecutor instead.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

from smc_msgs_py.rclpy_private import hide_from_executor, take_raw

__all__ = [
    "MAX_CATCH_UP_PERIODS",
    "SPIN_TIMEOUT_S",
    "STOP_CHECK_NS",
    "LatestReader",
    "PhaseClock",
    "make_executor",
    "spin_nodes",
    "spin_until",
]

SPIN_TIMEOUT_S = 0.1


def make_executor(kind: str = "events") -> Any:
    """An executor by name: ``events`` (default) or ``single``."""
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    if kind == "single":
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor()
    raise ValueError(f"executor {kind!r}: accepted events, single")


class LatestReader:
    """A subscription no executor runs: its reader's history (best effort, depth 1) keeps the newest message as
    bytes, and the owner takes it when it wants it (:meth:`take`: once per tick for the plant's commands).

    Why (measured here, docs/safety.md): ``rclpy.experimental.EventsExecutor`` dispatches every message event of
    a subscription before the timer's next tick gets its turn. Under a flood on the subscribed topic (about
    100 k messages/s from one process) a node with a 1 kHz timer and a subscription doing nothing but keeping the
    bytes ticked at 6 to 780 Hz, with gaps up to 0.72 s, and once never came back (100 % CPU, deaf to SIGTERM);
    callback groups do not change that (this executor ignores them). The same node taking the newest message
    itself at each tick held 658 to 958 Hz, gaps under 74 ms. The reader stays in the graph as the node's own
    subscription (DDS matches it, ``get_subscriptions_info_by_topic`` shows it); only the executor does not see
    it (:func:`smc_msgs_py.rclpy_private.hide_from_executor`). It is destroyed by :meth:`destroy`.

    No ``message_lost`` event handler (DDS's count of samples that never arrived whole): with rmw_fastrtps (jazzy)
    taking that event locks the event's mutex and then the reader's, while Fast DDS reports a loss holding the
    reader's and then waits for the event's. Under a flood the executor takes the event again and again, and a
    plant node froze in ``take_event`` (holding the GIL: no tick, deaf to SIGTERM) in 1 run of 3 of
    tests/test_fresh_commands.py's flood test. A message that never arrived is a gap in the publisher's sequence
    numbers instead (:meth:`take`'s info).
    """

    def __init__(self, node: Any, msg_type: Any, topic: str, qos_profile: Any) -> None:
        self.node = node
        self.msg_type = msg_type
        self.sub = node.create_subscription(msg_type, topic, self._never_called, qos_profile, raw=True)
        hide_from_executor(node, self.sub)
        self.topic_name: str = self.sub.topic_name

    @staticmethod
    def _never_called(_: Any) -> None:  # pragma: no cover - no executor runs this subscription
        raise AssertionError("LatestReader's subscription is not run by an executor")

    def take(self) -> tuple[bytes, dict[str, Any]] | None:
        """The newest message not taken yet, as (CDR bytes, message info), or None. The info has
        ``received_timestamp`` (ns, system clock: when DDS received it) and ``publication_sequence_number``
        (the publisher's count: a gap says how many it sent that were never taken)."""
        return take_raw(self.sub, self.msg_type)

    def destroy(self) -> None:
        """Destroy the subscription (call it before the node's ``destroy_node``). Its QoS event handlers are
        taken out of the node's waitables first, as ``Node.destroy_subscription`` does: an executor spinning the
        node would otherwise use their destroyed handles (``InvalidHandle``)."""
        for handler in self.sub.event_handlers:
            self.node.remove_waitable(handler)
        self.sub.destroy()


MAX_CATCH_UP_PERIODS = 10
"""How far behind (in periods) a :class:`PhaseClock` still catches up tick by tick; further behind (the process was
stopped, or the machine could not run it for 10 ms), it resumes at the current phase and counts the periods it
skipped."""


class PhaseClock:
    """A periodic callback that keeps its phase: tick k is due at ``t0 + k * period`` on the monotonic clock.

    Why not an rclpy timer (measured here, docs/timing.md): rclpy's timer skips every period it is a whole period
    late for, and on this machine an otherwise idle 1 kHz timer under SCHED_FIFO made 980 ticks a second (43 gaps
    of 2 periods or more in 8 s); the same process waiting for its deadlines itself made 999.9. A late tick is
    run as soon as possible, one per call, so the executor can dispatch what is waiting in between (the
    controller's answer, in a composed bench); ``late`` counts them. More than ``MAX_CATCH_UP_PERIODS`` behind,
    the clock resumes at the current phase and counts the periods it ``skipped``.

    Driving: :func:`spin_nodes` (what :func:`run_node` and the composed bench spin) waits for each node's clocks'
    deadlines itself. A node spun by anyone else (``rclpy.spin``, a user's executor) is driven by an rclpy timer
    of the same period, which :meth:`drive` cancels when :func:`spin_nodes` takes over.
    """

    def __init__(self, node: Any, period_s: float, callback: Callable[[], None],
                 now_ns: Callable[[], int] = time.monotonic_ns) -> None:
        from rclpy.clock import Clock, ClockType

        self.period_ns = round(period_s * 1.0e9)
        self.callback = callback
        self.now_ns = now_ns
        self.next_ns: int | None = None
        self.ticks = 0
        self.late = 0
        self.skipped = 0
        self.active = True
        self._timer = node.create_timer(period_s, self.run_due, clock=Clock(clock_type=ClockType.STEADY_TIME))
        clocks: list[PhaseClock] = getattr(node, "phase_clocks", [])
        node.phase_clocks = [*clocks, self]

    def drive(self) -> None:
        """The caller waits for the deadlines from now on: the fallback timer is cancelled."""
        self._timer.cancel()

    def cancel(self) -> None:
        """No more ticks."""
        self.active = False
        self._timer.cancel()

    def due_in_s(self, now_ns: int) -> float:
        """Seconds until the next tick is due (0 when it is due or the clock has not started)."""
        if self.next_ns is None:
            return 0.0
        return max(0.0, (self.next_ns - now_ns) * 1.0e-9)

    def run_due(self) -> None:
        """Run the tick that is due, if one is (at most one per call)."""
        if not self.active:
            return
        now = self.now_ns()
        if self.next_ns is None:
            self.next_ns = now
        if now < self.next_ns:
            return
        behind = (now - self.next_ns) // self.period_ns
        if behind > MAX_CATCH_UP_PERIODS:
            self.skipped += behind
            self.next_ns += behind * self.period_ns
        elif behind >= 1:
            self.late += 1
        self.next_ns += self.period_ns
        self.ticks += 1
        self.callback()


STOP_CHECK_NS = 10_000_000
"""How often :func:`spin_nodes` asks whether to go on (10 ms): asking at every event cost 6 to 11 % of a composed
lockstep bench's time (py-spy), where several events come every simulated millisecond."""


def spin_nodes(executor: Any, nodes: Sequence[Any], keep_going: Callable[[], bool]) -> None:
    """Spin ``executor`` while ``keep_going()`` (asked every ``STOP_CHECK_NS``), waiting for the deadlines of the
    nodes' :class:`PhaseClock` s (``node.phase_clocks``) and running their ticks; between deadlines the executor
    dispatches what comes."""
    clocks = [c for node in nodes for c in getattr(node, "phase_clocks", ())]
    for c in clocks:
        c.drive()
    spin_once = executor.spin_once
    check_ns = 0
    while True:
        now = time.monotonic_ns()   # the clocks' own (monotonic_ns by default)
        if now >= check_ns:
            if not keep_going():
                return
            check_ns = now + STOP_CHECK_NS
            clocks = [c for c in clocks if c.active]
        if clocks:
            spin_once(timeout_sec=min([SPIN_TIMEOUT_S, *(c.due_in_s(now) for c in clocks)]))
            for c in clocks:
                c.run_due()
        else:
            spin_once(timeout_sec=SPIN_TIMEOUT_S)


def spin_until(executor: Any, done: Callable[[], bool], timeout_s: float | None = None,
               step_s: float = 0.01) -> bool:
    """Spin ``executor`` until ``done()`` or ``timeout_s`` (monotonic); returns ``done()``."""
    import rclpy

    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    while rclpy.ok() and not done():
        if deadline is not None and time.monotonic() >= deadline:
            break
        executor.spin_once(timeout_sec=step_s)
    return done()
