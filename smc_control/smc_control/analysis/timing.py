"""Timing of a recorded loop: plant rate and period, command latency, stale commands.

All inputs are integer nanoseconds (exact); results are in the units their names say.
Definitions (also in ``docs/analysis.md``):

``plant_rate_hz``
    (N - 1) / (t_stamp[N-1] - t_stamp[0]) over the N plant samples (``/joint_states``
    header stamps): the mean rate the plant actually published at.
``period_p50_ms``, ``period_p99_ms``, ``period_max_ms``
    Percentiles (numpy's linear interpolation between order statistics) and maximum of
    the differences of consecutive plant stamps. A lost or late tick shows as a long period.
``latency_p50_ms``, ``latency_p99_ms``, ``latency_max_ms``
    For each command that says which plant sample it answers, its receive (log) time in
    the bag minus that sample's header stamp. When commands carry no such stamp, a command
    is taken to answer the latest plant sample the recorder had received before it
    (causal pairing on the recorder's clock). The ROS clock of the nodes and the
    recorder's log clock are the same system clock in a run on one machine; with
    ``use_sim_time`` they are not, and these numbers mean nothing (the analysis says so
    when latencies come out negative).
``stale_command_fraction``
    The fraction of plant steps (intervals between consecutive plant samples) taken
    without a fresh command. When the plant reports it (a per-step freshness flag, e.g.
    in its diagnostics) that flag is used as is; otherwise a step k -> k+1 counts as fresh
    when a command answering sample k (or, without answered stamps, any command) was
    received between the receive times of samples k and k+1.
``messages``
    Message count per topic, from the bag's index.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from smc_msgs_py.errors import SmcError

__all__ = [
    "NS_PER_MS",
    "TimingError",
    "command_latency_ns",
    "loop_timing",
    "period_stats",
    "stale_steps",
]

NS_PER_MS = 1.0e6
NS_PER_S = 1.0e9


class TimingError(SmcError, ValueError):
    """The timing cannot be computed from what was recorded (too few samples, unordered stamps)."""


def _as_ns(values: Any, name: str) -> NDArray[np.int64]:
    arr = np.asarray(values)
    if arr.ndim != 1:
        raise TimingError(f"{name}: expected a 1-D array of nanosecond times, got shape {arr.shape}")
    return arr.astype(np.int64, copy=False)


def period_stats(stamps_ns: Any) -> dict[str, float]:
    """Rate and period statistics of a sample sequence (see the module docstring)."""
    t = _as_ns(stamps_ns, "plant stamps")
    if t.size < 2:
        raise TimingError(f"plant stamps: {t.size} sample(s); the period needs at least two")
    periods = np.diff(t).astype(float)
    if np.any(periods <= 0.0):
        bad = int(np.argmax(periods <= 0.0))
        raise TimingError(f"plant stamps are not strictly increasing (sample {bad + 1}: {int(periods[bad])} ns)")
    span = float(t[-1] - t[0])
    return {
        "plant_rate_hz": (t.size - 1) / (span / NS_PER_S),
        "period_p50_ms": float(np.percentile(periods, 50.0)) / NS_PER_MS,
        "period_p99_ms": float(np.percentile(periods, 99.0)) / NS_PER_MS,
        "period_max_ms": float(np.max(periods)) / NS_PER_MS,
    }


def command_latency_ns(state_stamp_ns: Any, state_recv_ns: Any, command_recv_ns: Any,
                       answered_stamp_ns: Any | None = None) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Per command: (latency in ns, index of the plant sample it answers; -1 when it answers none).

    With ``answered_stamp_ns`` (one stamp per command) the sample is found by its stamp;
    a stamp that matches no recorded sample gives index -1 and is left out of the latency.
    Without, each command answers the latest sample received before it.
    """
    stamps = _as_ns(state_stamp_ns, "plant stamps")
    recv = _as_ns(state_recv_ns, "plant receive times")
    cmd = _as_ns(command_recv_ns, "command receive times")
    if answered_stamp_ns is not None:
        answered = _as_ns(answered_stamp_ns, "answered stamps")
        if answered.size != cmd.size:
            raise TimingError(f"{answered.size} answered stamps for {cmd.size} commands")
        index = np.full(cmd.size, -1, dtype=np.int64)
        if stamps.size:
            order = np.argsort(stamps, kind="stable")
            ordered = stamps[order]
            pos = np.clip(np.searchsorted(ordered, answered), 0, stamps.size - 1)
            hit = ordered[pos] == answered
            index[hit] = order[pos[hit]]
    else:
        # latest sample whose receive time is <= the command's receive time
        index = (np.searchsorted(recv, cmd, side="right") - 1).astype(np.int64)
    ok = index >= 0
    latency = np.full(cmd.size, np.iinfo(np.int64).min, dtype=np.int64)
    latency[ok] = cmd[ok] - stamps[index[ok]]
    return latency, index


def stale_steps(state_recv_ns: Any, command_recv_ns: Any, answered_index: Any | None = None) -> NDArray[np.bool_]:
    """Per plant step k -> k+1 (N - 1 of them): True when no fresh command came in for it.

    Fresh means received between the receive times of samples k and k+1 and, when
    ``answered_index`` is given, answering sample k.
    """
    recv = _as_ns(state_recv_ns, "plant receive times")
    cmd = _as_ns(command_recv_ns, "command receive times")
    n_steps = max(recv.size - 1, 0)
    fresh = np.zeros(n_steps, dtype=bool)
    if n_steps == 0 or cmd.size == 0:
        return ~fresh
    slot = np.searchsorted(recv, cmd, side="right") - 1  # the step whose window holds the command
    inside = (slot >= 0) & (slot < n_steps)
    if answered_index is not None:
        idx = np.asarray(answered_index, dtype=np.int64)
        inside &= idx == slot
    fresh[slot[inside]] = True
    return ~fresh


MAX_SAME_CLOCK_LATENCY_MS = 10_000.0
"""A median command latency outside 0 to 10 s means the stamps and the log times are on different clocks."""


def _latency_stats(latency_ns: NDArray[np.int64]) -> dict[str, float | None]:
    valid = latency_ns[latency_ns != np.iinfo(np.int64).min].astype(float)
    if valid.size == 0:
        return {"latency_p50_ms": None, "latency_p99_ms": None, "latency_max_ms": None}
    return {
        "latency_p50_ms": float(np.percentile(valid, 50.0)) / NS_PER_MS,
        "latency_p99_ms": float(np.percentile(valid, 99.0)) / NS_PER_MS,
        "latency_max_ms": float(np.max(valid)) / NS_PER_MS,
    }


def loop_timing(state_stamp_ns: Any, state_recv_ns: Any, command_recv_ns: Any | None, *,
                answered_stamp_ns: Any | None = None, stale_flags: Any | None = None,
                messages: Mapping[str, int] | None = None) -> dict[str, Any]:
    """Every timing figure of one run (see the module docstring); ``command_recv_ns`` None: no command topic."""
    out: dict[str, Any] = dict(period_stats(state_stamp_ns))
    notes: list[str] = []
    if command_recv_ns is None or np.asarray(command_recv_ns).size == 0:
        out.update({"latency_p50_ms": None, "latency_p99_ms": None, "latency_max_ms": None})
        out["stale_command_fraction"] = 1.0 if stale_flags is None else float(np.mean(np.asarray(stale_flags, bool)))
        out["commands_answered"] = 0
        notes.append("no command recorded")
    else:
        latency, index = command_latency_ns(state_stamp_ns, state_recv_ns, command_recv_ns, answered_stamp_ns)
        out.update(_latency_stats(latency))
        out["commands_answered"] = int(np.count_nonzero(index >= 0))
        p50 = out["latency_p50_ms"]
        if p50 is not None and not 0.0 <= p50 <= MAX_SAME_CLOCK_LATENCY_MS:
            # a lockstep run stamps simulated time, the bag logs wall time: their difference is no latency
            out.update({"latency_p50_ms": None, "latency_p99_ms": None, "latency_max_ms": None})
            notes.append(f"no latency: the nodes' stamps and the bag's log times are on different clocks (median "
                         f"difference {p50:.3g} ms; a lockstep run stamps simulated time)")
        if stale_flags is not None:
            flags = np.asarray(stale_flags, dtype=bool)
            out["stale_command_fraction"] = float(np.mean(flags)) if flags.size else 0.0
        else:
            answered = index if answered_stamp_ns is not None else None
            stale = stale_steps(state_recv_ns, command_recv_ns, answered)
            out["stale_command_fraction"] = float(np.mean(stale)) if stale.size else 0.0
    if messages is not None:
        out["messages"] = dict(messages)
    if notes:
        out["timing_notes"] = notes
    return out
