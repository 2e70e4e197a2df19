"""What every plant offers: the interface the simulator, the laws and the nodes use.

Conventions (SI units throughout):

* A *vector* is a tuple with one component per joint or per input. A component is a
  Python ``float`` for one scenario, or a ``numpy`` array of shape ``(B,)`` for a batch
  (each plant steps through its compiled kernel, a batch row by row).
* ``step(u, dt_s)`` holds the input ``u`` constant over ``dt_s`` (zero-order hold)
  and integrates with the plant's own substeps.
* ``measure()`` returns what a sensor sees (encoder quantization and noise applied
  where the parameter set asks for them); ``state`` is the true state.
* ``nominal_model(input_mode)`` returns the model a model-based law may use. It is
  built from a parameter set, so a law can be given parameters that differ from the
  simulated plant (``plant.nominal_model(params=other)``).
"""

from __future__ import annotations

import abc
from typing import Any, ClassVar, Literal, NamedTuple

import numpy as np

from smc_msgs_py.schema import ParamSet

__all__ = ["InputMode", "LinearModel", "Measurement", "NominalModel", "Plant", "Vector"]

InputMode = Literal["voltage", "torque"]
Vector = tuple[Any, ...]


class Measurement(NamedTuple):
    """One sample of the joints: what ``/joint_states`` carries (immutable; a named tuple
    because one is built every period: about 0.2 us against 0.8 us for a frozen dataclass).

    position (rad), velocity (rad/s), effort (N m, the applied motor torque at the
    joint), one component per joint.
    """

    t_s: float
    position: Vector
    velocity: Vector
    effort: Vector


class NominalModel(abc.ABC):
    """The model a law uses: per controlled joint j, q_j'' = f_j(q, dq) + (G(q) u)_j.

    ``q``/``dq`` are the controlled joints' positions and velocities. For plants whose
    controlled output has relative degree 2 (EGR, spherical motor) this is exact up
    to the disturbance; plants with higher relative degree (SEA) expose their own
    coefficients on top and raise :class:`NotImplementedError` here.
    """

    input_mode: InputMode
    n_joints: int

    @abc.abstractmethod
    def drift(self, q: Vector, dq: Vector) -> Vector:
        """f(q, dq): the joints' acceleration with zero input (rad/s^2)."""

    @abc.abstractmethod
    def input_for_accel(self, q: Vector, dq: Vector, accel: Vector) -> Vector:
        """u such that G(q) u = accel (the inverse of the input gain)."""

    def gain_bounds(self) -> tuple[float, float]:
        """(Km, KM): bounds of the scalar input gain g over the parameter ranges."""
        raise NotImplementedError

    def torque_to_input(self, torque: Vector, dq: Vector) -> Vector:
        """Convert a joint torque (N m) into this model's input (identity for torque)."""
        return torque


class LinearModel(NominalModel):
    """The nominal model ``q'' = -w_n^2 q - d dq - c + g u`` of one joint: what the compiled laws compensate (the EGR
    valve's, a plugin plant's ``linear_model``)."""

    n_joints = 1

    def __init__(self, coefficients: tuple[Any, Any, Any, Any], input_mode: InputMode) -> None:
        self.w_n2, self.damping_per_s, self.offset, self.gain = coefficients
        self.input_mode = input_mode

    def linear_coefficients(self) -> tuple[Any, Any, Any, Any]:
        """(w_n^2, d, c, g): what the compiled laws compensate."""
        return self.w_n2, self.damping_per_s, self.offset, self.gain

    def drift(self, q: Vector, dq: Vector) -> Vector:
        return (-self.w_n2 * q[0] - self.damping_per_s * dq[0] - self.offset,)

    def input_for_accel(self, q: Vector, dq: Vector, accel: Vector) -> Vector:
        return (accel[0] / self.gain,)

    def gain_bounds(self) -> tuple[float, float]:
        g = np.asarray(self.gain, dtype=float)
        return float(g.min()), float(g.max())


class Plant(abc.ABC):
    """A simulated plant. Subclasses set the class attributes and implement the rest."""

    name: ClassVar[str]
    params_type: ClassVar[type[ParamSet]]
    joint_names: ClassVar[tuple[str, ...]]
    controlled_joints: ClassVar[tuple[int, ...]]
    """Indices (into ``joint_names``) of the joints that follow a reference."""
    controller_defaults: ClassVar[dict[str, Any]] = {}
    """Controller settings that suit this plant better than the generic defaults (for
    example the differentiator constant L, a bound of the third derivative of position,
    which depends on how hard the plant can accelerate). Used by the controller node and
    the offline simulator alike."""

    def __init__(self, params: ParamSet | None = None, *, batch: int | None = None, seed: int = 0) -> None:
        self.params = params if params is not None else self.params_type()
        if batch is not None and batch < 1:
            raise ValueError(f"batch = {batch}: must be at least 1")
        self.batch = batch
        self.seed = seed
        self.t_s = 0.0
        self.reset()

    # -- what the plant expects -------------------------------------------------
    @property
    @abc.abstractmethod
    def input_mode(self) -> InputMode:
        """'voltage' or 'torque': the unit of ``u``."""

    @property
    @abc.abstractmethod
    def input_names(self) -> tuple[str, ...]:
        """One name per input component."""

    @property
    @abc.abstractmethod
    def input_limits(self) -> tuple[float, float]:
        """(lo, hi) of every input component, in the input's unit (supply, torque limit)."""

    def safe_input(self) -> Vector:
        """The fail-safe input, applied by the watchdog (zero by default)."""
        return tuple(0.0 if self.batch is None else np.zeros(self.batch) for _ in self.input_names)

    # -- state ----------------------------------------------------------------
    @abc.abstractmethod
    def reset(self, state: Vector | None = None, t_s: float = 0.0) -> None:
        """Back to the initial (or a given) state at time ``t_s``."""

    @property
    @abc.abstractmethod
    def state(self) -> Vector:
        """The true state (components documented by the subclass)."""

    @abc.abstractmethod
    def step(self, u: Vector, dt_s: float) -> None:
        """Advance ``dt_s`` with ``u`` held (clamped to ``input_limits``)."""

    @abc.abstractmethod
    def measure(self) -> Measurement:
        """The sensor view of the current state."""

    @abc.abstractmethod
    def nominal_model(self, input_mode: InputMode | None = None, params: ParamSet | None = None) -> NominalModel:
        """The model a law may use (by default from this plant's own parameters)."""

    def set_condition(self, name: str, value: float) -> None:
        """Change an operating condition at run time (temperature_c, load_torque_nm, ...)."""
        raise KeyError(f"{self.name}: no run-time condition {name!r}")


class SubstepConstants:
    """The kernel constants of a plant whose only period-dependent constant is its substep length: ``constants``
    builds them all, :meth:`_retime` keeps them for the period of the coming step."""

    _c: np.ndarray
    _dt_cached: float
    params: Any
    batch: int | None

    def constants(self, dt_s: float) -> np.ndarray:
        raise NotImplementedError

    def _retime(self, dt_s: float, h_index: int) -> None:
        """Constants for a step of ``dt_s``: all of them at the first step and for a batch; for one plant at a new
        period (the nodes step by the time between events) only the substep length, column ``h_index``."""
        if dt_s == self._dt_cached:
            return
        if self._dt_cached < 0.0 or self.batch is not None:
            self._c = self.constants(dt_s)
        else:
            self._c[h_index] = dt_s / self.params.substeps
        self._dt_cached = dt_s
