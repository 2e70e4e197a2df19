"""What every reference trajectory offers.

``sample(t_s)`` returns, per controlled joint, the tuple (r, r', r'', r''') in rad,
rad/s, rad/s^2, rad/s^3 at time ``t_s``. ``segments()`` lists the pieces the metrics
score separately (each step, hold or ramp). Time is passed in; nothing reads a clock.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import ClassVar, Literal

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
    def sample(self, t_s: float) -> tuple[tuple[float, ...], ...]:
        """Per joint: (r, r', r'', r''') at ``t_s``."""

    def segments(self) -> list[Segment]:
        """The scored pieces; one 'smooth' segment over the whole duration by default."""
        return [Segment(0.0, self.duration_s, "smooth", joint=j) for j in range(self.n_joints)]
