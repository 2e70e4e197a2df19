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

:func:`compute_metrics` and :func:`compute_metrics_batch` (a trailing batch axis) run the same
compiled kernel (:func:`_run_kernel`: numba, ``cache=True``; plain Python under ``NUMBA_DISABLE_JIT=1``), the
batch as a ``prange`` loop over its scenarios on numba's threads. Only the dominant frequency of the
command chattering is computed outside it (numpy's FFT, on the one window and input of the worst
amplitude). The kernel's sums run one after the other where numpy sums pairwise: a metric equals the
numpy definition within :data:`METRICS_REL_TOL` (relative; the selection metrics, times and maxima, are exact).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numba import njit, prange

from smc_plant_sim.kernels.common import JIT
from smc_plant_sim.trajectory_base import Segment

__all__ = ["BAND_FRACTION", "HOLD_KEYS", "LARGE_STEP_FRACTION", "METRICS_REL_TOL", "METRIC_KEYS", "command_chattering",
           "compute_metrics", "compute_metrics_batch", "settled_start_s"]

METRICS_REL_TOL = 1.0e-9
"""How close a metric is to its numpy definition (rounding of sums of N terms in another order)."""
BAND_FRACTION = 0.05
LARGE_STEP_FRACTION = 0.10
MIN_SPECTRUM_SAMPLES = 8
"""A hold's settled part needs this many samples for its command chattering."""
FLAT_COMMAND = 1.0e-12
"""A residual below this fraction of the command's size is rounding: its frequency is reported as 0."""
HOLD_KEYS = ("hold_error_mean_rad", "hold_error_peak_rad", "command_chattering", "command_chattering_hz")
"""The keys the hold metrics add (the steady hold error and the command chattering)."""
METRIC_KEYS = ("time_response_s", "rise_time_s", "overshoot_pct", "chattering_rad", "hold_error_mean_rad",
               "hold_error_peak_rad", "command_chattering", "command_chattering_hz", "rms_error_rad",
               "max_abs_error_rad", "max_abs_error_after_1s_rad", "control_energy", "control_tv_per_s")
"""The scalar metrics of a run (each a number, or None where undefined), in the order tables show them."""

_KINDS = {"step": 0, "hold": 1, "ramp": 2, "smooth": 3}
# the kernel's outputs: per segment (G_*), per joint (J_*, NaN where compute_metrics has None), per run (R_*)
(G_OK, G_RMS, G_MAX, G_SIZED, G_RESPONSE, G_SETTLED, G_HAS_RISE, G_RISE, G_OVERSHOOT, G_LARGE, G_HELD, G_CHATTER,
 G_HOLD_MEAN, G_HOLD_PEAK, G_START) = range(15)
NG = 15
_JOINT_KEYS = ("time_response_s", "rise_time_s", "overshoot_pct", "chattering_rad", "rms_error_rad",
               "max_abs_error_rad", "max_abs_error_after_1s_rad", "hold_error_mean_rad", "hold_error_peak_rad")
NJ = len(_JOINT_KEYS)
(R_ENERGY, R_TV, R_AMP, R_SEG, R_INPUT, R_SLOPE, R_OFFSET) = range(7)
NR = 7


def settled_start_s(seg: Segment, settle_t: float | None) -> float:
    """Start of a hold's settled part: the later of its settling time (``settle_t`` after the step;
    None: never settled or no step) and the middle of the hold."""
    middle = seg.t_start_s + 0.5 * (seg.t_end_s - seg.t_start_s)
    return max(middle, seg.t_start_s + (settle_t or 0.0))


@njit(**JIT)
def _up(acc: float, v: float) -> float:
    """max(acc, v) as numpy's max: a NaN stays."""
    return v if (v > acc or math.isnan(v)) else acc


@njit(**JIT)
def _down(acc: float, v: float) -> float:
    """min(acc, v) as numpy's min: a NaN stays."""
    return v if (v < acc or math.isnan(v)) else acc


@njit(**JIT)
def _line(t_s: np.ndarray, u_s: np.ndarray, window: np.ndarray) -> tuple[float, float, float]:
    """(slope, offset, half peak-to-peak of the residual) of the least-squares line of u over the samples
    ``window``, in x = t - t[first]."""
    n = window.size
    t0 = t_s[window[0]]
    xm = 0.0
    um = 0.0
    for i in window:
        xm += t_s[i] - t0
        um += u_s[i]
    xm /= n
    um /= n
    sxx = 0.0
    sxu = 0.0
    for i in window:
        dx = (t_s[i] - t0) - xm
        sxx += dx * dx
        sxu += dx * (u_s[i] - um)
    slope = sxu / sxx if sxx > 0.0 else 0.0
    offset = um - slope * xm
    lo = math.inf
    hi = -math.inf
    for i in window:
        r = u_s[i] - (offset + slope * (t_s[i] - t0))
        lo = _down(lo, r)
        hi = _up(hi, r)
    return slope, offset, 0.5 * (hi - lo)


@njit(**JIT)
def _segment(t_s: np.ndarray, ref: np.ndarray, pos: np.ndarray, cmd: np.ndarray, idx: np.ndarray, kind: int,
             t0: float, t1: float, step: float, large: float, g: np.ndarray, best: np.ndarray, seg_index: int) -> None:
    """One segment of one joint (its samples ``idx``: t_start <= t < t_end) into ``g`` (G_* layout, NaN where a key
    is absent); the command chattering of its settled part into ``best`` (R_AMP.. of the worst so far)."""
    g[:] = np.nan
    g[G_OK] = 0.0
    m = idx.size
    if m < 2:
        return
    g[G_OK] = 1.0
    sq = 0.0
    top = -math.inf
    for i in idx:
        e = pos[i] - ref[i]
        sq += e * e
        top = _up(top, abs(e))
    g[G_RMS] = math.sqrt(sq / m)
    g[G_MAX] = top
    if kind > 1:  # ramp, smooth: only the error's size
        return
    size = abs(step)
    settle_t = math.nan
    if size > 0.0:
        band = BAND_FRACTION * size
        direction = 1.0 if step > 0.0 else -1.0
        start_val = pos[idx[0]]
        k = 0
        i10 = -1
        i90 = -1
        peak = -math.inf
        for n in range(m):
            i = idx[n]
            e = pos[i] - ref[i]
            if abs(e) > band:
                k = n + 1
            progress = (pos[i] - start_val) * direction / size
            if i10 < 0 and progress >= 0.1:
                i10 = n
            if i90 < 0 and progress >= 0.9:
                i90 = n
            peak = _up(peak, e * direction)
        settled = k < m
        if settled:
            settle_t = t_s[idx[k]] - t0
        g[G_SIZED] = 1.0
        g[G_RESPONSE] = settle_t if settled else t1 - t0
        g[G_SETTLED] = 1.0 if settled else 0.0
        g[G_HAS_RISE] = 1.0 if (i10 >= 0 and i90 >= 0) else 0.0
        if i10 >= 0 and i90 >= 0:
            g[G_RISE] = t_s[idx[i90]] - t_s[idx[i10]]
        g[G_OVERSHOOT] = (peak if peak > 0.0 else 0.0) / size * 100.0
        g[G_LARGE] = 1.0 if size >= large else 0.0
    start = max(t0 + 0.5 * (t1 - t0), t0 + (0.0 if math.isnan(settle_t) else settle_t))
    g[G_START] = start
    count = 0
    hi = -math.inf
    lo = math.inf
    total = 0.0
    peak_abs = -math.inf
    for i in idx:
        if t_s[i] >= start:
            e = pos[i] - ref[i]
            count += 1
            hi = _up(hi, e)
            lo = _down(lo, e)
            total += abs(e)
            peak_abs = _up(peak_abs, abs(e))
    if count < 2:
        return
    g[G_HELD] = 1.0
    g[G_CHATTER] = hi - lo
    g[G_HOLD_MEAN] = total / count
    g[G_HOLD_PEAK] = peak_abs
    if count < MIN_SPECTRUM_SAMPLES:
        return
    window = np.empty(count, dtype=np.intp)
    n = 0
    for i in idx:
        if t_s[i] >= start:
            window[n] = i
            n += 1
    for k in range(cmd.shape[1]):
        slope, offset, amp = _line(t_s, cmd[:, k], window)
        if math.isnan(best[R_AMP]) or amp > best[R_AMP]:
            best[R_AMP], best[R_SEG], best[R_INPUT] = amp, seg_index, k
            best[R_SLOPE], best[R_OFFSET] = slope, offset


@njit(**JIT)
def _worst(acc: float, value: float) -> float:
    """max over the finite values seen (NaN: none yet)."""
    if not math.isfinite(value):
        return acc
    return value if math.isnan(acc) or value > acc else acc


@njit(**JIT)
def _run_kernel(t_s: np.ndarray, ref: np.ndarray, pos: np.ndarray, cmd: np.ndarray, segs: np.ndarray,
                sidx: np.ndarray, late: np.ndarray, gout: np.ndarray, jout: np.ndarray, rout: np.ndarray) -> None:
    """Every metric of one run: ``ref``, ``pos`` (N, J), ``cmd`` (N, M), ``segs`` (S, 7) rows of (joint, kind, t_start,
    t_end, step, first, end) where ``sidx[first:end]`` are the segment's samples, ``late`` the samples from t0 + 1 s;
    outputs ``gout`` (S, NG) per segment, ``jout`` (J, NJ) per joint, ``rout`` (NR,)."""
    n = t_s.size
    rout[:] = np.nan
    jout[:] = np.nan
    for j in range(ref.shape[1]):
        rj = ref[:, j]
        pj = pos[:, j]
        hi, lo = -math.inf, math.inf
        sq = 0.0
        top = -math.inf
        for k in range(n):  # the reference's span and the error's size, in one pass
            hi, lo = _up(hi, rj[k]), _down(lo, rj[k])
            e = pj[k] - rj[k]
            sq += e * e
            top = _up(top, abs(e))
        span = hi - lo
        large = LARGE_STEP_FRACTION * (span if span != 0.0 else 1.0)
        jo = jout[j]
        jo[4] = math.sqrt(sq / n)
        jo[5] = top
        if late.size:
            top = -math.inf
            for k in late:
                top = _up(top, abs(pj[k] - rj[k]))
            jo[6] = top
        for s in range(segs.shape[0]):
            if int(segs[s, 0]) != j:
                continue
            g = gout[s]
            kind = int(segs[s, 1])
            idx = sidx[int(segs[s, 5]):int(segs[s, 6])]
            _segment(t_s, rj, pj, cmd, idx, kind, segs[s, 2], segs[s, 3], segs[s, 4], large, g, rout, s)
            if g[G_OK] == 0.0:
                continue
            if g[G_LARGE] == 1.0:
                jo[0] = _worst(jo[0], g[G_RESPONSE])
                jo[2] = _worst(jo[2], g[G_OVERSHOOT])
                if g[G_HAS_RISE] == 1.0:
                    jo[1] = _worst(jo[1], g[G_RISE])
            if g[G_HELD] == 1.0:
                jo[3] = _worst(jo[3], g[G_CHATTER])
                jo[7] = _worst(jo[7], g[G_HOLD_MEAN])
                jo[8] = _worst(jo[8], g[G_HOLD_PEAK])
    energy = 0.0
    tv = 0.0
    for k in range(n):
        dt = t_s[k + 1] - t_s[k] if k + 1 < n else t_s[n - 1] - t_s[n - 2]
        p = 0.0
        for i in range(cmd.shape[1]):
            p += cmd[k, i] * cmd[k, i]
            if k:
                tv += abs(cmd[k, i] - cmd[k - 1, i])
        energy += p * dt
    duration = t_s[n - 1] - t_s[0]
    rout[R_ENERGY] = energy
    rout[R_TV] = tv / duration if duration > 0.0 else 0.0


@njit(parallel=True, **JIT)
def _batch_kernel(t_s: np.ndarray, ref: np.ndarray, pos: np.ndarray, cmd: np.ndarray, segs: np.ndarray,
                  sidx: np.ndarray, late: np.ndarray, gout: np.ndarray, jout: np.ndarray, rout: np.ndarray) -> None:
    """:func:`_run_kernel` for every scenario (leading axis of ``pos``, ``cmd``, ``ref`` (B, N, J) and the outputs),
    in parallel over numba's threads."""
    for b in prange(pos.shape[0]):
        _run_kernel(t_s, ref[b], pos[b], cmd[b], segs, sidx, late, gout[b], jout[b], rout[b])


def _segment_table(t_s: np.ndarray, segments: Sequence[Segment]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The kernel's view of the segments: (table (S, 7), the segments' sample indices, the samples from t0 + 1 s)."""
    rows, parts, first = [], [], 0
    for s in segments:
        idx = np.nonzero((t_s >= s.t_start_s) & (t_s < s.t_end_s))[0]
        rows.append([s.joint, _KINDS[s.kind], s.t_start_s, s.t_end_s, s.step_rad, first, first + idx.size])
        parts.append(idx)
        first += idx.size
    sidx = np.concatenate(parts) if parts else np.zeros(0, dtype=np.intp)
    late = np.nonzero(t_s >= t_s[0] + 1.0)[0]
    return np.array(rows, dtype=float).reshape(len(rows), 7), sidx.astype(np.intp), late


@functools.lru_cache(maxsize=8)
def _hann(size: int) -> np.ndarray:
    """The Hann window of ``size`` samples (kept: a batch's scenarios share their windows' lengths)."""
    w = np.hanning(size)
    w.flags.writeable = False
    return w


def _residual_hz(t: np.ndarray, u: np.ndarray, slope: float, offset: float, amplitude: float) -> float:
    """The dominant frequency of u's residual about its line (largest bin of its Hann-windowed spectrum, DC
    excluded); 0 for a residual at rounding level."""
    if amplitude <= FLAT_COMMAND * (1.0 + float(np.max(np.abs(u)))):
        return 0.0
    r = u - (offset + slope * (t - t[0]))
    spectrum = np.abs(np.fft.rfft(r * _hann(r.size)))
    dt = float(t[-1] - t[0]) / (t.size - 1)
    return float((int(np.argmax(spectrum[1:])) + 1) / (r.size * dt))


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
    slope, offset, amplitude = _line(t, u, np.arange(t.size))
    return amplitude, _residual_hz(t, u, slope, offset, amplitude)


def _none(v: float) -> float | None:
    return None if math.isnan(v) else float(v)


def _assemble(t_s: np.ndarray, cmd: np.ndarray, segments: Sequence[Segment], names: Sequence[str],
              late_defined: bool, g: np.ndarray, jo: np.ndarray, r: np.ndarray,
              with_segments: bool, windows: dict[tuple[float, float], np.ndarray]) -> dict[str, Any]:
    """One run's metrics dict from the kernel's outputs (``windows``: the samples of a chattering window by its
    start and end, kept across a batch's scenarios)."""
    per_joint: dict[str, dict[str, Any]] = {}
    for name, row in zip(names, jo.tolist(), strict=True):
        pj = {key: None if math.isnan(v) else v for key, v in zip(_JOINT_KEYS, row, strict=True)}
        pj["rms_error_rad"], pj["max_abs_error_rad"] = row[4], row[5]
        if late_defined:
            pj["max_abs_error_after_1s_rad"] = row[6]
        per_joint[name] = pj  # a repeated name keeps its first place and its last joint
    out: dict[str, Any] = {}
    for key in _JOINT_KEYS:
        vals = [v for v in (pj[key] for pj in per_joint.values()) if v is not None and math.isfinite(v)]
        out[key] = max(vals) if vals else None
    amp, hz = _none(r[R_AMP]), None
    if amp is not None:
        bounds = (float(g[int(r[R_SEG]), G_START]), segments[int(r[R_SEG])].t_end_s)
        window = windows.get(bounds)
        if window is None:
            window = windows[bounds] = np.nonzero((t_s >= bounds[0]) & (t_s < bounds[1]))[0]
        hz = _residual_hz(t_s[window], cmd[window, int(r[R_INPUT])], float(r[R_SLOPE]), float(r[R_OFFSET]), amp)
    out["command_chattering"], out["command_chattering_hz"] = amp, hz
    out["control_energy"] = float(r[R_ENERGY])
    out["control_tv_per_s"] = float(r[R_TV])
    out["samples"] = int(t_s.size)
    if len(names) > 1:
        out["joints"] = per_joint
    if with_segments:
        out["segments"] = [_segment_dict(seg, g[s]) for s, seg in enumerate(segments)]
    return out


def _segment_dict(seg: Segment, g: np.ndarray) -> dict[str, Any]:
    out: dict[str, Any] = {"kind": seg.kind, "t_start_s": seg.t_start_s, "t_end_s": seg.t_end_s,
                           "step_rad": seg.step_rad, "joint": seg.joint}
    if g[G_OK] != 1.0:
        return out
    out["rms_error_rad"], out["max_abs_error_rad"] = float(g[G_RMS]), float(g[G_MAX])
    if g[G_SIZED] == 1.0:
        out["time_response_s"] = float(g[G_RESPONSE])
        out["settled"] = bool(g[G_SETTLED] == 1.0)
        if g[G_HAS_RISE] == 1.0:
            out["rise_time_s"] = float(g[G_RISE])
        out["overshoot_pct"] = float(g[G_OVERSHOOT])
        out["large"] = bool(g[G_LARGE] == 1.0)
    if g[G_HELD] == 1.0:
        out["chattering_rad"] = float(g[G_CHATTER])
        out["hold_error_mean_rad"] = float(g[G_HOLD_MEAN])
        out["hold_error_peak_rad"] = float(g[G_HOLD_PEAK])
    return out


def _by_joint(segments: Sequence[Segment], n_joints: int) -> list[Segment]:
    """The segments of the run's joints, joint by joint (the order of the ``"segments"`` list)."""
    return [s for j in range(n_joints) for s in segments if s.joint == j]


def compute_metrics(t_s: np.ndarray, reference: np.ndarray, position: np.ndarray, command: np.ndarray,
                    segments: Sequence[Segment], joint_names: Sequence[str] | None = None) -> dict[str, Any]:
    """All metrics of one run; see the module docstring for the definitions."""
    t_s = np.ascontiguousarray(t_s, dtype=float)
    reference = np.ascontiguousarray(np.asarray(reference, dtype=float).reshape(t_s.size, -1))
    position = np.ascontiguousarray(np.asarray(position, dtype=float).reshape(t_s.size, -1))
    command = np.ascontiguousarray(np.asarray(command, dtype=float).reshape(t_s.size, -1))
    n_joints = reference.shape[1]
    names = list(joint_names) if joint_names is not None else [f"joint{j}" for j in range(n_joints)]
    if t_s.size < 2:
        raise ValueError("metrics need at least two samples")
    segs = _by_joint(segments, n_joints)
    table, sidx, late = _segment_table(t_s, segs)
    g = np.empty((len(segs), NG))
    jo = np.empty((n_joints, NJ))
    r = np.empty(NR)
    _run_kernel(t_s, reference, position, command, table, sidx, late, g, jo, r)
    return _assemble(t_s, command, segs, names, late.size > 0, g, jo, r, True, {})


def compute_metrics_batch(t_s: np.ndarray, reference: np.ndarray, position: np.ndarray, command: np.ndarray,
                          segments: Sequence[Segment], joint_names: Sequence[str] | None = None,
                          ) -> list[dict[str, Any]]:
    """The metrics of every scenario of a batch: the kernel of :func:`compute_metrics`, the scenarios in parallel.

    ``t_s`` (N,), shared by all scenarios; ``reference`` (N, J) shared or (N, J, B); ``position`` (N, J, B);
    ``command`` (N, M, B). Returns B dicts: dict b equals ``compute_metrics(t_s, reference[..., b],
    position[..., b], command[..., b], segments, joint_names)`` without the per-segment ``"segments"`` list.
    Raises ValueError on shapes that do not fit.
    """
    t_s = np.ascontiguousarray(t_s, dtype=float)
    if t_s.ndim != 1:
        raise ValueError(f"t_s must be 1-D, got shape {t_s.shape}")
    n = t_s.size
    if n < 2:
        raise ValueError("metrics need at least two samples")
    if not np.all(t_s[1:] >= t_s[:-1]):
        raise ValueError("t_s must be sorted")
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
    names = list(joint_names) if joint_names is not None else [f"joint{j}" for j in range(n_joints)]
    if n_batch == 0:
        return []
    segs = _by_joint(segments, n_joints)
    table, sidx, late = _segment_table(t_s, segs)
    # (B, N, K) views: a batch from the compiled closed loop is stored that way already (no copy)
    pos_b, cmd_b = position.transpose(2, 0, 1), command.transpose(2, 0, 1)
    ref_b = np.broadcast_to(reference, (n_batch, n, n_joints)) if shared_ref else reference.transpose(2, 0, 1)
    g = np.empty((n_batch, len(segs), NG))
    jo = np.empty((n_batch, n_joints, NJ))
    r = np.empty((n_batch, NR))
    _batch_kernel(t_s, ref_b, pos_b, cmd_b, table, sidx, late, g, jo, r)
    windows: dict[tuple[float, float], np.ndarray] = {}
    return [_assemble(t_s, cmd_b[b], segs, names, late.size > 0, g[b], jo[b], r[b], False, windows)
            for b in range(n_batch)]
