"""What every reference trajectory offers.

``sample_array(t_s)`` evaluates the trajectory on a whole (N,) array of times: an array
(N, joints, 4) holding, per controlled joint, r, r', r'', r''' in rad, rad/s, rad/s^2,
rad/s^3. ``sample(t_s)`` is its view at one time (a tuple per joint of those four floats),
computed by the same call, so the two cannot disagree. ``segments()`` lists the pieces the
metrics score separately (each step, hold or ramp). Time is passed in; nothing reads a clock.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np

from smc_msgs_py.schema import ParamSet

__all__ = ["Segment", "Trajectory"]


@dataclass(frozen=True)
class Segment:
    """One piece of a trajectory.

    kind: 'step' (a jump at ``t_start_s`` of size ``step_rad`` to a hold until
    ``t_end_s``), 'hold' (constant), 'ramp' or 'smooth' (continuous motion).
    ``joint`` indexes the controlled joints.
    """

    t_start_s: float
    t_end_s: float
    kind: Literal["step", "hold", "ramp", "smooth"]
    step_rad: float = 0.0
    target_rad: float = 0.0
    joint: int = 0


class Trajectory(abc.ABC):
    """A reference trajectory for ``n_joints`` controlled joints."""

    name: ClassVar[str]
    params_type: ClassVar[type[ParamSet]]
    n_derivatives: ClassVar[int] = 3

    def __init__(self, params: ParamSet | None = None, *, n_joints: int = 1) -> None:
        self.params = params if params is not None else self.params_type()
        self.n_joints = n_joints

    @property
    @abc.abstractmethod
    def duration_s(self) -> float:
        """The natural length of the trajectory (s)."""

    @abc.abstractmethod
    def sample_array(self, t_s: np.ndarray) -> np.ndarray:
        """(N, n_joints, 4) floats: r, r', r'', r''' of every joint at each time of the (N,) array ``t_s``."""

    def sample(self, t_s: float) -> tuple[tuple[float, ...], ...]:
        """Per joint: (r, r', r'', r''') at ``t_s``, as Python floats (:meth:`sample_array` at that one time)."""
        row: list[list[float]] = self.sample_array(np.array([t_s], dtype=float))[0].tolist()
        return tuple(map(tuple, row))

    def segments(self) -> list[Segment]:
        """The scored pieces; one 'smooth' segment over the whole duration by default."""
        return [Segment(0.0, self.duration_s, "smooth", joint=j) for j in range(self.n_joints)]
