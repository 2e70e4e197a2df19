"""The named time series of one offline run or a batch (:class:`SimResult`), and their metrics.

Apart from :mod:`smc_control.simulator` so that a reader of bags (:mod:`smc_control.analysis.align`) gets the
type without importing the plants, laws and their compiled kernels.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from smc_control.metrics import compute_metrics
from smc_plant_sim.trajectory_base import Segment

__all__ = ["SimResult"]


@dataclass
class SimResult:
    """Named time series of one run (or a batch: a trailing batch axis on every array).

    t_s (N,); reference, position, velocity, sliding (N, J[, B]) per controlled joint;
    command (N, M[, B]) per plant input, in the plant's input unit.
    """

    t_s: np.ndarray
    reference: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    command: np.ndarray
    sliding: np.ndarray
    joint_names: tuple[str, ...]
    input_names: tuple[str, ...]
    command_unit: str
    segments: list[Segment]
    wall_s: float
    sim_s: float
    batch: int | None = None

    def metrics(self, index: int | None = None) -> dict[str, Any]:
        """Metrics of the run (or of scenario ``index`` of a batch)."""
        if self.batch is None:
            ref, pos, cmd = self.reference, self.position, self.command
        else:
            b = 0 if index is None else index
            ref = self.reference if self.reference.ndim == 2 else self.reference[..., b]
            pos, cmd = self.position[..., b], self.command[..., b]
        m = compute_metrics(self.t_s, ref, pos, cmd, self.segments, self.joint_names)
        m["sim_s"] = self.sim_s
        m["wall_s"] = self.wall_s
        return m

    def columns(self) -> dict[str, np.ndarray]:
        """The CSV columns: t_s, reference_rad, position_rad, velocity_rad_s, command, sliding_variable
        (suffixed _<joint> on multi-joint plants, _<input> for several inputs)."""
        cols: dict[str, np.ndarray] = {"t_s": self.t_s}
        multi = len(self.joint_names) > 1
        for j, name in enumerate(self.joint_names):
            sfx = f"_{name}" if multi else ""
            cols[f"reference_rad{sfx}"] = self.reference[:, j]
            cols[f"position_rad{sfx}"] = self.position[:, j]
            cols[f"velocity_rad_s{sfx}"] = self.velocity[:, j]
            cols[f"sliding_variable{sfx}"] = self.sliding[:, j]
        for m, name in enumerate(self.input_names):
            sfx = f"_{name}" if len(self.input_names) > 1 else ""
            cols[f"command{sfx}"] = self.command[:, m]
        return cols
