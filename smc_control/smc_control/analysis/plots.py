"""Figures like the seed papers': one panel per quantity, runs overlaid, units on the axes.

Rows, top to bottom: reference and position (rad), tracking error e = q - r (rad), command
(V or N m, the plant's input unit), sliding variable s (rad on S1, rad/s on S2). A plant
with several controlled joints gets one column per joint. The reference is drawn once
(black, dashed) per column when every run followed the same one, else per run.

Matplotlib runs on the Agg backend (no display); the output is PNG at :data:`DPI`, of
``figsize`` inches, so a figure's pixel size is known in advance (the tests check it).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np

from smc_control.sim_result import SimResult

__all__ = ["DPI", "ROWS", "FigureInfo", "Trace", "batch_member", "plot_runs", "sliding_unit"]

DPI = 100
ROWS: tuple[str, ...] = ("position", "error", "command", "sliding")
UNIT_LABELS = {"voltage": "V", "torque": "N m"}
SLIDING_UNITS = {"s1": "rad", "s2": "rad/s"}


@dataclass(frozen=True)
class Trace:
    """One run to draw: a single-scenario SimResult, its legend label, and the surface it ran on."""

    label: str
    result: SimResult
    surface: str | None = None


@dataclass(frozen=True)
class FigureInfo:
    """A written figure: its path, size in pixels, and each panel's box in pixels.

    ``panels`` maps "row/column" (e.g. ``"error/0"``) to (x0, y0, x1, y1), measured from the
    image's top-left corner, as an image array is indexed (row = y).
    """

    path: Path
    width_px: int
    height_px: int
    panels: dict[str, tuple[int, int, int, int]]


def batch_member(result: SimResult, index: int) -> SimResult:
    """Scenario ``index`` of a batch result as a single-run SimResult (a single run is returned as is)."""
    if result.batch is None:
        return result

    def pick(a: np.ndarray) -> np.ndarray:
        return a[..., index] if a.ndim == 3 else a

    return replace(result, reference=pick(result.reference), position=pick(result.position),
                   velocity=pick(result.velocity), command=pick(result.command), sliding=pick(result.sliding),
                   batch=None)


def sliding_unit(surfaces: Sequence[str | None]) -> str:
    """The sliding variable's unit for these surfaces ("rad", "rad/s", or both named)."""
    units = {SLIDING_UNITS.get(s or "", "") for s in surfaces}
    units.discard("")
    if len(units) == 1:
        return units.pop()
    return "rad on S1, rad/s on S2"


def _same_reference(traces: Sequence[Trace]) -> bool:
    first = traces[0].result
    for tr in traces[1:]:
        r = tr.result
        if r.t_s.shape != first.t_s.shape or r.reference.shape != first.reference.shape:
            return False
        if not np.allclose(r.reference, first.reference, atol=1e-9, equal_nan=True):
            return False
    return True


def plot_runs(traces: Sequence[Trace], path: str | Path, *, title: str | None = None,
              figsize: tuple[float, float] | None = None, t_range_s: tuple[float, float] | None = None) -> FigureInfo:
    """Draw the runs into a PNG at ``path`` (see the module docstring); returns where the panels are."""
    if not traces:
        raise ValueError("plot_runs needs at least one run")
    path = Path(path)
    n_cols = max(tr.result.reference.shape[1] for tr in traces)
    if figsize is None:
        figsize = (7.0 * n_cols if n_cols > 1 else 10.0, 10.0)
    fig, axes = plt.subplots(len(ROWS), n_cols, figsize=figsize, dpi=DPI, sharex="col", squeeze=False)
    units = {tr.result.command_unit for tr in traces}
    cmd_unit = " / ".join(sorted(UNIT_LABELS.get(u, u) for u in units))
    s_unit = sliding_unit([tr.surface for tr in traces])
    common_ref = _same_reference(traces)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for j in range(n_cols):
        ax_pos, ax_err, ax_cmd, ax_s = axes[:, j]
        for i, tr in enumerate(traces):
            r = tr.result
            if j >= r.reference.shape[1]:
                continue
            c = colors[i % len(colors)]
            t = r.t_s
            if not common_ref:
                ax_pos.plot(t, r.reference[:, j], color=c, ls="--", lw=0.8)
            ax_pos.plot(t, r.position[:, j], color=c, lw=1.0, label=tr.label)
            ax_err.plot(t, r.position[:, j] - r.reference[:, j], color=c, lw=0.8, label=tr.label)
            cmd = r.command
            inputs = [j] if cmd.shape[1] == r.reference.shape[1] else list(range(cmd.shape[1]))
            for m in inputs:
                ax_cmd.plot(t, cmd[:, m], color=c, lw=0.6, label=tr.label)
            ax_s.plot(t, r.sliding[:, j], color=c, lw=0.6, label=tr.label)
        if common_ref:
            r0 = traces[0].result
            ax_pos.plot(r0.t_s, r0.reference[:, j], color="black", ls="--", lw=0.9, label="reference")
        joint = traces[0].result.joint_names[j] if j < len(traces[0].result.joint_names) else f"joint {j}"
        suffix = f" ({joint})" if n_cols > 1 else ""
        ax_pos.set_ylabel(f"position{suffix} (rad)")
        ax_err.set_ylabel(f"tracking error e{suffix} (rad)")
        ax_cmd.set_ylabel(f"command u ({cmd_unit})")
        ax_s.set_ylabel(f"sliding variable s ({s_unit})")
        ax_s.set_xlabel("time (s)")
        for ax in axes[:, j]:
            ax.grid(True, lw=0.3, alpha=0.6)
            if t_range_s is not None:
                ax.set_xlim(*t_range_s)
        if j == 0:
            ax_pos.legend(loc="best", fontsize="small")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.canvas.draw()
    width, height = (round(v) for v in fig.canvas.get_width_height())
    panels: dict[str, tuple[int, int, int, int]] = {}
    for row, name in enumerate(ROWS):
        for j in range(n_cols):
            x0, y0, x1, y1 = axes[row, j].get_window_extent().extents
            panels[f"{name}/{j}"] = (int(np.ceil(x0)), int(np.ceil(height - y1)), int(np.floor(x1)),
                                     int(np.floor(height - y0)))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, format="png")
    plt.close(fig)
    return FigureInfo(path=path, width_px=width, height_px=height, panels=panels)
