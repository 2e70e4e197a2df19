"""The plant node's loop as plain objects: stepping, commands, watchdog, command sources, lockstep, counters.

:class:`PlantLoop` is everything the ``plant`` node decides; the node (:mod:`smc_plant_sim.nodes.plant_node`)
only wires it to topics, the clock, the graph and the parameters. Times are integers in ns on the node's clock
and are passed in, so a test drives the loop by feeding times and commands (no ROS here).

Time (a modelling choice): each tick integrates the plant from the previous tick's time to now with the input in
force (:meth:`PlantLoop.step`). A command is applied from the moment it arrived: the plant is first integrated up
to its arrival time with the input held so far (so a transport delay acts on the physics exactly as long as it
lasts), then holds the new input. A gap longer than :data:`MAX_CATCH_UP_S` (the process was suspended) is not
integrated beyond that.

Watchdog (:meth:`PlantLoop.watch`, at each tick): if no command was accepted for more than ``command_timeout_s``
(or none yet), the plant's ``safe_input()`` is applied from that tick on (so the trip comes at most one period
after the timeout), a log line says so and the ``watchdog_tripped`` event is raised at once; the first accepted
command after that resumes control (``commands_resumed``).

A step is "without a fresh command" when no command was accepted between the previous tick and this one; the share
is counted from the first accepted command on.

Commands (:meth:`PlantLoop.receive`) are refused, counted by reason and never fatal: longer than ``max_bytes``
(``commands:oversized``, unread), not decodable (the decoder's :class:`~smc_msgs_py.conversions.CommandError`
reason: layout, unit, length, non-finite values), answering a sample older than ``max_command_age_s`` at the
arrival (``commands:stale``) or stamped after it (``commands:stamp_future``); a plain array has no stamp and ages
from its arrival (the watchdog bounds it). A command beyond the input limits is clamped and applied
(``commands:beyond_limit``). Gaps in the publisher's sequence numbers are counted as superseded.

One experiment per plant (:meth:`PlantLoop.set_sources`): with more than one node publishing commands, the safe
input is applied, an error names them, the ``foreign_source`` event is raised and every command is refused
(``commands:foreign_source``) until one is left; the next command then resumes control, as after a watchdog trip.

Lockstep (:class:`Lockstep`; docs/timing.md): the plant is the clock. It publishes the sample at t and advances
exactly one period only when the answer's command and the controller's record stamped t have both arrived; after
``steps`` periods it holds.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, Protocol

from smc_msgs_py.conversions import COMMAND_FAULTS, CommandError, clamp_command
from smc_msgs_py.faults import InputFaults
from smc_msgs_py.layouts import DIAGNOSTIC_EVENTS
from smc_plant_sim.plants.base import Plant

__all__ = ["FOREIGN_SOURCE", "LOCKSTEP_FIRST_TIMEOUT_S", "LOCKSTEP_START_NS", "LOCKSTEP_TIMEOUT_S", "MAX_CATCH_UP_S",
           "OVERSIZED", "STALE", "STALE_WARN_SHARE", "STAMP_FUTURE", "Lockstep", "PlantLoop"]

MAX_CATCH_UP_S = 1.0
"""Longest stretch of time one tick integrates (s); longer gaps are dropped, not simulated."""

FOREIGN_SOURCE = "foreign_source"
"""Input fault key (``commands:foreign_source``): a command refused because the input has several publishers."""

STALE = "stale"
"""Input fault key (``commands:stale``): a command answering a sample older than ``max_command_age_s``."""

STAMP_FUTURE = "stamp_future"
"""Input fault key (``commands:stamp_future``): a command answering a sample stamped after its own arrival."""

OVERSIZED = "oversized"
"""Input fault key (``commands:oversized``): a command longer than the loop's ``max_bytes``, refused unread."""

STALE_WARN_SHARE = 0.05
"""``/diagnostics`` warns when more than this share of the last second's steps had no fresh command."""

LOCKSTEP_START_NS = 1_000_000_000
"""Lockstep mode: the sim time (ns) of the first sample. Fixed, so that two runs stamp alike; not 0, because under
``use_sim_time`` a ROS time of 0 means "no /clock received yet"."""

LOCKSTEP_TIMEOUT_S = 2.0
"""Lockstep mode: wall time (s) the plant waits for the answer to a sample before it advances anyway with the
input in force (a controller that skipped a sample must not stall the run; counted in ``timeouts``)."""

LOCKSTEP_FIRST_TIMEOUT_S = 30.0
"""Lockstep mode: the same wait for the first sample's answer. A controller started beside the plant may match it
and answer seconds later under load (transient local hands it the sample); with the 2 s wait, a run once began
with the safe input for its first period."""


class Log(Protocol):
    """Where the loop's lines go (a node's rclpy logger; a test's recorder)."""

    def info(self, message: str) -> Any: ...
    def warning(self, message: str) -> Any: ...
    def error(self, message: str) -> Any: ...


Decode = Callable[[bytes], "tuple[tuple[float, ...], int | None]"]
"""Command bytes -> (input values, stamp of the sample answered in ns or None); raises what it refuses."""


class PlantLoop:
    """One plant stepped on the times it is given; see the module docstring.

    ``event(t_ns, name)`` is called when a :data:`~smc_msgs_py.layouts.DIAGNOSTIC_EVENTS` event happens (the node
    publishes a diagnostics record at once); ``now_ns()`` stamps the input fault log lines; ``status_t0_s`` is the
    start of the first :meth:`status` window (a steady clock in s).
    """

    def __init__(self, plant: Plant, rate_hz: float, command_timeout_s: float, max_command_age_s: float, *,
                 decode: Decode, max_bytes: int, log: Log, event: Callable[[int, str], None],
                 now_ns: Callable[[], int], command_topic: str = "commands", status_t0_s: float = 0.0) -> None:
        self.plant = plant
        self.rate_hz = float(rate_hz)
        self.period_s = 1.0 / self.rate_hz
        self.period_ns = round(1.0e9 / self.rate_hz)
        self.command_timeout_s = float(command_timeout_s)
        self.max_command_age_s = float(max_command_age_s)
        self.command_topic = command_topic
        self.max_bytes = int(max_bytes)
        self.safe = tuple(float(x) for x in plant.safe_input())
        self.u_lo, self.u_hi = (float(x) for x in plant.input_limits)
        self._decode = decode
        self._log = log
        self._event = event
        self.input_faults = InputFaults([f"commands:{r}" for r in (*COMMAND_FAULTS, STALE, STAMP_FUTURE,
                                                                   FOREIGN_SOURCE, OVERSIZED)],
                                        log.warning, lambda: now_ns() * 1.0e-9)
        self.t_ns: int | None = None            # the plant's time
        self.t_first_ns: int | None = None      # the first tick's
        self.u: tuple[float, ...] = self.safe   # the input in force
        self.last_cmd_ns: int | None = None     # arrival of the last accepted command
        self.watchdog_active = True
        self.foreign = False
        self.command_sources = 0
        self.steps = 0
        self.steps_commanded = 0
        self.steps_stale = 0
        self.commands_accepted = 0
        self.commands_rejected = 0
        self.commands_stale = 0
        self.commands_superseded = 0
        self.last_rejection = ""
        self._fresh = False
        self._last_seq: int | None = None
        self._last_tick_ns: int | None = None
        self._window_steps = 0
        self._window_t0_ns: int | None = None
        self._window_max_ns = 0
        self._window_max_age_ns = -1
        self._status_prev = (float(status_t0_s), 0, 0, 0)

    # -- time -------------------------------------------------------------------------------------------
    def advance_to(self, t_ns: int) -> None:
        """Integrate the plant from its time to ``t_ns`` (at most :data:`MAX_CATCH_UP_S`) with the input in force."""
        if self.t_ns is None:
            self.t_ns = t_ns
            return
        dt_s = (t_ns - self.t_ns) * 1.0e-9
        if dt_s <= 0.0:
            return
        dt_s = min(dt_s, MAX_CATCH_UP_S)
        max_step = 10.0 * self.period_s
        u = self.u
        while dt_s > max_step:
            self.plant.step(u, max_step)
            dt_s -= max_step
        self.plant.step(u, dt_s)
        self.t_ns = t_ns

    def step(self, t_ns: int) -> Any:
        """The tick at ``t_ns``: advance, count it, and return the plant's measurement to publish."""
        self.advance_to(t_ns)
        if self.t_first_ns is None:
            self.t_first_ns = t_ns
            self._window_t0_ns = t_ns
        if self._last_tick_ns is not None:
            self._window_max_ns = max(self._window_max_ns, t_ns - self._last_tick_ns)
        self._last_tick_ns = t_ns
        self.steps += 1
        self._window_steps += 1
        if self.last_cmd_ns is not None:
            self.steps_commanded += 1
            if not self._fresh:
                self.steps_stale += 1
        self._fresh = False
        return self.plant.measure()

    def watch(self, t_ns: int) -> None:
        """The watchdog, decided at the tick at ``t_ns`` for the next interval."""
        if not self.watchdog_active and self.last_cmd_ns is not None:
            age = (t_ns - self.last_cmd_ns) * 1.0e-9
            if age > self.command_timeout_s:
                self.watchdog_active = True
                self.u = self.safe
                self._log.warning(
                    f"watchdog: no command for {age * 1e3:.1f} ms (timeout {self.command_timeout_s * 1e3:g} ms); "
                    f"applying the safe input {self.safe}"
                )
                self._event(t_ns, "watchdog_tripped")

    # -- commands ---------------------------------------------------------------------------------------
    def receive(self, data: bytes, arrival_ns: int, seq: object = None) -> None:
        """One command as received (its bytes, its arrival, the publisher's sequence number if known)."""
        if isinstance(seq, int):
            if self._last_seq is not None and seq > self._last_seq + 1:
                self.commands_superseded += seq - self._last_seq - 1
            self._last_seq = seq
        if len(data) > self.max_bytes:
            self.commands_rejected += 1
            self.last_rejection = f"{len(data)} bytes, more than {self.max_bytes}"
            self.input_faults.count(f"commands:{OVERSIZED}", f"command refused unread: {self.last_rejection}")
            return
        try:
            u, stamp = self._decode(data)
        except (CommandError, TypeError, ValueError, OverflowError, RuntimeError) as err:
            self.commands_rejected += 1
            self.last_rejection = str(err)[:400]
            self.input_faults.count(f"commands:{getattr(err, 'reason', 'layout')}", f"command refused: {err}")
            return
        self.offer(u, stamp, arrival_ns)

    def offer(self, u: Sequence[float], stamp_ns: int | None, arrival_ns: int) -> None:
        """A decoded command: refused if stale or from the future or while several sources publish, else clamped
        to the input limits and applied from ``arrival_ns`` on."""
        age_ns = 0 if stamp_ns is None else arrival_ns - stamp_ns
        if age_ns < 0:
            self.commands_rejected += 1
            self.input_faults.count(f"commands:{STAMP_FUTURE}", f"command refused: it answers a sample stamped "
                                    f"{-age_ns * 1e-9:.6f} s after its arrival")
            return
        if age_ns * 1.0e-9 > self.max_command_age_s:
            self.commands_stale += 1
            self.input_faults.count(f"commands:{STALE}", f"command refused: it answers a sample {age_ns * 1e-9:.4f} "
                                    f"s old (max_command_age_s {self.max_command_age_s:g})")
            return
        u, clamped = clamp_command(u, self.u_lo, self.u_hi)
        if clamped:
            self.input_faults.count("commands:beyond_limit",
                                    f"command beyond the input limits [{self.u_lo:g}, {self.u_hi:g}]: clamped")
        if self.foreign:  # counted by reason (input faults), not with the malformed ones
            self.input_faults.count(f"commands:{FOREIGN_SOURCE}",
                                    f"command refused: {self.command_sources} publishers on {self.command_topic}")
            return
        self.advance_to(arrival_ns)
        self.last_cmd_ns = arrival_ns
        self._fresh = True
        self.commands_accepted += 1
        self._window_max_age_ns = max(self._window_max_age_ns, age_ns)
        self.u = u
        if self.watchdog_active:
            self.watchdog_active = False
            self._log.info("commands received: control starts" if self.commands_accepted == 1 else
                           "commands resumed: watchdog released")
            self._event(arrival_ns, "commands_resumed")

    def set_sources(self, names: Sequence[str], t_ns: int) -> None:
        """The nodes now publishing commands (counted by the node on the graph), as of ``t_ns``."""
        n = len(names)
        self.command_sources = n
        if n > 1 and not self.foreign:
            self.foreign = True
            self.advance_to(t_ns)
            self.u = self.safe
            self.watchdog_active = True
            self._log.error(
                f"{n} publishers on {self.command_topic} ({', '.join(sorted(names))}): a second command source is a "
                f"fault; applying the safe input {self.safe} until one is left")
            self._event(t_ns, "foreign_source")
        elif n <= 1 and self.foreign:
            self.foreign = False
            self._log.warning(f"{n} publisher(s) on {self.command_topic}: the next command resumes control")

    # -- what the diagnostics carry ---------------------------------------------------------------------
    def ticks_missed(self, t_ns: int, skipped: int | None = None) -> int:
        """Periods up to ``t_ns`` that had no tick: what the node's phase clock ``skipped`` if it has one, else the
        elapsed periods since the first tick less the ticks made (an rclpy timer skips every period it is a whole
        period late for). The plant integrates across a skipped period but publishes no sample for it."""
        if skipped is not None:
            return skipped
        if self.t_first_ns is None:
            return 0
        return max(0, (t_ns - self.t_first_ns) // self.period_ns + 1 - self.steps)

    def record(self, t_ns: int, event: str, skipped: int | None = None, caught_up: int = 0) -> dict[str, Any]:
        """The values of a ``/plant/diagnostics`` record at ``t_ns`` (:func:`smc_msgs_py.layouts.
        plant_diagnostics_layout`); a ``periodic`` one also closes the window of its ``window_*`` values."""
        nan = math.nan
        age = (t_ns - self.last_cmd_ns) * 1.0e-9 if self.last_cmd_ns is not None else nan
        elapsed = (t_ns - self.t_first_ns) * 1.0e-9 if self.t_first_ns is not None else 0.0
        values: dict[str, Any] = {
            "stamp_s": t_ns * 1.0e-9,
            "event": DIAGNOSTIC_EVENTS[event],
            "watchdog_active": 1.0 if self.watchdog_active else 0.0,
            "command_age_s": age,
            "command_timeout_s": self.command_timeout_s,
            "steps": self.steps,
            "steps_commanded": self.steps_commanded,
            "steps_without_fresh_command": self.steps_stale,
            "share_without_fresh_command": (self.steps_stale / self.steps_commanded if self.steps_commanded
                                            else nan),
            "commands_accepted": self.commands_accepted,
            "commands_rejected": self.commands_rejected,
            "commands_stale": self.commands_stale,
            "commands_superseded": self.commands_superseded,
            "max_command_age_s": self.max_command_age_s,
            "mean_rate_hz": (self.steps - 1) / elapsed if elapsed > 0.0 else nan,
            "ticks_missed": self.ticks_missed(t_ns, skipped),
            "ticks_caught_up": caught_up,
            "applied_input": self.u,
            "command_sources": float(self.command_sources),
        }
        if event == "periodic":
            window = (t_ns - self._window_t0_ns) * 1.0e-9 if self._window_t0_ns is not None else 0.0
            values["window_rate_hz"] = self._window_steps / window if window > 0.0 else nan
            values["window_max_period_s"] = self._window_max_ns * 1.0e-9
            values["window_max_command_age_s"] = (self._window_max_age_ns * 1.0e-9 if self._window_max_age_ns >= 0
                                                  else nan)
            self._window_max_age_ns = -1
            self._window_steps = 0
            self._window_t0_ns = t_ns
            self._window_max_ns = 0
        return values

    def status(self, t_s: float) -> tuple[str, str, dict[str, Any]]:
        """``/diagnostics``: (``ok``, ``warn`` or ``error``; message; values since the previous call at ``t_s``,
        a steady clock in s)."""
        steps, stale, commanded = self.steps, self.steps_stale, self.steps_commanded
        t0, steps0, stale0, commanded0 = self._status_prev
        self._status_prev = (t_s, steps, stale, commanded)
        rate = (steps - steps0) / (t_s - t0) if t_s > t0 else math.nan
        share = (stale - stale0) / (commanded - commanded0) if commanded > commanded0 else math.nan
        if self.foreign:
            level, text = "error", f"{self.command_sources} command sources: safe input applied"
        elif self.watchdog_active:
            level, text = "warn", ("waiting for commands: safe input applied" if self.last_cmd_ns is None else
                                   "watchdog tripped: no commands, safe input applied")
        elif share > STALE_WARN_SHARE:
            level, text = "warn", f"{100.0 * share:.1f} % of steps without a fresh command"
        else:
            level, text = "ok", "commands applied"
        values: dict[str, Any] = {
            "rate_hz": rate, "nominal_rate_hz": self.rate_hz, "stale_fraction": share,
            "watchdog": "tripped" if self.watchdog_active else "released",
            "command_timeout_s": self.command_timeout_s, "command_topic": self.command_topic,
            "command_sources": self.command_sources, "commands_accepted": self.commands_accepted,
            "commands_rejected": self.commands_rejected, "commands_stale": self.commands_stale,
            "commands_superseded": self.commands_superseded, "max_command_age_s": self.max_command_age_s,
            "faults_total": self.input_faults.total,
            "applied_input": self.u,
        }
        values.update({f"faults {k}": n for k, n in self.input_faults.counts.items() if n})
        return level, text, values


class Lockstep:
    """The lockstep step rule: time is a step counter (:attr:`t_ns`), advanced one period per answered sample.

    States: ``armed`` (no sample yet) until :meth:`start` (the first reference preview arrived: the origin is fixed
    and the recorder subscribed); ``running``: the sample at :attr:`t_ns` is out (:meth:`wait`), and :meth:`ready`
    says when both the answer's command (accepted: the loop's ``commands_accepted`` grew) and the controller's
    record stamped t (:meth:`answer`) have come; ``done`` after ``steps`` periods (0 = never): the plant holds, so
    a bag's content does not depend on when the nodes are stopped. :meth:`overdue` lets a run go on, with the input
    in force, past a sample left unanswered for :data:`LOCKSTEP_TIMEOUT_S` of wall time. ``/clock`` goes out every
    ``clock_period_s`` of sim time on the period grid (and at the last sample); the periodic diagnostics every
    ``1 / diagnostics_rate_hz`` of sim time.
    """

    def __init__(self, rate_hz: float, diagnostics_rate_hz: float, clock_period_s: float, steps: int,
                 log: Log) -> None:
        self.period_ns = round(1.0e9 / rate_hz)
        self.diag_ns = max(self.period_ns, round(1.0e9 / diagnostics_rate_hz))
        self.clock_ns = max(1, round(clock_period_s * 1.0e9) // self.period_ns) * self.period_ns
        self.steps_left = steps if steps > 0 else -1
        self.t_ns = LOCKSTEP_START_NS
        self.state = "armed"
        self.timeouts = 0
        self._log = log
        self._accepted0 = 0
        self._answered = False
        self._any_answer = False
        self._wait_t0_s = 0.0

    def start(self) -> bool:
        """A reference preview arrived: True if that starts the run (the first sample is due)."""
        if self.state != "armed":
            return False
        self.state = "running"
        self._log.info(f"lockstep: reference seen, first sample at {self.t_ns} ns (sim time)")
        return True

    def clock_due(self) -> bool:
        """Whether ``/clock`` goes out with the sample at :attr:`t_ns`."""
        return (self.t_ns - LOCKSTEP_START_NS) % self.clock_ns == 0 or self.steps_left == 0

    def diag_due(self) -> bool:
        """Whether a periodic diagnostics record goes out with the sample at :attr:`t_ns`."""
        return self.t_ns > LOCKSTEP_START_NS and (self.t_ns - LOCKSTEP_START_NS) % self.diag_ns == 0

    def wait(self, accepted: int, wall_s: float) -> None:
        """The sample is out (``accepted`` commands so far, at wall time ``wall_s``): wait for its answer."""
        self._accepted0 = accepted
        self._answered = False
        self._wait_t0_s = wall_s

    def answer(self, stamp_ns: int) -> bool:
        """A controller record stamped ``stamp_ns``: True if it answers the sample at :attr:`t_ns`."""
        if 2 * abs(stamp_ns - self.t_ns) < self.period_ns:
            self._answered = True
            return True
        return False

    def ready(self, accepted: int) -> bool:
        """Whether the sample is answered (record and command, ``accepted`` commands so far): advance."""
        if self.state == "running" and self._answered and accepted > self._accepted0:
            self._any_answer = True
            return True
        return False

    def advance(self, steps: int) -> bool:
        """One period on (True: the next sample is due), or hold once ``steps`` periods are done (the loop's
        ``steps`` so far go in the log line)."""
        if self.steps_left == 0:
            if self.state != "done":
                self.state = "done"
                self._log.info(f"lockstep: {steps - 1} periods done at {self.t_ns} ns; holding")
            return False
        self.steps_left -= 1
        self.t_ns += self.period_ns
        return True

    def overdue(self, wall_s: float) -> bool:
        """Whether the running sample went unanswered too long at wall time ``wall_s`` (counted and logged)."""
        if self.state != "running":
            return False
        limit = LOCKSTEP_TIMEOUT_S if self._any_answer else LOCKSTEP_FIRST_TIMEOUT_S
        if wall_s - self._wait_t0_s <= limit:
            return False
        self.timeouts += 1
        self._log.warning(f"lockstep: no answer to the sample at {self.t_ns} ns within {limit:g} s; advancing with "
                          f"the input in force ({self.timeouts} so far)")
        return True
