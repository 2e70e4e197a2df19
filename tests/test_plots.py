"""Figures: a real PNG of the expected size, every panel with data drawn in it (read back with imread)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from smc_control.analysis.plots import DPI, ROWS, Trace, batch_member, plot_runs, sliding_unit
from smc_control.simulator import SimResult
from smc_plant_sim.trajectory_base import Segment


def _result(n_joints: int = 1, duration_s: float = 1.0, lag_s: float = 0.05) -> SimResult:
    t = np.arange(round(duration_s * 1000) + 1) * 1e-3
    ref = np.where(t < 0.5, 0.4, 0.1)[:, None].repeat(n_joints, axis=1)
    pos = ref * (1.0 - np.exp(-t / lag_s))[:, None]
    return SimResult(t_s=t, reference=ref, position=pos, velocity=np.gradient(pos, t, axis=0),
                     command=3.0 * (ref - pos), sliding=50.0 * (pos - ref), joint_names=tuple(f"j{j}" for j in
                                                                                              range(n_joints)),
                     input_names=tuple(f"u{j}" for j in range(n_joints)), command_unit="voltage",
                     segments=[Segment(0.0, duration_s, "smooth")], wall_s=0.0, sim_s=duration_s)


def _coloured(img: np.ndarray, box: tuple[int, int, int, int], margin: int = 4) -> int:
    """Pixels inside the panel (frame and ticks excluded) that carry colour: the runs' lines, not the
    black reference, the grey grid or the white background."""
    x0, y0, x1, y1 = box
    region = img[y0 + margin : y1 - margin, x0 + margin : x1 - margin, :3]
    chroma = region.max(axis=2) - region.min(axis=2)
    return int(np.count_nonzero(chroma > 0.25))


def test_png_has_the_expected_size_and_every_panel_is_drawn(tmp_path: Path) -> None:
    traces = [Trace("fast", _result(lag_s=0.02), "s2"), Trace("slow", _result(lag_s=0.1), "s2")]
    info = plot_runs(traces, tmp_path / "fig.png", title="test", figsize=(8.0, 9.0))
    img = mpimg.imread(str(info.path))
    assert img.shape[:2] == (9 * DPI, 8 * DPI)
    assert (info.width_px, info.height_px) == (8 * DPI, 9 * DPI)
    assert set(info.panels) == {f"{row}/0" for row in ROWS}
    tops = []
    for name, box in info.panels.items():
        x0, y0, x1, y1 = box
        assert 0 <= x0 < x1 <= info.width_px and 0 <= y0 < y1 <= info.height_px, name
        assert _coloured(img, box) > 50, f"panel {name} is blank"
        tops.append(y0)
    assert tops == sorted(tops)  # panels stacked top to bottom in ROWS order


def test_a_panel_without_data_is_seen_blank(tmp_path: Path) -> None:
    """The check above can fail: a run without a sliding variable leaves that panel empty."""
    r = _result()
    r = replace(r, sliding=np.full_like(r.sliding, np.nan))
    info = plot_runs([Trace("no sliding", r)], tmp_path / "fig.png")
    img = mpimg.imread(str(info.path))
    assert _coloured(img, info.panels["sliding/0"]) == 0
    assert _coloured(img, info.panels["position/0"]) > 50


def test_multi_joint_plants_get_one_column_per_joint(tmp_path: Path) -> None:
    info = plot_runs([Trace("a", _result(3)), Trace("b", _result(3, lag_s=0.1))], tmp_path / "fig3.png")
    img = mpimg.imread(str(info.path))
    assert img.shape[1] == info.width_px and img.shape[0] == info.height_px
    assert len(info.panels) == len(ROWS) * 3
    for name, box in info.panels.items():
        assert _coloured(img, box) > 50, name


def test_batch_member_and_units() -> None:
    r = _result()
    batch = replace(r, position=np.stack([r.position, 2 * r.position], axis=-1),
                    velocity=np.stack([r.velocity] * 2, axis=-1), command=np.stack([r.command] * 2, axis=-1),
                    sliding=np.stack([r.sliding] * 2, axis=-1), batch=2)
    second = batch_member(batch, 1)
    assert second.batch is None
    np.testing.assert_array_equal(second.position, 2 * r.position)
    assert batch_member(r, 0) is r
    assert sliding_unit(["s2", "s2"]) == "rad/s"
    assert sliding_unit(["s1"]) == "rad"
    assert "S1" in sliding_unit(["s1", "s2"])


def test_no_runs_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="at least one"):
        plot_runs([], tmp_path / "x.png")
