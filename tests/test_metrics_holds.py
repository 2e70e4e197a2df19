"""Metrics that see chattering and steady deflections, on signals whose answers are known by construction."""

from __future__ import annotations

import math

import numpy as np
import pytest

from smc_control.metrics import HOLD_KEYS, command_chattering, compute_metrics, compute_metrics_batch
from smc_plant_sim.trajectory_base import Segment

DT = 1.0e-3


def _hold_then_step(step: float = 0.4, hold_s: float = 1.0) -> tuple[np.ndarray, np.ndarray, list[Segment]]:
    """A hold at 0 on [0, 1) s, then a step to ``step`` held on [1, 2) s."""
    t = np.arange(0.0, 2.0 * hold_s, DT)
    ref = np.where(t < hold_s, 0.0, step)
    segs = [Segment(0.0, hold_s, "hold", target_rad=0.0),
            Segment(hold_s, 2.0 * hold_s, "step", step_rad=step, target_rad=step)]
    return t, ref, segs


def test_sine_in_the_command_gives_its_amplitude_and_frequency() -> None:
    t = np.arange(0.0, 1.0, DT)
    amplitude, hz = 0.7, 50.0
    u = 0.3 + 0.1 * t + amplitude * np.sin(2.0 * math.pi * hz * t)  # on a slow drift, which is not chattering
    got_amp, got_hz = command_chattering(t, u)
    # whole cycles: the least-squares line takes a slope 6 A / (omega T^2) from the sine, which tilts the
    # residual's extremes by at most 6 A / (omega T) over the window
    assert got_amp == pytest.approx(amplitude, rel=6.0 / (2.0 * math.pi * hz * t.size * DT) + 1e-3)
    assert command_chattering(t, amplitude * np.sin(2.0 * math.pi * hz * t))[0] == pytest.approx(amplitude, rel=0.02)
    assert abs(got_hz - hz) <= 1.0 / (t.size * DT)  # one bin


def test_limit_cycle_at_half_the_sample_rate() -> None:
    """The period-2 cycle of a discrete sliding mode: +-a around the equivalent command, at 1 / (2 dt)."""
    t = np.arange(0.0, 0.5, DT)
    u = 2.0 + 0.725 * (-1.0) ** np.arange(t.size)
    amp, hz = command_chattering(t, u)
    # an even count of alternating samples correlates with t: the least-squares line tilts by 6 a / n over the
    # window, which moves each extreme by at most 3 a / n
    assert amp == pytest.approx(0.725, rel=3.0 / t.size + 1e-9)
    assert hz == pytest.approx(1.0 / (2.0 * DT), abs=1.0 / (t.size * DT))


def test_flat_command_has_no_chattering() -> None:
    t = np.arange(0.0, 0.5, DT)
    amp, hz = command_chattering(t, 1.5 + 0.2 * t)
    assert amp < 1e-9
    assert hz == 0.0


def test_known_offset_in_the_holds_and_the_windows_of_the_command() -> None:
    t, ref, segs = _hold_then_step()
    offset = 3.0e-3
    tau = 0.05
    # first-order response to the step (settles within 5 % after tau ln 20 = 150 ms), then a steady offset
    pos = np.where(t < 1.0, offset, 0.4 * (1.0 - np.exp(-(t - 1.0) / tau)) + offset)
    # the command chatters in the second hold only, and only after its middle (the settled part)
    u = np.where(t >= 1.5, 0.2 * np.sin(2.0 * math.pi * 125.0 * t), 0.0)
    m = compute_metrics(t, ref, pos, u, segs)
    assert m["hold_error_mean_rad"] == pytest.approx(offset, abs=1e-5)  # exp(-10) * 0.4 = 2e-5 left at t = 1.5
    assert m["hold_error_peak_rad"] == pytest.approx(offset, abs=3e-5)
    assert m["command_chattering"] == pytest.approx(0.2, rel=0.01)
    assert abs(m["command_chattering_hz"] - 125.0) <= 2.0  # 0.5 s window: 2 Hz bins
    # the RMS error is the step's transient's, not the offset's: why robustness is judged on the holds too
    assert m["rms_error_rad"] > 10.0 * offset
    # the 10-90 % rise time of a first-order lag is tau ln 9, its 5 % settling time tau ln 20 (plus the offset)
    assert m["rise_time_s"] == pytest.approx(tau * math.log(9.0), abs=2 * DT)
    assert m["time_response_s"] < tau * math.log(20.0) + 2 * DT


def test_the_batch_gives_the_same_hold_metrics() -> None:
    t, ref, segs = _hold_then_step()
    rng = np.random.default_rng(3)
    pos = ref[:, None, None] + 1e-3 * rng.standard_normal((t.size, 1, 4)) + np.array([0.0, 1e-3, 2e-3, -4e-3])
    cmd = rng.standard_normal((t.size, 1, 4))
    batch = compute_metrics_batch(t, ref.reshape(-1, 1), pos, cmd, segs)
    for b, got in enumerate(batch):
        want = compute_metrics(t, ref, pos[..., b], cmd[..., b], segs)
        for key in HOLD_KEYS:
            assert got[key] == want[key], key
    means = [m["hold_error_mean_rad"] for m in batch]
    assert np.argmax(means) == 3  # the largest offset


def test_no_hold_no_hold_metrics() -> None:
    t = np.arange(0.0, 1.0, DT)
    m = compute_metrics(t, np.sin(t), np.sin(t), np.zeros_like(t), [Segment(0.0, 1.0, "smooth")])
    assert all(m[key] is None for key in HOLD_KEYS)
