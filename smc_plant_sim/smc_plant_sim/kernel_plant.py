"""A plant written as numba kernels: the contract a plant plugin fulfils (docs/extending.md).

A plant plugin is a subclass of :class:`KernelPlant` registered in the entry-point group ``smc.plants``
(:mod:`smc_plant_sim.registry`). It gives, as class attributes:

* ``name`` (its entry point's name), ``params_type`` (a :class:`~smc_msgs_py.schema.ParamSet`: every field with
  its unit, doc and closed range) and ``param_sets`` (named sets; ``param_set`` picks one, the class defaults
  without);
* ``joint_names`` (the first joint is the controlled one), ``inputs`` (the input's name) and ``input_unit``
  (``"voltage"``, V, or ``"torque"``, N m);
* ``state_names`` (the state vector), ``velocity_index`` and ``effort_index`` (what ``/joint_states`` carries as
  the joint's velocity and effort), ``CONDITIONS`` (fields the plant node changes while running);
* the kernels, numba functions that create no arrays: ``kernel_step(x, u, c)`` one period with the input ``u``
  held, on the state ``x`` in place (clamping ``u`` itself), and ``kernel_measure(x, c) -> float`` the controlled
  joint's measured position;
* optionally ``controller_defaults`` (controller settings that suit the plant) and ``operating_ranges`` (the
  ``--vary`` of ``smc tune`` when none is given);
* and the methods ``constant_columns(dt_s) -> {column: value}`` (the kernels' constants vector of ``n_constants``
  columns for a period), ``initial_state() -> tuple`` (at reset), ``input_limit() -> float`` (the bound of
  ``|u|``) and ``linear_model(params) -> (w_n^2, d, c, g)``, the nominal model ``q'' = -w_n^2 q - d dq - c + g u``
  a law compensates (from any parameter set: a law's model may differ from the simulated plant).

The plant object, the plant node and the offline simulator's compiled closed loop
(:func:`smc_control.closed_loop.kernel_loops`) all call the same two kernels. A batch is one row of state and of
constants per scenario, every float parameter a (B,) array, as for the built-ins.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from smc_msgs_py.schema import ParameterError, ParamSet, fields_of, replace
from smc_plant_sim.kernels.common import compose, source_hash
from smc_plant_sim.plants.base import InputMode, LinearModel, Measurement, Plant, Vector

if TYPE_CHECKING:
    from smc_plant_sim.registry import Entry

__all__ = ["KernelPlant", "check_class", "check_plant_class", "check_schema", "compile_problem", "is_kernel"]

UNIT_SYMBOLS = frozenset({"1", "rad", "deg", "s", "m", "kg", "g", "N", "V", "A", "ohm", "H", "Wb", "T", "W", "J",
                          "K", "degC", "Hz", "%", "cmd", "counts", "rev"})
"""The symbols a plugin's units are written in (SI, with ``cmd`` for a command's own unit)."""
_UNIT_TOKEN = re.compile(r"[A-Za-z%]+|\d+(\.\d+)?|[ */^()\-.]")


def unit_problem(unit: str) -> str:
    """Why ``unit`` is not a unit expression of :data:`UNIT_SYMBOLS` (``N m/rad``, ``rad/s^2``), or ''."""
    pos = 0
    for match in _UNIT_TOKEN.finditer(unit):
        if match.start() != pos:
            break
        pos = match.end()
        word = match.group()
        if (word[0].isalpha() or word == "%") and word not in UNIT_SYMBOLS:
            return f"unit {unit!r}: {word!r} is not a unit symbol; accepted: {' '.join(sorted(UNIT_SYMBOLS))}"
    if pos != len(unit):
        return f"unit {unit!r} cannot be read (write it as N m/rad, rad/s^2, ...)"
    return ""


_ROWS: dict[Any, Any] = {}


def _step_rows(x: np.ndarray, u: np.ndarray, c: np.ndarray) -> None:
    """A plugin's ``kernel_step`` (``STEP``) on every row of a batch (composed per plant class)."""
    for b in range(x.shape[0]):
        STEP(x[b], u[b], c[b])  # type: ignore[name-defined]  # noqa: F821 (a global of the composition)


class KernelPlant(Plant):
    """A plant of one controlled joint whose step and measurement are numba kernels (module docstring)."""

    param_sets: ClassVar[Mapping[str, ParamSet]] = {}
    input_unit: ClassVar[str] = "voltage"
    inputs: ClassVar[tuple[str, ...]] = ("input",)
    state_names: ClassVar[tuple[str, ...]] = ()
    velocity_index: ClassVar[int] = 1
    effort_index: ClassVar[int] = 1
    n_constants: ClassVar[int] = 0
    controlled_joints: ClassVar[tuple[int, ...]] = (0,)
    CONDITIONS: ClassVar[tuple[str, ...]] = ()
    kernel_step: ClassVar[Any]
    kernel_measure: ClassVar[Any]

    def __init__(self, params: ParamSet | None = None, *, batch: int | None = None, seed: int = 0) -> None:
        p = params if params is not None else self.params_type()
        if not isinstance(p, self.params_type):
            raise ParameterError(f"{self.name}: takes {self.params_type.__name__}, not {type(p).__name__}")
        self._noisy = False  # the compiled closed loop reads the kernel's own measurement
        self._dt = -1.0
        self._c = np.zeros(0)
        super().__init__(p, batch=batch, seed=seed)

    # -- what a plugin implements ----------------------------------------------------------------------------
    def constant_columns(self, dt_s: float) -> Mapping[int, Any]:
        raise NotImplementedError

    def initial_state(self) -> tuple[Any, ...]:
        return (0.0,) * len(self.state_names)

    def input_limit(self) -> Any:
        raise NotImplementedError

    def linear_model(self, params: ParamSet) -> tuple[Any, Any, Any, Any]:
        raise NotImplementedError

    # -- the Plant interface -----------------------------------------------------------------------------------
    def constants(self, dt_s: float) -> np.ndarray:
        """The constants vector for a period ``dt_s``: (n_constants,), or (B, n_constants) for a batch."""
        shape = () if self.batch is None else (self.batch,)
        c = np.zeros((*shape, self.n_constants))
        for i, value in self.constant_columns(dt_s).items():
            c[..., i] = np.broadcast_to(np.asarray(value, dtype=float), shape)
        return c

    @property
    def input_mode(self) -> InputMode:
        return self.input_unit  # type: ignore[return-value]

    @property
    def input_names(self) -> tuple[str, ...]:
        return self.inputs

    @property
    def input_limits(self) -> tuple[float, float]:
        limit = float(np.min(self.input_limit()))
        return -limit, limit

    def reset(self, state: Vector | None = None, t_s: float = 0.0) -> None:
        values = self.initial_state() if state is None else tuple(state)
        if len(values) != len(self.state_names):
            raise ValueError(f"{self.name}: the state has {len(self.state_names)} components "
                             f"({', '.join(self.state_names)}), got {len(values)}")
        shape = () if self.batch is None else (self.batch,)
        self._x = np.zeros((*shape, len(self.state_names)))
        for i, value in enumerate(values):
            self._x[..., i] = np.broadcast_to(np.asarray(value, dtype=float), shape)
        self.t_s = float(t_s)

    @property
    def state(self) -> Vector:
        x = self._x
        return tuple(float(v) for v in x) if self.batch is None else tuple(x[:, i].copy() for i in range(x.shape[1]))

    @property
    def state_vector(self) -> np.ndarray:
        """The kernels' state ((n,), or (B, n) for a batch): the array itself."""
        return self._x

    def step(self, u: Vector, dt_s: float) -> None:
        if not dt_s > 0.0 or not math.isfinite(dt_s):
            raise ValueError(f"dt_s = {dt_s!r}: the step must be positive and finite")
        if dt_s != self._dt:
            self._c = self.constants(dt_s)
            self._dt = dt_s
        if self.batch is None:
            raw = float(u[0])
            if not math.isfinite(raw):
                raise ValueError(f"{self.name}.step: non-finite input {raw!r}")
            type(self).kernel_step(self._x, raw, self._c)
        else:
            arr = np.ascontiguousarray(np.broadcast_to(np.asarray(u[0], dtype=float), (self.batch,)))
            if not np.isfinite(arr).all():
                raise ValueError(f"{self.name}.step: non-finite input")
            self.step_rows()(self._x, arr, self._c)
        self.t_s += dt_s

    @classmethod
    def step_rows(cls) -> Any:
        """``kernel_step`` over the rows of a batch, compiled once per plant class."""
        rows = _ROWS.get(cls)
        if rows is None:
            rows = _ROWS[cls] = compose(_step_rows, {"STEP": cls.kernel_step},
                                        f"{cls.name}_{source_hash(cls.kernel_step)}")
        return rows

    def measure(self) -> Measurement:
        c = self._c if self._dt > 0.0 else self.constants(1.0e-3)
        measure = type(self).kernel_measure
        x, v, f = self._x, self.velocity_index, self.effort_index
        if self.batch is None:
            return Measurement(self.t_s, (float(measure(x, c)),), (float(x[v]),), (float(x[f]),))
        q = np.array([measure(x[b], c[b]) for b in range(self.batch)])
        return Measurement(self.t_s, (q,), (x[:, v].copy(),), (x[:, f].copy(),))

    def nominal_model(self, input_mode: InputMode | None = None, params: ParamSet | None = None) -> LinearModel:
        if input_mode is not None and input_mode != self.input_unit:
            raise ParameterError(f"{self.name}: the input is a {self.input_unit}; input_mode {input_mode!r} is not "
                                 "available")
        p = params if params is not None else self.params
        if not isinstance(p, self.params_type):
            raise ParameterError(f"{self.name}: the nominal model takes {self.params_type.__name__}, not "
                                 f"{type(p).__name__}")
        return LinearModel(self.linear_model(p), self.input_mode)

    def set_condition(self, name: str, value: float) -> None:
        if name not in self.CONDITIONS:
            raise KeyError(f"{self.name}: no run-time condition {name!r}; accepted: {', '.join(self.CONDITIONS)}")
        self.params = replace(self.params, **{name: value})
        self._dt = -1.0  # the constants are built again at the next step


# -- the checks a plugin passes when it is loaded ---------------------------------------------------------------
def check_schema(entry: Entry, params_type: Any) -> None:
    """A plugin's parameter set: a ParamSet whose numeric fields have a readable unit and a closed range holding
    the default (ParameterError naming the field)."""
    if not (isinstance(params_type, type) and issubclass(params_type, ParamSet)):
        raise ParameterError(f"{entry.describe()}: params_type is not a smc_msgs_py.schema.ParamSet subclass")
    for spec in fields_of(params_type):
        where = f"{entry.describe()}: parameter {spec.name}"
        problem = unit_problem(spec.unit) if spec.unit else ""
        if problem:
            raise ParameterError(f"{where}: {problem}")
        if spec.kind in (float, int) and spec.choices is None:
            if spec.lo is None or spec.hi is None:
                raise ParameterError(f"{where}: a number needs its range (param(..., lo=, hi=))")
            if not (math.isfinite(spec.lo) and math.isfinite(spec.hi) and spec.lo < spec.hi):
                raise ParameterError(f"{where}: range [{spec.lo}, {spec.hi}] is not a closed range lo < hi")
    try:
        params_type()
    except ParameterError as err:
        raise ParameterError(f"{entry.describe()}: its defaults are refused: {err}") from None


def compile_problem(what: str, err: BaseException) -> str:
    """One line from a numba error: ``what`` and the first line of the message that says something."""
    lines = [ln.strip() for ln in str(err).splitlines()]
    skip = ("Failed in", "During:", "File ", "^", "- Resolution failure", "- argument")
    useful = [ln for ln in lines if ln and not ln.startswith(skip) and not set(ln) <= set("^-> ")]
    detail = useful[0] if useful else type(err).__name__
    return f"{what} is not numba-compilable: {detail.rstrip('.:')}"


def is_kernel(fn: Any) -> bool:
    """Whether ``fn`` is a numba kernel (any function under ``NUMBA_DISABLE_JIT=1``, when numba compiles nothing)."""
    import numba

    return callable(fn) and (bool(getattr(numba.config, "DISABLE_JIT", False)) or hasattr(fn, "py_func"))


def check_class(entry: Entry, cls: Any, base: type) -> None:
    """What every plugin class passes: a subclass of ``base``, named as its entry point, a readable schema."""
    who = entry.describe()
    if not (isinstance(cls, type) and issubclass(cls, base)):
        raise ParameterError(f"{who}: {entry.value} is not a subclass of {base.__module__}.{base.__qualname__}")
    if getattr(cls, "name", None) != entry.name:
        raise ParameterError(f"{who}: the class's name {getattr(cls, 'name', None)!r} is not its entry point's")
    check_schema(entry, getattr(cls, "params_type", None))


def check_plant_class(entry: Entry, cls: Any) -> None:
    """A plant plugin against the contract (module docstring), its kernels compiled and called once on its
    defaults: ParameterError in one line naming the plugin and what is wrong."""
    who = entry.describe()
    check_class(entry, cls, KernelPlant)
    if cls.input_unit not in ("voltage", "torque"):
        raise ParameterError(f"{who}: input_unit {cls.input_unit!r}; accepted: voltage, torque")
    n = len(cls.state_names)
    if not (0 <= cls.velocity_index < n and 0 <= cls.effort_index < n and cls.n_constants >= 1):
        raise ParameterError(f"{who}: state_names, velocity_index, effort_index or n_constants do not fit together")
    for attr in ("kernel_step", "kernel_measure"):
        if not is_kernel(getattr(cls, attr, None)):
            raise ParameterError(f"{who}: {attr} is not a numba kernel (decorate it with numba's @njit)")
    try:
        plant = cls()
        c = plant.constants(1.0e-3)
        x = plant.state_vector
    except ParameterError as err:
        raise ParameterError(f"{who}: {err}") from None
    except Exception as err:
        raise ParameterError(f"{who}: its defaults fail: {type(err).__name__}: {err}") from None
    q: Any = None
    for attr in ("kernel_step", "kernel_measure"):
        try:
            if attr == "kernel_step":
                cls.kernel_step(x, 0.0, c)
            else:
                q = cls.kernel_measure(x, c)
        except Exception as err:
            if type(err).__module__.startswith("numba"):
                raise ParameterError(f"{who}: {compile_problem(attr, err)}") from None
            raise ParameterError(f"{who}: {attr} fails on the defaults: {type(err).__name__}: {err}") from None
    if x.shape != (n,) or not np.isfinite(x).all() or not isinstance(q, float) or not math.isfinite(q):
        raise ParameterError(f"{who}: a step from the initial state with zero input gives state {x!r} and "
                             f"measurement {q!r}; expected {n} finite values and a finite float")
