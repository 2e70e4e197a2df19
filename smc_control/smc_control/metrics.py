"""Tracking and control metrics: one implementation for ``smc sim`` and ``smc analyze``.

Inputs are time-aligned arrays on the plant's sample times: ``t_s`` (N,), and per
controlled joint ``reference`` and ``position`` (N, J); the applied ``command`` (N, M).
The error is e = position - reference (rad). Definitions (documented in docs/metrics.md):

``time_response_s``
    Worst, over the trajectory's large steps (|step| >= ``LARGE_STEP_FRACTION`` of the
    reference's range), of the time from the step until |e| stays within 5 % of the
    step size for the rest of that step's hold. A step that never settles scores the
    hold's whole length.
``rise_time_s``
    Worst, over the large steps, of the time from 10 % to 90 % of the step.
``overshoot_pct``
    Worst, over the large steps, of the largest excursion past the target in the step's
    direction, as a percentage of the step size.
``chattering_rad``
    Worst, over the holds, of the peak-to-peak of e in the settled part of the hold:
    from the settling time (as above; for small steps too) or the middle of the hold,
    whichever is later, to the end of the hold. ``None`` when the trajectory has no hold.
``hold_error_mean_rad``, ``hold_error_peak_rad``
    Steady hold error: worst, over the holds, of mean |e| and of max |e| over the
    settled part of the hold (as for ``chattering_rad``). A deflection that stays
    (an offset under load, a differentiator bias) shows here, where RMS is dominated by
    the steps' transients. ``None`` without a hold.
``command_chattering``, ``command_chattering_hz``
    Command chattering: worst, over the holds' settled parts and the plant's inputs, of
    half the peak-to-peak of u after its least-squares line is removed (the amplitude of
    a sine; plant input unit, V or N m), and the dominant frequency of that same residual
    (largest bin of its Hann-windowed spectrum, DC excluded; resolution 1 / the window's
    length) in the hold and input of that worst amplitude (0 for a command that does not
    chatter). ``None`` without a hold.
``rms_error_rad``
    sqrt(mean(e^2)) over the whole run.
``max_abs_error_rad``
    max |e| over the whole run (step transients included);
    ``max_abs_error_after_1s_rad`` the same from t = 1 s on.
``control_energy``
    Integral of sum_m u_m^2 dt (V^2 s or N^2 m^2 s).
``control_tv_per_s``
    Total variation sum_k sum_m |u_m[k] - u_m[k-1]| divided by the run's duration
    (V/s or N m/s).
Multi-joint plants: every error metric is the worst over joints, and ``joints`` holds
the per-joint values.

:func:`compute_metrics_batch` gives the same metrics for a batch (a trailing batch axis),
without a Python loop over the scenarios. Its sums run along the time axis in another order than
numpy's one-dimensional (pairwise) sum, so a batch metric equals the single run's within
:data:`METRICS_REL_TOL` (relative; the selection metrics, times and maxima, are exact).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from smc_plant_sim.trajectory_base import Segment

__all__ = ["BAND_FRACTION", "HOLD_KEYS", "LARGE_STEP_FRACTION", "METRICS_REL_TOL", "command_chattering",
           "compute_metrics", "compute_metrics_batch", "hold_metrics", "segment_metrics", "settled_start_s"]

METRICS_REL_TOL = 1.0e-9
"""How close a batch's metric is to the same run's :func:`compute_metrics` (rounding of sums of N terms)."""
BAND_FRACTION = 0.05
LARGE_STEP_FRACTION = 0.10
MIN_SPECTRUM_SAMPLES = 8
"""A hold's settled part needs this many samples for its command chattering."""
FLAT_COMMAND = 1.0e-12
"""A residual below this fraction of the command's size is rounding: its frequency is reported as 0."""
HOLD_KEYS = ("hold_error_mean_rad", "hold_error_peak_rad", "command_chattering", "command_chattering_hz")
"""The keys :func:`hold_metrics` adds to the metrics (the steady hold error and the command chattering)."""


def _settle_index(err: np.ndarray, band: float) -> int | None:
    """First index after which |err| stays within band (None: never)."""
    outside = np.nonzero(np.abs(err) > band)[0]
    if outside.size == 0:
        return 0
    last = int(outside[-1]) + 1
    return last if last < err.size else None


def segment_metrics(t_s: np.ndarray, ref: np.ndarray, pos: np.ndarray, seg: Segment,
                    large_step: float) -> dict[str, Any]:
    """Metrics of one segment of one joint (step, hold, ramp or smooth)."""
    mask = (t_s >= seg.t_start_s) & (t_s < seg.t_end_s)
    idx = np.nonzero(mask)[0]
    out: dict[str, Any] = {"kind": seg.kind, "t_start_s": seg.t_start_s, "t_end_s": seg.t_end_s,
                           "step_rad": seg.step_rad, "joint": seg.joint}
    if idx.size < 2:
        return out
    t = t_s[idx]
    e = pos[idx] - ref[idx]
    out["rms_error_rad"] = float(np.sqrt(np.mean(e**2)))
    out["max_abs_error_rad"] = float(np.max(np.abs(e)))
    if seg.kind in ("step", "hold"):
        size = abs(seg.step_rad)
        settle_t: float | None = None
        if size > 0.0:
            k = _settle_index(e, BAND_FRACTION * size)
            settle_t = None if k is None else float(t[k] - seg.t_start_s)
            out["time_response_s"] = settle_t if settle_t is not None else float(seg.t_end_s - seg.t_start_s)
            out["settled"] = settle_t is not None
            direction = np.sign(seg.step_rad)
            start_val = pos[idx[0]]
            progress = (pos[idx] - start_val) * direction / size
            r10 = np.nonzero(progress >= 0.1)[0]
            r90 = np.nonzero(progress >= 0.9)[0]
            if r10.size and r90.size:
                out["rise_time_s"] = float(t[r90[0]] - t[r10[0]])
            out["overshoot_pct"] = float(max(0.0, np.max(e * direction)) / size * 100.0)
            out["large"] = size >= large_step
        settled = e[t >= settled_start_s(seg, settle_t)]
        if settled.size >= 2:
            out["chattering_rad"] = float(np.max(settled) - np.min(settled))
            out["hold_error_mean_rad"] = float(np.mean(np.abs(settled)))
            out["hold_error_peak_rad"] = float(np.max(np.abs(settled)))
    return out


def settled_start_s(seg: Segment, settle_t: float | None) -> float:
    """Start of a hold's settled part: the later of its settling time (``settle_t`` after the step;
    None: never settled or no step) and the middle of the hold."""
    middle = seg.t_start_s + 0.5 * (seg.t_end_s - seg.t_start_s)
    return max(middle, seg.t_start_s + (settle_t or 0.0))


def command_chattering(t_s: np.ndarray, u: np.ndarray) -> tuple[float, float]:
    """(amplitude, dominant frequency in Hz) of the chattering of one command signal ``u`` (N,).

    The amplitude is half the peak-to-peak of u once its least-squares line is removed (a sine of
    amplitude A gives A); the frequency is the largest bin, DC excluded, of the Hann-windowed
    spectrum of that residual, with a resolution of 1 / (N mean(dt)) Hz.
    """
    t = np.asarray(t_s, dtype=float)
    u = np.asarray(u, dtype=float)
    if t.size < MIN_SPECTRUM_SAMPLES or t.size != u.size:
        raise ValueError(f"command chattering needs at least {MIN_SPECTRUM_SAMPLES} samples of t and u alike")
    slope, offset = np.polyfit(t - t[0], u, 1)
    r = u - (offset + slope * (t - t[0]))
    amplitude = 0.5 * float(np.max(r) - np.min(r))
    spectrum = np.abs(np.fft.rfft(r * np.hanning(r.size)))
    dt = float(t[-1] - t[0]) / (t.size - 1)
    if amplitude <= FLAT_COMMAND * (1.0 + float(np.max(np.abs(u)))):
        return amplitude, 0.0  # no chattering: no frequency to speak of
    k = int(np.argmax(spectrum[1:])) + 1
    return amplitude, float(k / (r.size * dt))


def hold_metrics(t_s: np.ndarray, reference: np.ndarray, position: np.ndarray, command: np.ndarray,
                 segments: Sequence[Segment]) -> tuple[list[dict[str, float | None]], dict[str, float | None]]:
    """The steady hold error of each joint and the command chattering of one run.

    Arrays as :func:`compute_metrics` takes them, reshaped: ``reference`` and ``position`` (N, J),
    ``command`` (N, M). Returns (per joint {hold_error_mean_rad, hold_error_peak_rad}, {command_chattering,
    command_chattering_hz}); see the module docstring.
    """
    per_joint: list[dict[str, float | None]] = []
    windows: list[np.ndarray] = []
    for j in range(reference.shape[1]):
        means: list[float | None] = []
        peaks: list[float | None] = []
        for seg in segments:
            if seg.joint != j or seg.kind not in ("step", "hold"):
                continue
            m = segment_metrics(t_s, reference[:, j], position[:, j], seg, math.inf)
            if "hold_error_mean_rad" not in m:
                continue
            means.append(m["hold_error_mean_rad"])
            peaks.append(m["hold_error_peak_rad"])
            start = settled_start_s(seg, m.get("time_response_s") if m.get("settled") else None)
            windows.append((t_s >= start) & (t_s < seg.t_end_s))
        per_joint.append({"hold_error_mean_rad": _worst(means), "hold_error_peak_rad": _worst(peaks)})
    best: tuple[float, float] | None = None
    for window in windows:
        if np.count_nonzero(window) < MIN_SPECTRUM_SAMPLES:
            continue
        for k in range(command.shape[1]):
            amp, hz = command_chattering(t_s[window], command[window, k])
            if best is None or amp > best[0]:
                best = (amp, hz)
    top: dict[str, float | None] = {"command_chattering": None if best is None else best[0],
                                    "command_chattering_hz": None if best is None else best[1]}
    return per_joint, top


def _worst(values: Sequence[float | None]) -> float | None:
    vals = [v for v in values if v is not None and np.isfinite(v)]
    return float(max(vals)) if vals else None


def compute_metrics(t_s: np.ndarray, reference: np.ndarray, position: np.ndarray, command: np.ndarray,
                    segments: Sequence[Segment], joint_names: Sequence[str] | None = None) -> dict[str, Any]:
    """All metrics of one run; see the module docstring for the definitions."""
    t_s = np.asarray(t_s, dtype=float)
    reference = np.asarray(reference, dtype=float).reshape(t_s.size, -1)
    position = np.asarray(position, dtype=float).reshape(t_s.size, -1)
    command = np.asarray(command, dtype=float).reshape(t_s.size, -1)
    n_joints = reference.shape[1]
    names = list(joint_names) if joint_names is not None else [f"joint{j}" for j in range(n_joints)]
    if t_s.size < 2:
        raise ValueError("metrics need at least two samples")
    duration = float(t_s[-1] - t_s[0])
    dt = np.diff(t_s, append=t_s[-1] + (t_s[-1] - t_s[-2]))
    per_joint: dict[str, dict[str, Any]] = {}
    seg_out: list[dict[str, Any]] = []
    for j in range(n_joints):
        e = position[:, j] - reference[:, j]
        span = float(np.ptp(reference[:, j])) or 1.0
        large = LARGE_STEP_FRACTION * span
        segs = [segment_metrics(t_s, reference[:, j], position[:, j], s, large) for s in segments if s.joint == j]
        seg_out.extend(segs)
        steps = [s for s in segs if s.get("large")]
        late = e[t_s >= t_s[0] + 1.0]
        per_joint[names[j]] = {
            "time_response_s": _worst([s.get("time_response_s") for s in steps]),
            "rise_time_s": _worst([s.get("rise_time_s") for s in steps]),
            "overshoot_pct": _worst([s.get("overshoot_pct") for s in steps]),
            "chattering_rad": _worst([s.get("chattering_rad") for s in segs]),
            "rms_error_rad": float(np.sqrt(np.mean(e**2))),
            "max_abs_error_rad": float(np.max(np.abs(e))),
            "max_abs_error_after_1s_rad": float(np.max(np.abs(late))) if late.size else None,
        }
    hold_joints, hold_top = hold_metrics(t_s, reference, position, command, segments)
    for j, hold in enumerate(hold_joints):
        per_joint[names[j]].update(hold)
    keys = list(next(iter(per_joint.values())).keys())
    out: dict[str, Any] = {k: _worst([pj[k] for pj in per_joint.values()]) for k in keys}
    out.update(hold_top)
    out["control_energy"] = float(np.sum(np.sum(command**2, axis=1) * dt))
    out["control_tv_per_s"] = float(np.sum(np.abs(np.diff(command, axis=0))) / duration) if duration > 0 else 0.0
    out["samples"] = int(t_s.size)
    if n_joints > 1:
        out["joints"] = per_joint
    out["segments"] = seg_out
    return out


# --- Batch: the same metrics for B scenarios at once -------------------------------------------------------------

_BATCH_CHUNK = 64  # scenarios processed together: a few (N, 64) float64 buffers stay in the cache
_JOINT_KEYS = ("time_response_s", "rise_time_s", "overshoot_pct", "chattering_rad", "rms_error_rad",
               "max_abs_error_rad", "max_abs_error_after_1s_rad")
_WORST_KEYS = _JOINT_KEYS[:4]


def _worst_update(best: np.ndarray, has: np.ndarray, value: np.ndarray, ok: np.ndarray | bool) -> None:
    """In place, per scenario: best = max(best, value) where ok and value is finite (``_worst``'s rule)."""
    ok = np.logical_and(ok, np.isfinite(value))
    np.copyto(best, value, where=ok & (~has | (value > best)))
    np.logical_or(has, ok, out=has)


def _joint_segments(t_s: np.ndarray, segments: Sequence[Segment], joint: int) -> list[tuple[Segment, int, int]]:
    """The step and hold segments of a joint with at least two samples, with their sample slice [lo, hi)."""
    out: list[tuple[Segment, int, int]] = []
    for seg in segments:
        if seg.joint != joint or seg.kind not in ("step", "hold"):
            continue
        if math.isnan(seg.t_start_s) or math.isnan(seg.t_end_s):
            continue
        lo, hi = (int(i) for i in np.searchsorted(t_s, [seg.t_start_s, seg.t_end_s], side="left"))
        if hi - lo >= 2:
            out.append((seg, lo, hi))
    return out


def compute_metrics_batch(t_s: np.ndarray, reference: np.ndarray, position: np.ndarray, command: np.ndarray,
                          segments: Sequence[Segment], joint_names: Sequence[str] | None = None,
                          ) -> list[dict[str, Any]]:
    """The metrics of every scenario of a batch, without a Python loop over the scenarios.

    ``t_s`` (N,) sorted, shared by all scenarios; ``reference`` (N, J) shared or (N, J, B);
    ``position`` (N, J, B); ``command`` (N, M, B). Returns B dicts: dict b equals
    ``compute_metrics(t_s, reference[..., b], position[..., b], command[..., b], segments, joint_names)``
    (values bit-identical, Python floats, ``None`` where it gives ``None``) without the per-segment
    ``"segments"`` list. The batch is processed ``_BATCH_CHUNK`` scenarios at a time, so the working memory is
    a few (N, chunk) buffers whatever B is. Raises ValueError on shapes that do not fit or an unsorted ``t_s``.
    """
    t_s = np.asarray(t_s, dtype=float)
    if t_s.ndim != 1:
        raise ValueError(f"t_s must be 1-D, got shape {t_s.shape}")
    n = t_s.size
    if n < 2:
        raise ValueError("metrics need at least two samples")
    if not np.all(t_s[1:] >= t_s[:-1]):
        raise ValueError("t_s must be sorted (segments are cut as slices of it)")
    position = np.asarray(position, dtype=float)
    if position.ndim != 3 or position.shape[0] != n:
        raise ValueError(f"position must be (N, J, B) with N = {n}, got shape {position.shape}")
    n_joints, n_batch = position.shape[1], position.shape[2]
    reference = np.asarray(reference, dtype=float)
    if reference.ndim == 1:
        reference = reference.reshape(n, 1)
    shared_ref = reference.ndim == 2
    if reference.shape != ((n, n_joints) if shared_ref else (n, n_joints, n_batch)):
        raise ValueError(f"reference must be (N, J) or (N, J, B) = {(n, n_joints, n_batch)}, "
                         f"got shape {reference.shape}")
    command = np.asarray(command, dtype=float)
    if command.ndim != 3 or command.shape[0] != n or command.shape[2] != n_batch or command.shape[1] == 0:
        raise ValueError(f"command must be (N, M, B) with N = {n}, B = {n_batch}, got shape {command.shape}")
    if n_joints == 0:
        raise ValueError("metrics need at least one joint")
    n_inputs = command.shape[1]
    names = list(joint_names) if joint_names is not None else [f"joint{j}" for j in range(n_joints)]
    # As compute_metrics's per-joint dict: a repeated name keeps its first place and its last joint.
    joint_of: dict[str, int] = {}
    for j in range(n_joints):
        joint_of[names[j]] = j
    if n_batch == 0:
        return []

    duration = float(t_s[-1] - t_s[0])
    dt = np.diff(t_s, append=t_s[-1] + (t_s[-1] - t_s[-2]))[:, None]
    k_late = int(np.searchsorted(t_s, t_s[0] + 1.0, side="left"))
    plans = [_joint_segments(t_s, segments, j) for j in range(n_joints)]
    large_shared = [LARGE_STEP_FRACTION * (float(np.ptp(reference[:, j])) or 1.0) for j in range(n_joints)]

    best = {k: np.full((n_joints, n_batch), np.nan) for k in _JOINT_KEYS}
    has = {k: np.zeros((n_joints, n_batch), dtype=bool) for k in _WORST_KEYS}
    energy = np.empty(n_batch)
    tv = np.zeros(n_batch)

    width = min(_BATCH_CHUNK, n_batch)
    seg_len = max((hi - lo for plan in plans for _, lo, hi in plan), default=0)
    p_buf = np.empty(n * width)
    e_buf = np.empty(n * width)
    a_buf = np.empty(n * width)
    x_buf = np.empty(seg_len * width)
    m_buf = np.empty(2 * seg_len * width, dtype=bool)
    c_buf = np.empty(n * n_inputs * width)
    q_buf = np.empty(n * n_inputs * width)
    d_buf = np.empty((n - 1) * n_inputs * width)

    for c0 in range(0, n_batch, width):
        c1 = min(c0 + width, n_batch)
        bc = c1 - c0
        cols = np.arange(bc)
        for j in range(n_joints):
            pos = p_buf[: n * bc].reshape(n, bc)
            np.copyto(pos, position[:, j, c0:c1])  # one read of the big array; the rest works in the cache
            if shared_ref:
                ref = reference[:, j, None]
                large: float | np.ndarray = large_shared[j]
            else:
                ref = reference[:, j, c0:c1]
                span = ref.max(axis=0) - ref.min(axis=0)
                large = LARGE_STEP_FRACTION * np.where(span == 0.0, 1.0, span)
            e = np.subtract(pos, ref, out=e_buf[: n * bc].reshape(n, bc))
            a = np.abs(e, out=a_buf[: n * bc].reshape(n, bc))
            if k_late < n:
                late = a[k_late:].max(axis=0)
                best["max_abs_error_after_1s_rad"][j, c0:c1] = late
                best["max_abs_error_rad"][j, c0:c1] = np.maximum(a[:k_late].max(axis=0), late) if k_late else late
            else:
                best["max_abs_error_rad"][j, c0:c1] = a.max(axis=0)
            worst = {k: (best[k][j, c0:c1], has[k][j, c0:c1]) for k in _WORST_KEYS}

            for seg, lo, hi in plans[j]:
                m = hi - lo
                t = t_s[lo:hi]
                es = e[lo:hi]
                size = abs(seg.step_rad)
                middle = seg.t_start_s + 0.5 * (seg.t_end_s - seg.t_start_s)
                if size > 0.0:
                    mask_a = m_buf[: m * bc].reshape(m, bc)
                    mask_b = m_buf[m * bc: 2 * m * bc].reshape(m, bc)
                    # Settling index: last sample outside the band, plus one (0 if none, "never" if it is m).
                    rev = np.greater(a[lo:hi], BAND_FRACTION * size, out=mask_a)[::-1]
                    last = rev.argmax(axis=0)
                    k = np.where(rev[last, cols], m - last, 0)
                    settled = k < m
                    settle_t = t[np.minimum(k, m - 1)] - seg.t_start_s
                    is_large = size >= large
                    if np.any(is_large):
                        _worst_update(*worst["time_response_s"],
                                      np.where(settled, settle_t, float(seg.t_end_s - seg.t_start_s)), is_large)
                        # progress = (pos - pos[lo]) * sign / size. Negation is exact, so a down-step compares
                        # (pos - pos[lo]) / size with -0.1 and -0.9 instead (same booleans, one pass fewer).
                        x = np.subtract(pos[lo:hi], pos[lo], out=x_buf[: m * bc].reshape(m, bc))
                        np.divide(x, size, out=x)
                        if seg.step_rad > 0:
                            r10, r90 = np.greater_equal(x, 0.1, out=mask_a), np.greater_equal(x, 0.9, out=mask_b)
                            peak = es.max(axis=0)
                        else:
                            r10, r90 = np.less_equal(x, -0.1, out=mask_a), np.less_equal(x, -0.9, out=mask_b)
                            peak = -es.min(axis=0)
                        i10, i90 = r10.argmax(axis=0), r90.argmax(axis=0)
                        crossed = r10[i10, cols] & r90[i90, cols]
                        _worst_update(*worst["rise_time_s"], t[i90] - t[i10], is_large & crossed)
                        _worst_update(*worst["overshoot_pct"], np.where(peak > 0.0, peak, 0.0) / size * 100.0, is_large)
                    start = np.maximum(middle, seg.t_start_s + np.where(settled, settle_t, 0.0))
                    first = np.searchsorted(t, start, side="left")
                else:
                    first = np.full(bc, np.searchsorted(t, max(middle, seg.t_start_s + 0.0), side="left"))
                # Chattering: peak-to-peak of e over t >= start, i.e. rows first.. of the segment.
                enough = m - first >= 2
                if not enough.any():
                    continue
                f0 = int(first[enough].min())
                tail = es[f0:]
                if np.all(first[enough] == f0):
                    p2p = tail.max(axis=0) - tail.min(axis=0)
                else:
                    keep = np.greater_equal.outer(np.arange(f0, m), first)
                    p2p = (np.maximum.reduce(tail, axis=0, where=keep, initial=-np.inf)
                           - np.minimum.reduce(tail, axis=0, where=keep, initial=np.inf))
                _worst_update(*worst["chattering_rad"], p2p, enough)

            np.multiply(a, a, out=a)  # e**2 (|e|*|e| rounds as e*e)
            best["rms_error_rad"][j, c0:c1] = np.sqrt(a.sum(axis=0) / n)

        cmd = c_buf[: n * n_inputs * bc].reshape(n, n_inputs, bc)
        np.copyto(cmd, command[:, :, c0:c1])
        q = np.multiply(cmd, cmd, out=q_buf[: n * n_inputs * bc].reshape(n, n_inputs, bc))
        if n_inputs == 1:
            power = q[:, 0]
        elif n_inputs < 8:  # numpy adds fewer than 8 items one after the other
            power = np.add(q[:, 0], q[:, 1], out=e_buf[: n * bc].reshape(n, bc))
            for i in range(2, n_inputs):
                power += q[:, i]
        else:
            power = q.transpose(1, 0, 2).sum(axis=0)
        energy[c0:c1] = np.multiply(power, dt, out=a_buf[: n * bc].reshape(n, bc)).sum(axis=0)
        if duration > 0:
            d = np.subtract(cmd[1:], cmd[:-1], out=d_buf[: (n - 1) * n_inputs * bc].reshape(n - 1, n_inputs, bc))
            np.abs(d, out=d)
            tv[c0:c1] = d.reshape((n - 1) * n_inputs, bc).sum(axis=0) / duration

    out = _pack_batch(best, has, energy, tv, joint_of, n, late_defined=k_late < n, multi=n_joints > 1)
    _add_hold_metrics(out, t_s, reference, position, command, segments, names)
    return out


def _add_hold_metrics(out: list[dict[str, Any]], t_s: np.ndarray, reference: np.ndarray, position: np.ndarray,
                      command: np.ndarray, segments: Sequence[Segment], names: Sequence[str]) -> None:
    """:func:`hold_metrics` into each scenario's dict, as :func:`compute_metrics` puts them.

    One scenario at a time (a Python loop over the batch, unlike the rest): each hold's settled part
    starts at that scenario's own settling time, and the spectrum is taken over that window.
    """
    for b, m in enumerate(out):
        ref = reference if reference.ndim == 2 else reference[..., b]
        per_joint, top = hold_metrics(t_s, ref, position[..., b], command[..., b], segments)
        by_name = {names[j]: hold for j, hold in enumerate(per_joint)}  # a repeated name: its last joint
        if "joints" in m:
            for name, hold in by_name.items():
                m["joints"][name].update(hold)
        for key in ("hold_error_mean_rad", "hold_error_peak_rad"):
            m[key] = _worst([pj[key] for pj in by_name.values()])
        m.update(top)


def _pack_batch(best: dict[str, np.ndarray], has: dict[str, np.ndarray], energy: np.ndarray, tv: np.ndarray,
                joint_of: dict[str, int], samples: int, *, late_defined: bool, multi: bool) -> list[dict[str, Any]]:
    """The B result dicts of :func:`compute_metrics_batch` (Python floats, None where compute_metrics has None)."""
    n_batch = energy.size
    per_joint: dict[str, dict[str, list[float | None]]] = {}
    top: dict[str, list[float | None]] = {}
    for key in _JOINT_KEYS:
        if key in has:
            present = has[key]
        elif key == "max_abs_error_after_1s_rad" and not late_defined:
            present = np.zeros_like(best[key], dtype=bool)
        else:
            present = np.ones_like(best[key], dtype=bool)
        joints = list(joint_of.values())
        for name, j in joint_of.items():
            vals = best[key][j].tolist()
            per_joint.setdefault(name, {})[key] = [v if p else None for v, p in zip(vals, present[j].tolist(),
                                                                                      strict=True)]
        # _worst over the joints: finite values only.
        acc = np.full(n_batch, np.nan)
        found = np.zeros(n_batch, dtype=bool)
        for j in joints:
            _worst_update(acc, found, best[key][j], present[j])
        top[key] = [v if f else None for v, f in zip(acc.tolist(), found.tolist(), strict=True)]
    energy_l, tv_l = energy.tolist(), tv.tolist()
    out: list[dict[str, Any]] = []
    for b in range(n_batch):
        m: dict[str, Any] = {key: top[key][b] for key in _JOINT_KEYS}
        m["control_energy"] = energy_l[b]
        m["control_tv_per_s"] = tv_l[b]
        m["samples"] = samples
        if multi:
            m["joints"] = {name: {key: vals[b] for key, vals in pj.items()} for name, pj in per_joint.items()}
        out.append(m)
    return out
