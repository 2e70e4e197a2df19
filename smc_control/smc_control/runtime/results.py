"""What a run's bag says: the loop's signals, the plant's timing and watchdog, and the run's metrics.

Read through :mod:`smc_control.bags` (no rclpy). The controller's ``/controller/state`` records carry, for
every sample it stepped on, the sample's stamp, the experiment time, the measured position, the reference at that
time and the published command, so the metrics are computed on exactly the signals the loop used
(:func:`smc_control.metrics.compute_metrics`). Plant timing comes from the ``/joint_states`` header stamps (the
plant's tick times); the share of plant steps without a fresh command from the last ``/plant/diagnostics``
record.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from smc_control import bags
from smc_msgs_py import topics
from smc_msgs_py.layouts import DIAGNOSTIC_EVENTS

__all__ = ["PlantTiming", "StateSeries", "diagnostics", "plant_timing", "read_state", "summary"]


@dataclass(frozen=True)
class StateSeries:
    """``/controller/state`` as arrays: ``fields[name]`` is (N, size); ``t_recv_ns`` the bag's log times."""

    fields: dict[str, np.ndarray]
    t_recv_ns: np.ndarray

    def __getitem__(self, name: str) -> np.ndarray:
        return self.fields[name]

    def __len__(self) -> int:
        return int(self.t_recv_ns.shape[0])


def _columns(series: bags.FloatArraySeries) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    offset = 0
    for label, size in zip(series.labels, series.sizes, strict=True):
        out[label] = series.data[:, offset : offset + size]
        offset += size
    return out


def read_state(bag: str | Path) -> StateSeries:
    """The controller's records. Fields are those of the first record; gains after a law switch may differ
    (:func:`smc_control.bags.read_records` gives each message by its own fields)."""
    series = bags.read_float_arrays(bag, topics.CONTROLLER_STATE)
    return StateSeries(_columns(series), series.t_recv_ns)


def diagnostics(bag: str | Path, namespace: str = "/") -> dict[str, np.ndarray]:
    """``/plant/diagnostics`` (of the bench in ``namespace``) as columns (N, size) by field name."""
    return _columns(bags.read_float_arrays(bag, topics.in_namespace(topics.PLANT_DIAGNOSTICS, namespace)))


@dataclass(frozen=True)
class PlantTiming:
    """Plant step timing from ``/joint_states`` stamps (s, Hz)."""

    samples: int
    mean_rate_hz: float
    median_period_s: float
    p99_period_s: float
    max_period_s: float
    share_without_fresh_command: float
    watchdog_trips: int
    ticks_missed: int
    """Periods of the plant's clock with no tick in the window (the diagnostics' counter; 0 for bags before it)."""
    ticks_caught_up: int = 0
    """Ticks in the window run a period or more late, as soon as possible after the one before (0 for bags
    before the counter)."""
    foreign_samples: int = 0
    """``/joint_states`` messages naming other joints than the plant's (another publisher): left out."""

    def text(self) -> str:
        return (f"plant: {self.samples} samples, mean rate {self.mean_rate_hz:.1f} Hz, period median "
                f"{self.median_period_s * 1e3:.3f} ms, p99 {self.p99_period_s * 1e3:.3f} ms, max "
                f"{self.max_period_s * 1e3:.3f} ms; steps without a fresh command "
                f"{100.0 * self.share_without_fresh_command:.2f} %; ticks missed {self.ticks_missed}, caught up "
                f"{self.ticks_caught_up}; "
                f"watchdog trips {self.watchdog_trips}"
                + (f"; {self.foreign_samples} foreign /joint_states samples (other joints) left out"
                   if self.foreign_samples else ""))


def plant_timing(bag: str | Path, t_range_s: tuple[float, float] | None = None,
                 origin_ns: int | None = None, namespace: str = "/",
                 joint_names: Sequence[str] | None = None) -> PlantTiming:
    """Timing of the plant; ``t_range_s`` (experiment time, needs ``origin_ns``) restricts the window (the share
    of steps without a fresh command is then the difference of the diagnostics' counters across it)."""
    js = bags.read_joint_states(bag, topics.in_namespace(topics.JOINT_STATES, namespace), names=joint_names)
    stamps = js.t_stamp_ns
    if t_range_s is not None and origin_ns is not None:
        t = (stamps - origin_ns) * 1.0e-9
        stamps = stamps[(t >= t_range_s[0]) & (t <= t_range_s[1])]
    periods = np.diff(stamps) * 1.0e-9
    span = (stamps[-1] - stamps[0]) * 1.0e-9 if stamps.size > 1 else 0.0
    diag = diagnostics(bag, namespace)
    d_stamp = diag["stamp_s"][:, 0]
    inside = np.ones(d_stamp.shape, dtype=bool)
    if t_range_s is not None and origin_ns is not None:
        d_t = d_stamp - origin_ns * 1.0e-9
        inside = (d_t >= t_range_s[0]) & (d_t <= t_range_s[1])
    rows = np.nonzero(inside)[0]
    share = float("nan")
    if rows.size:
        stale, commanded = diag["steps_without_fresh_command"][:, 0], diag["steps_commanded"][:, 0]
        first, last = rows[0], rows[-1]
        if rows.size > 1 and commanded[last] > commanded[first]:
            share = float((stale[last] - stale[first]) / (commanded[last] - commanded[first]))
        elif commanded[last] > 0:
            share = float(stale[last] / commanded[last])
    trips = int(np.sum(diag["event"][rows, 0] == DIAGNOSTIC_EVENTS["watchdog_tripped"]))
    def counted(name: str) -> int:
        """How much a counter of the diagnostics grew over the window (0 for bags without it)."""
        if name not in diag or not rows.size:
            return 0
        counter = diag[name][:, 0]
        return int(counter[rows[-1]] - (counter[rows[0]] if rows.size > 1 else 0))

    return PlantTiming(
        samples=int(stamps.size),
        mean_rate_hz=(stamps.size - 1) / span if span > 0 else float("nan"),
        median_period_s=float(np.median(periods)) if periods.size else float("nan"),
        p99_period_s=float(np.percentile(periods, 99)) if periods.size else float("nan"),
        max_period_s=float(np.max(periods)) if periods.size else float("nan"),
        share_without_fresh_command=share,
        watchdog_trips=trips,
        ticks_missed=counted("ticks_missed"),
        ticks_caught_up=counted("ticks_caught_up"),
        foreign_samples=js.foreign,
    )


def summary(metrics: dict[str, Any]) -> str:
    """The scalar metrics, one per line."""
    lines = []
    for key, value in metrics.items():
        if isinstance(value, (dict, list)):
            continue
        text = f"{value:.6g}" if isinstance(value, float) else str(value)
        lines.append(f"  {key:<28} {text}")
    return "\n".join(lines)
