"""The control-law interface: ``reset()`` and ``step()`` from measured position to command.

Every law sees the same pipeline, run once per control period:

1. Levant's differentiator on each controlled joint's measured position gives
   q, dq, ddq estimates (:mod:`smc_control.differentiator`).
2. Tracking errors e^(i) = q^(i) estimate - reference^(i).
3. The sliding variable of the chosen surface (:mod:`smc_control.surfaces`):
   ``s1``: s = e, s' = de;  ``s2``: s = de + lambda e, s' = dde + lambda de.
4. The law's own :meth:`Law._control` turns that into a command (volts or N m,
   ``LawContext.output_mode``), then the base saturates it to the output limits.
5. Bumpless transfer: after :meth:`Law.warm_start` the first command equals the
   command in force, and the difference decays with ``LawContext.transfer_tau_s``.

No clock is read here: time comes in as ``t_s``; the same object runs offline and in
the controller node. Components are floats or (B,) arrays (see ``smc_plant_sim.backend``).
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

from smc_control.differentiator import LevantDifferentiator
from smc_control.surfaces import SURFACES
from smc_msgs_py.schema import ParameterError, ParamSet, param
from smc_plant_sim.backend import Ops, ops_for
from smc_plant_sim.plants.base import InputMode, NominalModel, Vector

__all__ = ["ControllerConfig", "Law", "LawContext", "LawOutput", "StepData"]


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
class StepData:
    """Per-joint signals of one step (tuples, one component per controlled joint)."""

    t_s: float
    dt_s: float
    q: Vector
    dq: Vector
    ddq: Vector
    ref: tuple[tuple[Any, ...], ...]
    e: Vector
    de: Vector
    dde: Vector
    s: Vector
    ds: Vector
    u_prev: Vector


@dataclass(slots=True)
class LawOutput:
    """A command and its diagnostics."""

    command: Vector
    sliding: Vector
    sliding_rate: Vector
    saturated: Vector
    gains: dict[str, Vector] = field(default_factory=dict)


class Law(abc.ABC):
    """Base of every law. Subclasses set ``name``/``params_type`` and implement ``_control``."""

    name: ClassVar[str]
    params_type: ClassVar[type[ParamSet]]
    needs_model: ClassVar[bool] = False
    surfaces: ClassVar[tuple[str, ...]] = SURFACES
    """The surfaces the law can run on (relative degree permitting)."""
    surface_defaults: ClassVar[dict[str, dict[str, Any]]] = {}
    """Gains that replace the ParamSet defaults on a given surface (where the law's gains
    have other units there, e.g. twisting on s1 acts on u, on s2 on du/dt); applied by
    :func:`smc_control.scenario.law_defaults` wherever a gain is not given explicitly."""

    def __init__(self, params: ParamSet | None = None, *, context: LawContext, batch: int | None = None) -> None:
        self.params = params if params is not None else self.params_type()
        self.context = context
        self.batch = batch
        self.ops: Ops = ops_for(batch)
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
        self.diffs = [
            LevantDifferentiator(order=max(cfg.diff_order, 2), lipschitz=cfg.diff_lipschitz, ops=self.ops)
            for _ in range(context.n_joints)
        ]
        self._offset: list[Any] = [0.0] * context.n_joints
        self._u_prev: Vector = tuple(self.ops.full(0.0) for _ in range(context.n_joints))
        self._pending_transfer = False
        self._decay_dt = -1.0
        self._decay = 1.0
        # the configuration is fixed for the law's life: the per-period path reads these
        self._s2 = cfg.surface == "s2"
        self._lam = cfg.lambda_per_s
        self._joint0 = (context.joints or (0,))[0]
        if type(self).step is Law.step and context.n_joints == 1:
            self.step = self._step_one  # type: ignore[method-assign]  # the same step, one call less
        self.reset()

    # -- life cycle -------------------------------------------------------------
    def reset(self) -> None:
        """Forget every state: differentiators re-initialize on the next measurement."""
        for d in self.diffs:
            d.initialized = False
        self._offset = [0.0] * self.context.n_joints
        self._u_prev = tuple(self.ops.full(0.0) for _ in range(self.context.n_joints))
        self._reset_law()

    def _reset_law(self) -> None:
        """Reset the law's own states (integrators, adaptive gains)."""

    def set_params(self, params: ParamSet) -> None:
        """New gains, keeping every state (a gain change while running is bumpless)."""
        if not isinstance(params, self.params_type):
            raise ParameterError(f"law {self.name} takes {self.params_type.__name__}, not {type(params).__name__}")
        self.params = params

    def export_estimates(self) -> list[tuple[Any, ...]]:
        """Differentiator states, for handing over to another law."""
        return [d.state() for d in self.diffs]

    def warm_start(self, command: Vector, estimates: list[tuple[Any, ...]] | None = None) -> None:
        """Start from the loop's current command and estimator states (bumpless switch)."""
        if estimates is not None:
            for d, z in zip(self.diffs, estimates, strict=True):
                d.load_state(z)
        self._u_prev = tuple(command)
        self._pending_transfer = True

    # -- one period -------------------------------------------------------------
    def step(self, t_s: float, position: Vector, reference: tuple[tuple[Any, ...], ...], dt_s: float) -> LawOutput:
        """One control period: measured positions of every plant joint (the controlled ones are
        picked by ``context.joints``), reference derivatives per controlled joint
        (``reference[j][i]`` is the i-th derivative), period (s)."""
        if not dt_s > 0.0 or dt_s == math.inf:
            raise ValueError(f"dt_s = {dt_s!r}: the control period must be positive and finite")
        n = len(self.diffs)
        if n == 1:
            return self._step_one(t_s, position, reference, dt_s)
        cfg = self.context.config
        s2 = self._s2
        lam = self._lam
        joints = self.context.joints or ()
        q: list[Any] = [0.0] * n
        dq: list[Any] = [0.0] * n
        ddq: list[Any] = [0.0] * n
        e: list[Any] = [0.0] * n
        de: list[Any] = [0.0] * n
        dde: list[Any] = [0.0] * n
        s: list[Any] = [0.0] * n
        ds: list[Any] = [0.0] * n
        for j in range(n):
            z = self.diffs[j].update(position[joints[j]], dt_s)
            r = reference[j]
            nr = len(r)
            ej = z[0] - r[0]
            dej = z[1] - (r[1] if nr > 1 else 0.0)
            ddej = z[2] - (r[2] if nr > 2 else 0.0)
            q[j], dq[j], ddq[j], e[j], de[j], dde[j] = z[0], z[1], z[2], ej, dej, ddej
            if s2:
                s[j], ds[j] = dej + lam * ej, ddej + lam * dej
            else:
                s[j], ds[j] = ej, dej
        data = StepData(t_s, dt_s, tuple(q), tuple(dq), tuple(ddq), reference, tuple(e), tuple(de), tuple(dde),
                        tuple(s), tuple(ds), self._u_prev)
        raw, gains = self._control(data)
        if self._pending_transfer:
            self._offset = [up - u for up, u in zip(self._u_prev, raw, strict=True)]
            self._pending_transfer = False
        if dt_s != self._decay_dt:
            self._decay_dt = dt_s
            self._decay = math.exp(-dt_s / cfg.transfer_tau_s)
        decay = self._decay
        lo, hi = self.context.u_min, self.context.u_max
        clip = self.ops.clip
        offset = self._offset
        cmd: list[Any] = [0.0] * n
        sat: list[Any] = [False] * n
        for j in range(len(raw)):
            total = raw[j] + offset[j]
            offset[j] = offset[j] * decay
            cmd[j] = clip(total, lo, hi)
            sat[j] = (total < lo) | (total > hi)
        command = tuple(cmd)
        self._after_saturation(data, raw, command)
        self._u_prev = command
        return LawOutput(command, tuple(s), tuple(ds), tuple(sat), gains)

    def _step_one(self, t_s: float, position: Any, reference: tuple[tuple[Any, ...], ...], dt_s: float) -> LawOutput:
        """``step`` for one controlled joint: the same computation without the per-joint lists
        (the 1 kHz path of the single-joint plants; ``position`` is every measured joint)."""
        if not dt_s > 0.0 or dt_s == math.inf:
            raise ValueError(f"dt_s = {dt_s!r}: the control period must be positive and finite")
        ops = self.ops
        z = self.diffs[0].update(position[self._joint0], dt_s)
        z0, z1, z2 = z[0], z[1], z[2]
        r = reference[0]
        nr = len(r)
        e = z0 - r[0]
        de = z1 - r[1] if nr > 1 else z1
        dde = z2 - r[2] if nr > 2 else z2
        if self._s2:
            lam = self._lam
            s, ds = de + lam * e, dde + lam * de
        else:
            s, ds = e, de
        u_prev = self._u_prev
        data = StepData(t_s, dt_s, (z0,), (z1,), (z2,), reference, (e,), (de,), (dde,), (s,), (ds,), u_prev)
        raw, gains = self._control(data)
        offset = self._offset
        if self._pending_transfer:
            offset = self._offset = [u_prev[0] - raw[0]]
            self._pending_transfer = False
        if dt_s != self._decay_dt:
            self._decay_dt = dt_s
            self._decay = math.exp(-dt_s / self.context.config.transfer_tau_s)
        ctx = self.context
        lo, hi = ctx.u_min, ctx.u_max
        off = offset[0]
        total = raw[0] + off
        offset[0] = off * self._decay
        command = (ops.clip(total, lo, hi),)
        self._after_saturation(data, raw, command)
        self._u_prev = command
        return LawOutput(command, (s,), (ds,), ((total < lo) | (total > hi),), gains)

    def kernel_params(self) -> Any:
        """The parameter vector of :func:`smc_control.kernels.law_step` ((LP.N,), or (B, LP.N) for a batch),
        or None when this law does not run as that kernel (laws without a reaching-law kernel, several
        joints, a non-linear model, a differentiator order other than 2)."""
        return None

    def _control(self, data: StepData) -> tuple[Vector, dict[str, Vector]]:
        """The law proper: the unsaturated command per joint, and named gains to report."""
        raise NotImplementedError

    def _after_saturation(self, data: StepData, raw: Vector, command: Vector) -> None:
        """Hook for anti-windup (the applied command is known now)."""
