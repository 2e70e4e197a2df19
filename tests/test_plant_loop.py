"""The plant node's loop without ROS: times and commands fed by hand, the watchdog, freshness, catch-up, counters,
command sources and the lockstep step rule asserted (smc_plant_sim.loop)."""

from __future__ import annotations

from collections.abc import Sequence
from types import SimpleNamespace
from typing import Any, cast

import pytest

from smc_msgs_py.conversions import CommandError
from smc_plant_sim.loop import (
    LOCKSTEP_FIRST_TIMEOUT_S,
    LOCKSTEP_START_NS,
    LOCKSTEP_TIMEOUT_S,
    MAX_CATCH_UP_S,
    Lockstep,
    PlantLoop,
)
from smc_plant_sim.plants.base import Plant
from smc_plant_sim.registry import plant_class

MS = 1_000_000
T0 = 5_000 * MS  # the first tick's time (ns)


class FakePlant:
    """One input in volts; remembers every step (u, dt_s)."""

    input_mode = "voltage"
    input_names = ("u",)
    input_limits = (-12.0, 12.0)

    def __init__(self) -> None:
        self.steps: list[tuple[tuple[float, ...], float]] = []

    def safe_input(self) -> tuple[float, ...]:
        return (-1.5,)

    def step(self, u: Sequence[float], dt_s: float) -> None:
        self.steps.append((tuple(u), dt_s))

    def measure(self) -> Any:
        return SimpleNamespace(position=(0.0,), velocity=(0.0,), effort=(0.0,))

    def integrated(self, u: tuple[float, ...] | None = None) -> float:
        return sum(dt for v, dt in self.steps if u is None or v == u)


class Log:
    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []

    def info(self, text: str) -> None:
        self.lines.append(("info", text))

    def warning(self, text: str) -> None:
        self.lines.append(("warning", text))

    def error(self, text: str) -> None:
        self.lines.append(("error", text))

    def text(self, level: str) -> str:
        return "\n".join(t for lv, t in self.lines if lv == level)


def decode(data: bytes) -> tuple[tuple[float, ...], int | None]:
    """Test wire format: b"v=<volts>" or b"v=<volts>@<stamp ns>"; b"unit" is a command of the wrong unit."""
    if data == b"unit":
        raise CommandError("wrong unit", reason="wrong_unit")
    value, _, stamp = data.decode().removeprefix("v=").partition("@")
    return (float(value),), (int(stamp) if stamp else None)


def make_loop(plant: Any = None, timeout_s: float = 0.05, max_age_s: float = 0.005,
              max_bytes: int = 64) -> tuple[PlantLoop, Log, list[tuple[int, str]]]:
    log, events = Log(), []
    loop = PlantLoop(cast(Plant, plant if plant is not None else FakePlant()), 1000.0, timeout_s, max_age_s,
                     decode=decode, max_bytes=max_bytes, log=log, event=lambda t, e: events.append((t, e)),
                     now_ns=lambda: T0, command_topic="/controller/commands")
    return loop, log, events


def tick(loop: PlantLoop, t_ns: int) -> None:
    loop.step(t_ns)
    loop.watch(t_ns)


def test_the_watchdog_trips_at_the_first_tick_after_command_timeout_s_and_the_next_command_resumes() -> None:
    loop, log, events = make_loop(timeout_s=0.05)
    tick(loop, T0)
    assert loop.watchdog_active and loop.u == (-1.5,)  # no command yet: the safe input
    loop.offer((3.0,), None, T0 + MS)
    assert not loop.watchdog_active and loop.u == (3.0,)
    assert events == [(T0 + MS, "commands_resumed")] and "commands received: control starts" in log.text("info")
    for k in range(2, 52):  # ticks up to 50 ms after the command: still under control
        tick(loop, T0 + k * MS)
        assert not loop.watchdog_active, f"tripped {k - 1} ms after the command"
    tick(loop, T0 + 52 * MS)  # 51 ms after it
    assert loop.watchdog_active and loop.u == (-1.5,)
    assert events[-1] == (T0 + 52 * MS, "watchdog_tripped")
    assert "watchdog: no command for 51.0 ms (timeout 50 ms)" in log.text("warning")
    loop.offer((2.0,), None, T0 + 60 * MS)
    assert not loop.watchdog_active and loop.u == (2.0,) and events[-1] == (T0 + 60 * MS, "commands_resumed")
    assert "commands resumed: watchdog released" in log.text("info")


def test_a_changed_command_timeout_s_is_what_the_watchdog_compares() -> None:
    loop, _, _ = make_loop(timeout_s=0.05)
    loop.offer((3.0,), None, T0)
    loop.command_timeout_s = 0.01
    tick(loop, T0 + 10 * MS)
    assert not loop.watchdog_active
    tick(loop, T0 + 11 * MS)
    assert loop.watchdog_active


def test_a_command_answering_a_sample_older_than_max_command_age_s_is_refused_and_counted() -> None:
    loop, _, _ = make_loop(max_age_s=0.005)
    arrival = T0 + 20 * MS
    loop.offer((4.0,), arrival - 6 * MS, arrival)
    assert loop.commands_stale == 1 and loop.input_faults.counts["commands:stale"] == 1
    assert loop.commands_accepted == 0 and loop.watchdog_active and loop.u == (-1.5,)
    loop.offer((4.0,), arrival - 5 * MS, arrival)  # exactly the limit: fresh enough
    assert loop.commands_accepted == 1 and loop.u == (4.0,)
    loop.max_command_age_s = 0.001
    loop.offer((5.0,), arrival - 2 * MS, arrival)
    assert loop.commands_stale == 2 and loop.u == (4.0,)


def test_a_command_stamped_after_its_arrival_is_refused_and_one_without_a_stamp_is_fresh() -> None:
    loop, _, _ = make_loop()
    loop.offer((4.0,), T0 + 1, T0)
    assert loop.commands_rejected == 1 and loop.input_faults.counts["commands:stamp_future"] == 1
    assert loop.commands_accepted == 0
    loop.offer((4.0,), None, T0)
    assert loop.commands_accepted == 1 and loop.input_faults.total == 1


def test_oversized_and_malformed_commands_are_refused_by_reason_and_beyond_limit_ones_clamped() -> None:
    loop, _, _ = make_loop(max_bytes=16)
    loop.receive(b"v=1.0" + b" " * 20, T0)  # longer than max_bytes: never decoded
    assert loop.last_rejection == "25 bytes, more than 16"
    loop.receive(b"unit", T0)
    loop.receive(b"v=nonsense", T0)  # the decoder's ValueError: a layout fault
    assert loop.commands_rejected == 3 and loop.commands_accepted == 0
    counts = loop.input_faults.counts
    assert (counts["commands:oversized"], counts["commands:wrong_unit"], counts["commands:layout"]) == (1, 1, 1)
    loop.receive(b"v=40.0", T0)
    assert loop.u == (12.0,) and counts["commands:beyond_limit"] == 1 and loop.commands_accepted == 1


def test_gaps_in_the_publishers_sequence_numbers_are_counted_as_superseded() -> None:
    loop, _, _ = make_loop()
    for seq in (1, 2, 5, 6, 10):
        loop.receive(b"v=1.0", T0, seq)
    assert loop.commands_superseded == 2 + 3 and loop.commands_accepted == 5


def test_a_tick_integrates_from_the_previous_one_and_a_command_from_its_arrival() -> None:
    plant = FakePlant()
    loop, _, _ = make_loop(plant)
    tick(loop, T0)
    assert plant.steps == []  # the first tick only sets the plant's time
    loop.offer((3.0,), None, T0 + 400_000)  # arrives 0.4 ms after the tick
    tick(loop, T0 + MS)
    assert plant.integrated((-1.5,)) == pytest.approx(4.0e-4) and plant.integrated((3.0,)) == pytest.approx(6.0e-4)
    assert loop.t_ns == T0 + MS


def test_a_long_gap_is_integrated_for_max_catch_up_s_only_in_steps_of_ten_periods_at_most() -> None:
    plant = FakePlant()
    loop, _, _ = make_loop(plant)
    tick(loop, T0)
    tick(loop, T0 + 5_000 * MS)  # the process was suspended for 5 s
    assert plant.integrated() == pytest.approx(MAX_CATCH_UP_S)
    assert max(dt for _, dt in plant.steps) <= 10.0e-3 + 1e-12
    assert loop.t_ns == T0 + 5_000 * MS
    plant.steps.clear()
    tick(loop, T0 + 5_001 * MS)
    assert plant.integrated() == pytest.approx(1.0e-3)  # and then on as before


def test_steps_without_a_fresh_command_are_counted_from_the_first_command_on() -> None:
    loop, _, _ = make_loop(timeout_s=1.0)
    for k in range(3):
        tick(loop, T0 + k * MS)
    loop.offer((1.0,), None, T0 + 2 * MS + 1)
    for k in range(3, 7):  # a fresh command before the tick at 3 ms only
        tick(loop, T0 + k * MS)
    assert (loop.steps, loop.steps_commanded, loop.steps_stale) == (7, 4, 3)
    rec = loop.record(T0 + 6 * MS, "periodic")
    assert rec["share_without_fresh_command"] == pytest.approx(0.75) and rec["commands_accepted"] == 1
    assert rec["watchdog_active"] == 0.0 and rec["applied_input"] == (1.0,) and rec["ticks_missed"] == 0
    assert rec["window_rate_hz"] == pytest.approx(7 / 6e-3) and rec["window_max_period_s"] == pytest.approx(1e-3)
    tick(loop, T0 + 9 * MS)  # two periods had no tick
    assert loop.record(T0 + 9 * MS, "periodic")["ticks_missed"] == 2
    assert loop.record(T0 + 9 * MS, "periodic", skipped=5)["ticks_missed"] == 5  # the phase clock's own count


def test_a_second_command_source_applies_the_safe_input_and_refuses_commands_until_one_is_left() -> None:
    loop, log, events = make_loop(timeout_s=1.0)
    loop.set_sources(["/controller"], T0)
    loop.offer((3.0,), None, T0)
    assert not loop.foreign and loop.u == (3.0,)
    loop.set_sources(["/controller", "/intruder"], T0 + MS)
    assert loop.foreign and loop.watchdog_active and loop.u == (-1.5,) and loop.command_sources == 2
    assert events[-1] == (T0 + MS, "foreign_source")
    assert "2 publishers on /controller/commands (/controller, /intruder)" in log.text("error")
    loop.offer((3.0,), None, T0 + 2 * MS)
    assert loop.input_faults.counts["commands:foreign_source"] == 1 and loop.commands_accepted == 1
    assert loop.u == (-1.5,) and loop.record(T0 + 2 * MS, "foreign_source")["command_sources"] == 2.0
    assert loop.status(1.0)[0] == "error"
    loop.set_sources(["/controller"], T0 + 3 * MS)
    assert not loop.foreign and loop.u == (-1.5,)  # still safe until the next command
    assert "1 publisher(s) on /controller/commands: the next command resumes control" in log.text("warning")
    loop.offer((2.0,), None, T0 + 4 * MS)
    assert loop.u == (2.0,) and not loop.watchdog_active and events[-1] == (T0 + 4 * MS, "commands_resumed")


def test_diagnostics_status_says_waiting_tripped_stale_or_ok() -> None:
    loop, _, _ = make_loop(timeout_s=0.05)
    assert loop.status(1.0)[:2] == ("warn", "waiting for commands: safe input applied")
    for k in range(10):
        loop.offer((1.0,), None, T0 + k * MS - 1)
        tick(loop, T0 + k * MS)
    level, text, values = loop.status(2.0)
    assert (level, text) == ("ok", "commands applied") and values["rate_hz"] == pytest.approx(10.0)
    for k in range(10, 20):
        tick(loop, T0 + k * MS)  # no fresh command
    assert loop.status(3.0)[:2] == ("warn", "100.0 % of steps without a fresh command")
    tick(loop, T0 + 80 * MS)
    assert loop.status(4.0)[:2] == ("warn", "watchdog tripped: no commands, safe input applied")


def test_the_real_plant_gets_its_own_safe_input_from_the_watchdog() -> None:
    plant = plant_class("sea")()
    loop, _, _ = make_loop(plant, timeout_s=0.01)
    loop.offer((1.0,) * len(plant.input_names), None, T0)
    for k in range(1, 13):
        tick(loop, T0 + k * MS)
    assert loop.watchdog_active and loop.u == tuple(float(x) for x in plant.safe_input())


def test_lockstep_advances_one_period_per_sample_answered_by_record_and_command_then_holds() -> None:
    log = Log()
    ls = Lockstep(1000.0, 10.0, 0.01, 3, log)
    assert ls.state == "armed" and ls.t_ns == LOCKSTEP_START_NS and not ls.ready(1)
    assert ls.start() and ls.state == "running" and not ls.start()
    ls.wait(0, 0.0)
    assert not ls.ready(1)  # the command alone does not answer
    assert not ls.answer(LOCKSTEP_START_NS + MS) and not ls.ready(1)  # a record of another sample
    assert ls.answer(LOCKSTEP_START_NS + 400_000) and not ls.ready(0)  # the record without the command
    assert ls.ready(1)
    periods = 0
    while ls.advance(periods + 1):
        periods += 1
        ls.wait(periods, 0.0)
    assert periods == 3 and ls.t_ns == LOCKSTEP_START_NS + 3 * MS and ls.state == "done"
    assert "lockstep: 3 periods done" in log.text("info")
    assert not ls.advance(4) and ls.t_ns == LOCKSTEP_START_NS + 3 * MS


def test_lockstep_clock_and_diagnostics_are_on_the_sim_time_grid() -> None:
    ls = Lockstep(1000.0, 100.0, 0.005, 0, Log())
    due = []
    for _ in range(20):
        due.append((ls.clock_due(), ls.diag_due()))
        ls.advance(0)
    assert [k for k, (c, _) in enumerate(due) if c] == [0, 5, 10, 15]
    assert [k for k, (_, d) in enumerate(due) if d] == [10]


def test_lockstep_goes_on_past_an_unanswered_sample_after_the_first_then_the_normal_timeout() -> None:
    log = Log()
    ls = Lockstep(1000.0, 10.0, 0.01, 0, log)
    assert not ls.overdue(1.0e6)  # armed: nothing to wait for
    ls.start()
    ls.wait(0, 100.0)
    assert not ls.overdue(100.0 + LOCKSTEP_FIRST_TIMEOUT_S)
    assert ls.overdue(100.0 + LOCKSTEP_FIRST_TIMEOUT_S + 0.1) and ls.timeouts == 1
    ls.advance(1)
    ls.wait(0, 200.0)
    ls.answer(ls.t_ns)
    assert ls.ready(1)  # answered once: from now on the short wait
    ls.advance(2)
    ls.wait(1, 300.0)
    assert not ls.overdue(300.0 + LOCKSTEP_TIMEOUT_S) and ls.overdue(300.0 + LOCKSTEP_TIMEOUT_S + 0.1)
    assert ls.timeouts == 2 and "no answer to the sample" in log.text("warning")
