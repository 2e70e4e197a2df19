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
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from smc_plant_sim.trajectory_base import Segment

__all__ = ["BAND_FRACTION", "LARGE_STEP_FRACTION", "compute_metrics", "segment_metrics"]

BAND_FRACTION = 0.05
LARGE_STEP_FRACTION = 0.10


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
        middle = seg.t_start_s + 0.5 * (seg.t_end_s - seg.t_start_s)
        start = max(middle, seg.t_start_s + (settle_t or 0.0))
        settled = e[t >= start]
        if settled.size >= 2:
            out["chattering_rad"] = float(np.max(settled) - np.min(settled))
    return out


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
    keys = list(next(iter(per_joint.values())).keys())
    out: dict[str, Any] = {k: _worst([pj[k] for pj in per_joint.values()]) for k in keys}
    out["control_energy"] = float(np.sum(np.sum(command**2, axis=1) * dt))
    out["control_tv_per_s"] = float(np.sum(np.abs(np.diff(command, axis=0))) / duration) if duration > 0 else 0.0
    out["samples"] = int(t_s.size)
    if n_joints > 1:
        out["joints"] = per_joint
    out["segments"] = seg_out
    return out
