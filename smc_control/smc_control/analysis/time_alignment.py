"""Time alignment of a recorded run, as pure functions on arrays (no bag access).

The choices (also in ``docs/analysis.md``): a ``/controller/state`` record belongs to the sample whose stamp is
nearest its float ``stamp_s`` within :data:`STAMP_MATCH_NS` (:func:`match_stamps`); a command pairs with the
controller record published with it (:func:`pair_commands`); the command of sample k is the last one received
before sample k+1 was (:func:`applied_commands`); experiment time comes from the controller's ``t_s``, else the
stamps less an origin (:func:`experiment_time`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["NS_PER_S", "STAMP_MATCH_NS", "applied_commands", "between", "experiment_time", "fill_gaps",
           "match_stamps", "pair_commands", "sorted_by"]

STAMP_MATCH_NS = 2_000
"""Largest difference (ns) between a record's float ``stamp_s`` and a sample stamp that still matches."""
NS_PER_S = 1_000_000_000


def match_stamps(sample_ns: NDArray[np.int64], record_stamp_s: NDArray[np.float64],
                 tol_ns: int = STAMP_MATCH_NS) -> NDArray[np.int64]:
    """Index of the sample each record belongs to (-1: none within ``tol_ns``); ``sample_ns`` sorted.

    The float stamps are compared as offsets from the first sample, so no precision is lost
    to the epoch's size beyond that of ``stamp_s`` itself.
    """
    if sample_ns.size == 0:
        return np.full(record_stamp_s.size, -1, np.int64)
    base = int(sample_ns[0])
    rel = np.rint((record_stamp_s - base / NS_PER_S) * NS_PER_S)
    rel = np.where(np.isfinite(rel), rel, -1e30)
    s_rel = (sample_ns - base).astype(float)
    pos = np.clip(np.searchsorted(s_rel, rel), 1, max(s_rel.size - 1, 1))
    left = np.clip(pos - 1, 0, s_rel.size - 1)
    right = np.clip(pos, 0, s_rel.size - 1)
    pick = np.where(np.abs(s_rel[left] - rel) <= np.abs(s_rel[right] - rel), left, right)
    ok = np.abs(s_rel[pick] - rel) <= tol_ns
    return np.where(ok, pick, -1).astype(np.int64)


def _same(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Row-wise equality within 1e-12, NaN equal to NaN."""
    close = (np.abs(a - b) <= 1e-12) | (np.isnan(a) & np.isnan(b))
    return np.asarray(np.all(close, axis=-1))


PAIR_BLOCK = 65536
"""Commands paired with their records a block at a time (:func:`pair_commands`)."""


def pair_commands(cmd_recv_ns: NDArray[np.int64], cmd_values: NDArray[np.float64], rec_recv_ns: NDArray[np.int64],
                  rec_command: NDArray[np.float64]) -> NDArray[np.int64]:
    """The controller record each command message belongs to (-1: none); both sorted by receive time.

    The controller publishes a command and its record together; a command pairs with the
    record nearest it on the recorder's clock whose ``command`` field holds the same values
    (so a lost message on either topic does not shift the pairing). Each record pairs once.
    """
    out = np.full(cmd_recv_ns.size, -1, np.int64)
    n_rec = rec_recv_ns.size
    if n_rec == 0 or cmd_recv_ns.size == 0:
        return out
    width = min(cmd_values.shape[1], rec_command.shape[1])
    cmd_v, rec_v = cmd_values[:, :width], rec_command[:, :width]
    pos = np.searchsorted(rec_recv_ns, cmd_recv_ns)
    # the nearest record and the equality test a block of commands at a time: a 10-minute bag's full-length
    # temporaries would be most of the read-back's peak memory
    nearest = np.empty(cmd_recv_ns.size, np.int64)
    ok = np.empty(cmd_recv_ns.size, bool)
    for lo in range(0, cmd_recv_ns.size, PAIR_BLOCK):
        hi = lo + PAIR_BLOCK
        at, t = pos[lo:hi], cmd_recv_ns[lo:hi]
        left, right = np.clip(at - 1, 0, n_rec - 1), np.clip(at, 0, n_rec - 1)
        near = np.where(np.abs(rec_recv_ns[left] - t) <= np.abs(rec_recv_ns[right] - t), left, right)
        nearest[lo:hi] = near
        ok[lo:hi] = _same(rec_v[near], cmd_v[lo:hi])
    taken = np.zeros(n_rec, bool)
    first_use = np.zeros(cmd_recv_ns.size, bool)
    idx = np.nonzero(ok)[0]
    chosen = nearest[idx]
    if chosen.size < 2 or bool(np.all(chosen[1:] >= chosen[:-1])):  # sorted (both sides are): first of each run
        first = np.flatnonzero(np.concatenate(([True], chosen[1:] != chosen[:-1]))) if chosen.size else chosen
    else:
        _, first = np.unique(chosen, return_index=True)
    del chosen
    first_use[idx[first]] = True
    out[first_use] = nearest[first_use]
    taken[nearest[first_use]] = True
    for i in np.nonzero(~first_use)[0]:  # the few the fast path left: look at the neighbours
        p = int(pos[i])
        cands = [c for c in (p - 2, p - 1, p, p + 1) if 0 <= c < n_rec and not taken[c]]
        cands.sort(key=lambda c: abs(int(rec_recv_ns[c]) - int(cmd_recv_ns[i])))
        for c in cands:
            if _same(rec_v[c], cmd_v[i]):
                out[i] = c
                taken[c] = True
                break
    return out


def applied_commands(sample_recv_ns: NDArray[np.int64], cmd_recv_ns: NDArray[np.int64],
                     cmd_values: NDArray[np.float64], n_inputs: int) -> NDArray[np.float64]:
    """Per sample k: the last command received before sample k+1 (see the module docstring)."""
    n = sample_recv_ns.size
    out = np.zeros((n, n_inputs))
    if cmd_recv_ns.size == 0 or n == 0:
        return out
    limit = np.empty(n, np.int64)
    limit[:-1] = sample_recv_ns[1:]
    limit[-1] = max(int(sample_recv_ns[-1]), int(cmd_recv_ns[-1])) + 1
    last = np.searchsorted(cmd_recv_ns, limit, side="left") - 1
    ok = last >= 0
    out[ok] = cmd_values[last[ok], :n_inputs]
    return out


def fill_gaps(t: NDArray[np.float64], values: NDArray[np.float64]) -> NDArray[np.float64]:
    """Linear interpolation over NaN rows, column by column (held at the ends)."""
    out = values.copy()
    for j in range(out.shape[1]):
        col = out[:, j]
        good = np.isfinite(col)
        if good.any() and not good.all():
            col[~good] = np.interp(t[~good], t[good], col[good])
    return out


def experiment_time(stamps: NDArray[np.int64], t_ctrl: NDArray[np.float64], origin: int | None,
                    notes: list[str]) -> tuple[NDArray[np.float64], bool]:
    """(experiment time per sample, whether the bag gave an origin)."""
    good = np.isfinite(t_ctrl)
    if origin is None and good.any():
        origin = int(np.median(stamps[good] - np.rint(t_ctrl[good] * NS_PER_S)))
    known = origin is not None
    if origin is None:
        origin = int(stamps[0])
        notes.append("no experiment time origin in the bag: time counted from the first sample")
    from_stamps = (stamps - origin) / NS_PER_S
    t = from_stamps.copy()
    t[good] = t_ctrl[good]
    if np.any(np.diff(t) <= 0.0):
        notes.append("controller t_s not monotonic with the stamps: experiment time from the stamps")
        return from_stamps, known
    return t, known


def between(t_ns: NDArray[np.int64], keep: NDArray[np.bool_], values: NDArray[np.int64]) -> NDArray[np.bool_]:
    """Where ``values`` (receive times) fall strictly between the last ``t_ns`` left out before the first kept one
    and the first left out after the last kept one: the stretch of the recording that belongs to the kept samples."""
    kept, dropped = t_ns[keep], t_ns[~keep]
    if not kept.size:
        return np.zeros(values.size, bool)
    before, after = dropped[dropped < kept.min()], dropped[dropped > kept.max()]
    lo = before.max() if before.size else np.iinfo(np.int64).min
    hi = after.min() if after.size else np.iinfo(np.int64).max
    return np.asarray((values > lo) & (values < hi))


def sorted_by(t_ns: NDArray[np.int64], rows: NDArray[np.float64]) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """``t_ns`` and ``rows`` in the (stable) order of ``t_ns``: the arrays themselves when already in it (a bag's
    log times are), so no copy is made."""
    if t_ns.size < 2 or bool(np.all(t_ns[1:] >= t_ns[:-1])):
        return t_ns, rows
    order = np.argsort(t_ns, kind="stable")
    return t_ns[order], rows[order]
