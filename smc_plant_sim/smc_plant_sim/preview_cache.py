"""The reference node's previews without ROS: trajectory samples on a fixed grid, and when they go out.

A preview published at experiment time t carries the trajectory sampled every ``dt_s`` from ``history_s`` before t
to ``horizon_s`` after it (:meth:`PreviewCache.preview`); each grid sample is computed once
(:class:`PreviewCache`). In lockstep a preview goes out at every multiple of the publish period of sim time, the
ones a late wake-up missed caught up (:func:`grid_times`), so the bag's previews do not depend on when the node
happens to see /clock.
"""

from __future__ import annotations

import math

import numpy as np

from smc_plant_sim.trajectory_base import Trajectory

__all__ = ["PreviewCache", "grid_times"]


def grid_times(now_ns: int, period_ns: int, last_ns: int | None) -> range:
    """The multiples of ``period_ns`` due at ``now_ns`` after the last one published (``last_ns``; None: only the
    newest), in order."""
    grid = now_ns - now_ns % period_ns
    first = grid if last_ns is None else last_ns + period_ns
    return range(first, grid + 1, period_ns)


class PreviewCache:
    """Trajectory samples on the grid t_k = k * dt_s (k may be negative: the pre-roll), computed once each.

    ``array(k0, k1)`` returns samples k0..k1 (inclusive) as an array (samples, joints, 4) of the reference and its
    first three derivatives; ``window`` the same as tuples. For t_k < 0 the sample at 0 is held with zero
    derivatives. The samples are kept in one array from the oldest asked for on (older ones are dropped): as
    tuples, a preview of 251 samples costs 0.5 ms of Python per publication.
    """

    def __init__(self, trajectory: Trajectory, dt_s: float, n_derivatives: int = 4) -> None:
        self.trajectory = trajectory
        self.dt_s = dt_s
        self.n_derivatives = n_derivatives
        self._hold = self._eval(np.zeros(1))[0]
        self._hold[:, 1:] = 0.0
        self._base = 0                                   # k of row 0
        self._rows = np.empty((0, *self._hold.shape))
        self._known = np.zeros(0, dtype=bool)

    def _eval(self, t_s: np.ndarray) -> np.ndarray:
        """(N, joints, n_derivatives) at the times ``t_s``: one :meth:`Trajectory.sample_array` call (columns past
        the trajectory's four are zero)."""
        r = self.trajectory.sample_array(t_s)
        d = self.n_derivatives
        out = np.zeros((r.shape[0], r.shape[1], d))
        out[:, :, :min(d, r.shape[2])] = r[:, :, :d]
        return out

    def array(self, k0: int, k1: int) -> np.ndarray:
        """Samples k0..k1 as an array (k1 - k0 + 1, joints, derivatives)."""
        lo = max(k0, 0)
        if lo > self._base:   # nothing before k0 is asked for again: drop it
            drop = min(lo - self._base, self._rows.shape[0])
            self._rows, self._known = self._rows[drop:], self._known[drop:]
            self._base = lo if not self._rows.shape[0] else self._base + drop
        need = k1 + 1 - self._base - self._rows.shape[0]
        if need > 0:          # room for the new samples (twice what is missing: fewer copies)
            self._rows = np.concatenate([self._rows, np.empty((2 * need, *self._hold.shape))])
            self._known = np.concatenate([self._known, np.zeros(2 * need, dtype=bool)])
        i0, i1 = lo - self._base, k1 + 1 - self._base
        missing = np.flatnonzero(~self._known[i0:max(i0, i1)]) + i0
        if missing.size:
            self._rows[missing] = self._eval((self._base + missing) * self.dt_s)
            self._known[missing] = True
        rows = self._rows[i0:max(i0, i1)]
        before = min(k1 + 1, 0) - k0                     # pre-roll samples: the hold
        if before <= 0:
            return rows
        return np.concatenate([np.broadcast_to(self._hold, (before, *self._hold.shape)), rows])

    def window(self, k0: int, k1: int) -> list[tuple[tuple[float, ...], ...]]:
        """:meth:`array` as a list of samples, each a tuple per joint of (r, r', r'', r''')."""
        return [tuple(tuple(float(x) for x in joint) for joint in row) for row in self.array(k0, k1)]

    def preview(self, t_s: float, history_s: float, horizon_s: float) -> tuple[float, np.ndarray]:
        """What a preview published at experiment time ``t_s`` carries: (time of its first sample, the samples
        of the grid from ``history_s`` before ``t_s`` to ``horizon_s`` after it, both ends included)."""
        dt = self.dt_s
        k0 = math.floor((t_s - history_s) / dt)
        k1 = math.ceil((t_s + horizon_s) / dt)
        return k0 * dt, self.array(k0, k1)
