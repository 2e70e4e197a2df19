"""The control-law interface: ``reset()`` and ``step()`` from measured position to command.

Every law runs once per control period as compiled kernels (numba; :mod:`smc_control.kernels` for the
sliding-mode laws, :mod:`smc_control.laws.pbsmc` for the SEA laws, :mod:`smc_control.laws.baselines` for the
PID), written once as pure functions (state, input, parameters) -> (new state, command):

1. Levant's differentiator on each controlled joint's measured position gives q, dq, ddq
   estimates (:func:`smc_control.kernels.levant`).
2. Tracking errors e^(i) = q^(i) estimate - reference^(i).
3. The sliding variable of the chosen surface (:func:`smc_control.kernels.sliding`):
   ``s1``: s = e, s' = de;  ``s2``: s = de + lambda e, s' = dde + lambda de.
4. The law's command (volts or N m, ``LawContext.output_mode``), saturated to the output limits.
5. Bumpless transfer (:func:`smc_control.kernels.hand_over`): after :meth:`Law.warm_start` the first
   command equals the command in force, and the difference decays with ``LawContext.transfer_tau_s``.

A law object holds its kernel's state (``_st``: one row per joint, the differentiator in columns 0 to 6,
a trailing batch axis first for a batch) and parameter vector; its ``step`` calls the kernel (a batch:
once per scenario). No clock is read here: time comes in as ``t_s``; the same object runs offline and in
the controller node.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from smc_control.differentiator import differentiator_gains
from smc_control.surfaces import SURFACES
from smc_msgs_py.schema import ParameterError, ParamSet, param
from smc_plant_sim.plants.base import InputMode, NominalModel, Vector

__all__ = ["ControllerConfig", "Law", "LawContext", "LawOutput", "check_period", "padded"]


@dataclass(frozen=True)
class ControllerConfig(ParamSet):
    """Settings shared by every law: surface, differentiator, output."""

    surface: str = param("s2", choices=SURFACES, doc="sliding variable: s1 = e, s2 = de/dt + lambda e")
    lambda_per_s: float = param(100.0, lo=0.0, hi=1.0e4, unit="1/s", doc="S2 slope lambda")
    diff_order: int = param(2, lo=1, hi=5, doc="order of Levant's differentiator on measured position")
    diff_lipschitz: float = param(
        2.0e4, lo=1.0e-6, hi=1.0e9, unit="rad/s^(order+1)",
        doc="differentiator constant L: bound of |q^(order+1)| (plants may set their own default)"
    )
    output_mode: str = param("voltage", choices=("voltage", "torque"), doc="unit of the law's command")
    transfer_tau_s: float = param(0.05, lo=1.0e-4, hi=10.0, unit="s", doc="bumpless-transfer decay time")
    output_limit: float = param(0.0, lo=0.0, hi=1.0e6, unit="V or N m",
                                doc="bound of |command| in the law's unit (0 = the plant's own limits; never "
                                    "above them)")


@dataclass
class LawContext:
    """What a law is told about the loop it runs in."""

    n_joints: int
    dt_s: float
    model: NominalModel | None
    u_min: float
    u_max: float
    config: ControllerConfig = field(default_factory=ControllerConfig)
    joints: tuple[int, ...] | None = None
    """Indices into the measured position vector of the controlled joints (default 0..n_joints-1).
    Laws receive every measured joint position (a law like PBSMC also uses non-controlled joints)."""

    def __post_init__(self) -> None:
        if self.joints is None:
            self.joints = tuple(range(self.n_joints))
        if len(self.joints) != self.n_joints:
            raise ValueError(f"LawContext.joints = {self.joints}: needs {self.n_joints} indices")

    @property
    def output_mode(self) -> InputMode:
        return self.config.output_mode  # type: ignore[return-value]


@dataclass(slots=True)
class LawOutput:
    """A command and its diagnostics."""

    command: Vector
    sliding: Vector
    sliding_rate: Vector
    saturated: Vector
    gains: dict[str, Vector] = field(default_factory=dict)


class Law(abc.ABC):
    """Base of every law. Subclasses set ``name``/``params_type`` and implement ``reset`` (the kernel's state
    ``_st``, rows per joint with the differentiator in columns 0..6) and ``step``."""

    name: ClassVar[str]
    params_type: ClassVar[type[ParamSet]]
    needs_model: ClassVar[bool] = False
    surfaces: ClassVar[tuple[str, ...]] = SURFACES
    """The surfaces the law can run on (relative degree permitting)."""
    surface_defaults: ClassVar[dict[str, dict[str, Any]]] = {}
    """Gains that replace the ParamSet defaults on a given surface (where the law's gains
    have other units there, e.g. twisting on s1 acts on u, on s2 on du/dt); applied by
    :func:`smc_control.simulator.law_defaults` wherever a gain is not given explicitly."""
    transfer_column: ClassVar[int]
    """Column of the bumpless-transfer offset in a joint's state row (then the last command, a transfer pending:
    :func:`smc_control.kernels.hand_over`)."""
    _st: np.ndarray

    def __init__(self, params: ParamSet | None = None, *, context: LawContext, batch: int | None = None) -> None:
        self.params = params if params is not None else self.params_type()
        self.context = context
        if batch is not None and batch < 1:
            raise ValueError(f"batch = {batch}: must be at least 1")
        self.batch = batch
        cfg = context.config
        if cfg.surface not in self.surfaces:
            raise ParameterError(
                f"law {self.name} cannot run on surface {cfg.surface!r}; accepted: {', '.join(self.surfaces)}"
            )
        if self.needs_model and context.model is None:
            raise ParameterError(f"law {self.name} needs a nominal model of the plant")
        if context.model is not None and context.model.input_mode != cfg.output_mode:
            raise ParameterError(
                f"law {self.name}: model input mode {context.model.input_mode!r} differs from "
                f"output_mode {cfg.output_mode!r}"
            )
        self.diff_order = max(cfg.diff_order, 2)
        """Order of the joints' differentiators."""
        self.diff_gains = differentiator_gains(self.diff_order, cfg.diff_lipschitz)
        self._joint0 = (context.joints or (0,))[0]
        self.reset()

    # -- life cycle -------------------------------------------------------------
    @abc.abstractmethod
    def reset(self) -> None:
        """Forget every state: differentiators re-initialize on the next measurement."""

    def _state(self, j: int, i: int) -> Any:
        """Column ``i`` of joint ``j``'s state row: a float, or a (B,) copy for a batch."""
        return float(self._st[j, i]) if self.batch is None else self._st[:, j, i].copy()

    def export_estimates(self) -> list[tuple[Any, ...]]:
        """Differentiator states per joint (z_0..z_order), for handing over to another law."""
        return [tuple(self._state(j, i) for i in range(self.diff_order + 1)) for j in range(self.context.n_joints)]

    def velocity_estimate(self) -> Vector:
        """The differentiators' velocity estimates per controlled joint (rad/s)."""
        return tuple(self._state(j, 1) for j in range(self.context.n_joints))

    def load_estimates(self, estimates: list[tuple[Any, ...]]) -> None:
        """Start the joints' differentiators from ``estimates`` (as :meth:`export_estimates` gives them)."""
        if len(estimates) != self.context.n_joints:
            raise ValueError(f"law {self.name}: {len(estimates)} differentiator states for {self.context.n_joints} "
                             "joints")
        for j, z in enumerate(estimates):
            for i in range(6):
                self._st[..., j, i] = z[i] if i < len(z) else 0.0
            self._st[..., j, 6] = 1.0

    def warm_start(self, command: Vector, estimates: list[tuple[Any, ...]] | None = None) -> None:
        """Start from the loop's current command and estimator states (bumpless switch)."""
        if estimates is not None:
            self.load_estimates(estimates)
        c = self.transfer_column
        for j in range(self.context.n_joints):
            self._st[..., j, c + 1] = command[j]
            self._st[..., j, c + 2] = 1.0

    # -- one period -------------------------------------------------------------
    @abc.abstractmethod
    def step(self, t_s: float, position: Vector, reference: tuple[tuple[Any, ...], ...], dt_s: float) -> LawOutput:
        """One control period: measured positions of every plant joint (the controlled ones are
        picked by ``context.joints``), reference derivatives per controlled joint
        (``reference[j][i]`` is the i-th derivative), period (s)."""


def check_period(dt_s: float) -> None:
    """The control period must be positive and finite."""
    if not dt_s > 0.0 or dt_s == math.inf:
        raise ValueError(f"dt_s = {dt_s!r}: the control period must be positive and finite")


def padded(reference: tuple[tuple[Any, ...], ...], n: int) -> list[list[Any]]:
    """Each joint's reference and its first ``n - 1`` derivatives, zero where the trajectory gives fewer."""
    return [[r[i] if len(r) > i else 0.0 for i in range(n)] for r in reference]

