"""The reference node's previews without ROS: the window a publication carries and the lockstep grid
(smc_plant_sim.preview_cache)."""

from __future__ import annotations

import numpy as np
import pytest

from smc_plant_sim.preview_cache import PreviewCache, grid_times
from smc_plant_sim.registry import trajectory_class

MS = 1_000_000


class _Ramp:
    """r(t) = t on one joint (r and r' only)."""

    duration_s = 10.0

    def sample_array(self, t_s: np.ndarray) -> np.ndarray:
        return np.stack([t_s, np.ones_like(t_s)], axis=1)[:, None, :]


def test_a_preview_spans_the_grid_from_history_before_to_horizon_after_its_time() -> None:
    cache = PreviewCache(_Ramp(), 1.0e-3)  # type: ignore[arg-type]
    t_first, samples = cache.preview(0.0105, 0.05, 0.2)
    # floor((0.0105 - 0.05) / dt) = -40 and ceil((0.0105 + 0.2) / dt) = 211, both ends included
    assert t_first == pytest.approx(-0.040) and samples.shape == (252, 1, 4)
    assert np.all(samples[:40, 0, :] == 0.0)  # pre-roll (t < 0): r(0) held, no derivatives
    np.testing.assert_allclose(samples[40:, 0, 0], np.arange(0, 212) * 1.0e-3)
    assert np.all(samples[40:, 0, 1] == 1.0)
    t_on_grid, on_grid = cache.preview(0.100, 0.0, 0.002)  # a time on the grid: no extra sample
    assert t_on_grid == pytest.approx(0.100) and on_grid.shape[0] == 3


def test_a_preview_of_a_real_trajectory_carries_its_samples() -> None:
    traj = trajectory_class("egr_benchmark")(n_joints=1)
    cache = PreviewCache(traj, 1.0e-3)
    t_first, samples = cache.preview(2.0, 0.05, 0.2)
    k = round(t_first / 1.0e-3) + np.arange(samples.shape[0])
    np.testing.assert_array_equal(samples, traj.sample_array(k * 1.0e-3))


def test_lockstep_previews_go_out_on_the_grid_and_a_late_wake_up_catches_the_missed_ones_up() -> None:
    p = 20 * MS
    assert list(grid_times(1_000 * MS + 7 * MS, p, None)) == [1_000 * MS]  # the first: the newest grid time only
    assert list(grid_times(1_000 * MS + 7 * MS, p, 1_000 * MS)) == []      # nothing new due
    assert list(grid_times(1_065 * MS, p, 1_000 * MS)) == [1_020 * MS, 1_040 * MS, 1_060 * MS]
    assert list(grid_times(1_080 * MS, p, 1_060 * MS)) == [1_080 * MS]     # exactly on the grid: due
