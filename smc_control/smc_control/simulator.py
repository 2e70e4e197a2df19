"""The offline simulator: a fixed-period closed loop, like the nodes run it.

Each period k (t_k = k dt): the plant is measured (what ``/joint_states`` would carry),
the reference is sampled at t_k (the nodes evaluate it at the sample's stamp too), the
law steps, and the command is held over [t_k, t_k+1) (zero-order hold) while the plant
integrates with its own substeps. With ``delay_periods=1`` the command computed from
sample k is applied one period later, which is what the nodes do when a reply misses
its period.

A batch is the same loop with every signal a (B,) array: plant parameters, conditions,
law gains or model parameters vary across scenarios, and no Python loop runs over them.

The plants, trajectories and laws a scenario names are built here by name (:func:`make_plant`,
:func:`make_trajectory`, :func:`make_law`): the one factory the simulator, the commands and the ROS nodes share,
so an offline run and a run through the nodes use the very same core objects configured the same way.
Overrides are ``{name: value}`` mappings of typed values or strings (parsed by the field's type); unknown names
and values out of range raise :class:`~smc_msgs_py.schema.ParameterError` naming them.
"""

from __future__ import annotations

import gc
import itertools
import math
import mmap
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from smc_control.laws import LAWS, law_class
from smc_control.laws.base import ControllerConfig, Law, LawContext
from smc_control.sim_result import SimResult
from smc_msgs_py.schema import ParameterError, ParamSet, from_mapping
from smc_plant_sim.plant_schema import base_params, build_plant
from smc_plant_sim.plants.base import Plant
from smc_plant_sim.registry import PLANTS, TRAJECTORIES, make_trajectory, plant_class
from smc_plant_sim.trajectory_base import Trajectory

__all__ = ["DEFAULT_DT_S", "Scenario", "SimResult", "build", "law_defaults", "make_config", "make_law", "make_plant",
           "make_plant_params", "make_trajectory", "nominal_params", "plugins_of", "reference_table", "run",
           "simulate"]


# -- the objects a scenario names: plants, trajectories and laws by name ------------------------------------
DEFAULT_DT_S = 1.0e-3
PARAM_SET_KEY = "param_set"
NOMINAL_ATTR = "nominal_params"


def make_plant_params(plant_name: str, overrides: Mapping[str, Any] | None = None, *,
                      base: ParamSet | None = None) -> ParamSet:
    """A plant's parameter set: ``param_set=<name>`` picks a shipped set, the rest override it
    (or override ``base`` when no set is named; the class defaults without either)."""
    values = dict(overrides or {})
    if PARAM_SET_KEY in values:
        base = base_params(plant_name, str(values.pop(PARAM_SET_KEY)))
    return from_mapping(plant_class(plant_name).params_type, values, base=base)


def make_plant(name: str, overrides: Mapping[str, Any] | None = None, *, batch: int | None = None,
               seed: int = 0) -> Plant:
    """A plant by registry name with parameter overrides, built as the plant node builds it
    (:func:`smc_plant_sim.plant_schema.build_plant`).

    The plant carries its nominal parameter set as ``nominal_params``: the shipped set it
    starts from (``param_set``, or the class defaults), without the overrides. A law's model
    is built from it (:func:`make_law`), so the controller knows the nominal plant, never the
    simulated plant's conditions (temperature, load) or a deliberate mismatch.
    """
    values = dict(overrides or {})
    param_set = str(values.pop(PARAM_SET_KEY, ""))
    plant = build_plant(name, param_set, values, seed=seed, batch=batch)
    setattr(plant, NOMINAL_ATTR, base_params(name, param_set))  # Plant does not declare it (yet)
    return plant


def nominal_params(plant: Plant) -> ParamSet:
    """The nominal parameter set of ``plant`` (:func:`make_plant`'s ``nominal_params``); a plant built
    otherwise is its own nominal set."""
    nominal: ParamSet = getattr(plant, NOMINAL_ATTR, None) or plant.params
    return nominal


def make_config(plant: Plant, overrides: Mapping[str, Any] | None = None) -> ControllerConfig:
    """Shared controller settings; ``output_mode`` defaults to what the plant takes."""
    values = dict(getattr(plant, "controller_defaults", {}))
    values.update(overrides or {})
    values.setdefault("output_mode", plant.input_mode)
    return from_mapping(ControllerConfig, values)


def make_law(name: str, *, plant: Plant, config: ControllerConfig | Mapping[str, Any] | None = None,
             overrides: Mapping[str, Any] | None = None, dt_s: float = DEFAULT_DT_S,
             model_overrides: Mapping[str, Any] | None = None, batch: int | None = None) -> Law:
    """A law for ``plant``.

    The law's model is the plant's nominal parameter set (:func:`nominal_params`: the
    shipped set, without the simulated plant's temperature, load or other overrides);
    ``model_overrides`` (``model.NAME`` on the command line) change it, on top of that set.
    Output limits are the plant's input limits (converted when the law computes torque
    for a voltage plant: the controller converts through the motor model), tightened to
    ``[-output_limit, output_limit]`` when the configuration's ``output_limit`` > 0 (in the
    law's unit). The limits are in the law's context before
    the law is built: each law copies them into its kernel's parameters at construction.
    """
    cls = law_class(name)
    cfg = config if isinstance(config, ControllerConfig) else make_config(plant, config)
    model_params = make_plant_params(plant.name, model_overrides, base=nominal_params(plant))
    try:
        model = plant.nominal_model(input_mode=cfg.output_mode, params=model_params)  # type: ignore[arg-type]
    except NotImplementedError:
        model = None
    lo, hi = bounded_output_limits(law_output_limits(plant, cfg.output_mode), cfg.output_limit, cfg.output_mode)
    context = LawContext(n_joints=len(plant.controlled_joints), dt_s=dt_s, model=model, u_min=lo, u_max=hi,
                         config=cfg, joints=tuple(plant.controlled_joints))
    values = law_defaults(cls, cfg.surface)
    values.update(overrides or {})
    params = from_mapping(cls.params_type, values)
    law: Law = cls(params, context=context, batch=batch)
    return law


def plugins_of(plant: str, law: str, trajectory: str) -> dict[str, dict[str, str]]:
    """The plugins an experiment uses, by kind: ``{"plant": {"name", "package", "version"}, ...}`` (the
    built-ins left out): what a bag records of them."""
    out: dict[str, dict[str, str]] = {}
    for kind, table, name in (("plant", PLANTS, plant), ("law", LAWS, law), ("trajectory", TRAJECTORIES, trajectory)):
        entry = table.entries().get(name)
        if entry is not None and not entry.builtin:
            out[kind] = {"name": entry.name, "package": entry.package, "version": entry.version}
    return out


def law_defaults(cls: Any, surface: str) -> dict[str, Any]:
    """The gains a law starts from on ``surface`` where they differ from its ParamSet defaults."""
    return dict(getattr(cls, "surface_defaults", {}).get(surface, {}))


def bounded_output_limits(limits: tuple[float, float], output_limit: float, output_mode: str) -> tuple[float, float]:
    """``limits`` tightened to ``[-output_limit, output_limit]`` (0: unchanged); a bound beyond them is refused."""
    lo, hi = float(limits[0]), float(limits[1])
    limit = float(output_limit)
    supply = max(abs(lo), abs(hi))
    if not (math.isfinite(limit) and 0.0 <= limit <= supply):
        raise ParameterError(f"output_limit = {limit:g}: above the plant's own limit {supply:g} "
                             f"({output_mode}: the supply); accepted 0 to {supply:g}")
    if limit > 0.0:
        lo, hi = max(lo, -limit), min(hi, limit)
    return lo, hi


def law_output_limits(plant: Plant, output_mode: str) -> tuple[float, float]:
    """Limits of the law's command: the plant's input limits, or its torque capability."""
    if output_mode == plant.input_mode:
        return plant.input_limits
    torque_limits = getattr(plant, "torque_limits", None)
    if torque_limits is None:
        raise ParameterError(
            f"plant {plant.name} takes {plant.input_mode}; output_mode {output_mode!r} is not convertible"
        )
    lo, hi = torque_limits
    return float(lo), float(hi)


# -- the loop -------------------------------------------------------------------------------------------------


@dataclass
class Scenario:
    """Everything one run needs, by name (the same names as the CLI and the ROS parameters)."""

    plant: str = "egr"
    law: str = "super_twisting"
    trajectory: str = "egr_benchmark"
    duration_s: float | None = None
    dt_s: float = DEFAULT_DT_S
    plant_params: Mapping[str, Any] = field(default_factory=dict)
    law_params: Mapping[str, Any] = field(default_factory=dict)
    config: Mapping[str, Any] = field(default_factory=dict)
    trajectory_params: Mapping[str, Any] = field(default_factory=dict)
    model_params: Mapping[str, Any] = field(default_factory=dict)
    delay_periods: int = 0
    latency_s: float = 0.0
    seed: int = 0
    pre_roll_s: float = 0.0


def build(sc: Scenario, batch: int | None = None) -> tuple[Plant, Law, Trajectory]:
    """The core objects of a scenario (what the nodes build too)."""
    plant = make_plant(sc.plant, sc.plant_params, batch=batch, seed=sc.seed)
    traj = make_trajectory(sc.trajectory, sc.trajectory_params, n_joints=len(plant.controlled_joints))
    law = make_law(sc.law, plant=plant, config=sc.config, overrides=sc.law_params, dt_s=sc.dt_s,
                   model_overrides=sc.model_params or None, batch=batch)
    return plant, law, traj


def command_converter(plant: Plant, law: Law) -> Any:
    """Map the law's command to the plant's input unit (torque -> volts through the motor model)."""
    if law.context.output_mode == plant.input_mode:
        return None
    model = plant.nominal_model(input_mode=plant.input_mode)

    def convert(command: tuple[Any, ...], law: Law = law) -> tuple[Any, ...]:
        return tuple(model.torque_to_input(command, law.velocity_estimate()))

    return convert


TRACES = ("position", "velocity", "sliding", "command")
"""The per-scenario traces of a batch, in :class:`SimResult`'s layout (N, K, B)."""

class _ArrayRows:
    """A batch trace written row by row straight into an (N, K, B) array (allocated at the
    first row, when K is known): no list of N row tuples, no copy at the end."""

    def __init__(self, name: str, n: int, batch: int) -> None:
        self.name, self.n, self.batch = name, n, batch
        self.data: np.ndarray | None = None
        self.k = 0

    def append(self, row: tuple[Any, ...]) -> None:
        data = self.data
        if data is None:
            data = self.data = np.empty((self.n, len(row), self.batch))
        i = self.k
        for c, x in enumerate(row):
            data[i, c] = x
        self.k = i + 1

    def array(self) -> np.ndarray:
        assert self.data is not None and self.k == self.n
        return self.data


def simulate(plant: Plant, law: Law, trajectory: Trajectory, duration_s: float, dt_s: float = DEFAULT_DT_S,
             delay_periods: int = 0, latency_s: float = 0.0, pre_roll_s: float = 0.0) -> SimResult:
    """Run the closed loop for ``duration_s`` and return the time series.

    ``latency_s`` (0 <= latency < dt) models the transport of the nodes: the command
    computed from sample k takes effect ``latency_s`` after it, the previous command
    being held until then (what the plant node does when a command arrives mid-period).

    ``pre_roll_s`` models the nodes' start (``smc run --start-delay``, 1 s by default): for that long before
    t = 0 the loop runs on the trajectory's first value held, its derivatives 0 (what the controller node takes
    from a reference preview before its first sample), the plant's clock running; the records start at t = 0.
    ``smc run --lockstep --start-delay S`` and ``pre_roll_s = S`` are the same loop (tests/test_pre_roll.py).
    """
    if not dt_s > 0.0:
        raise ValueError(f"dt_s = {dt_s!r}: must be positive")
    if delay_periods not in (0, 1):
        raise ValueError(f"delay_periods = {delay_periods}: accepted 0 or 1")
    if not 0.0 <= latency_s < dt_s:
        raise ValueError(f"latency_s = {latency_s!r}: accepted 0 <= latency_s < dt_s ({dt_s})")
    if latency_s > 0.0 and delay_periods:
        raise ValueError("latency_s and delay_periods are alternatives: give one")
    if not (pre_roll_s >= 0.0 and math.isfinite(pre_roll_s)):
        raise ValueError(f"pre_roll_s = {pre_roll_s!r}: must be >= 0 s")
    n = round(duration_s / dt_s) + 1
    n_pre = round(pre_roll_s / dt_s)
    # The loop makes no reference cycles, yet allocates enough tuples for the cyclic collector to
    # rescan the growing records over and over (about 10 % of a single run): it is paused until
    # the records are converted and gone (they die with _simulate's frame, before it resumes).
    kernel = None if n_pre else _kernel_loop(plant, law, trajectory, latency_s)
    if kernel is not None:
        return _simulate_compiled(plant, law, trajectory, n, dt_s, delay_periods, *kernel)
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        return _simulate(plant, law, trajectory, n, dt_s, delay_periods, latency_s, n_pre)
    finally:
        if gc_was_enabled:
            gc.enable()


def _kernel_loop(plant: Plant, law: Law, trajectory: Trajectory, latency_s: float) -> tuple[Any, Any] | None:
    """(plant constants builder, law parameter vector) when the run is one of the compiled closed loop
    (:func:`smc_control.closed_loop.egr_loops`): an EGR valve whose sensor only quantizes (no noise, no
    delay: docs/sensor.md), a law with a reaching-law kernel in the plant's own input unit, one reference for
    every scenario, no latency.
    None: the run goes through the objects, period by period."""
    constants = getattr(plant, "constants", None)
    if constants is None or latency_s > 0.0 or getattr(plant, "_noisy", True):
        return None
    if law.context.output_mode != plant.input_mode or np.ndim(trajectory.sample(0.0)[0][0]) != 0:
        return None
    loop_params = getattr(law, "loop_params", None)
    p = None if loop_params is None else loop_params()
    return None if p is None else (constants, p)


_REFERENCES: dict[Any, np.ndarray] = {}


def reference_table(trajectory: Trajectory, n: int, dt_s: float) -> np.ndarray:
    """(N, 3): r, r', r'' of the first controlled joint at t_k = k dt (zero where the trajectory gives fewer
    derivatives); kept for the next run of the same trajectory (a few tables: they are what a benchmark or a
    batch of runs samples again and again)."""
    try:
        key: Any = (type(trajectory).__qualname__, trajectory.params, trajectory.n_joints, n, dt_s)
        hash(key)
    except TypeError:
        key = None
    table = _REFERENCES.get(key) if key is not None else None
    if table is None:
        table = np.ascontiguousarray(trajectory.sample_array(np.arange(n) * dt_s)[:, 0, :3])
        table.flags.writeable = False
        if key is not None:
            if len(_REFERENCES) >= 8:
                _REFERENCES.pop(next(iter(_REFERENCES)))
            _REFERENCES[key] = table
    return table


def _simulate_compiled(plant: Plant, law: Law, trajectory: Trajectory, n: int, dt_s: float, delay_periods: int,
                       constants: Any, params: np.ndarray) -> SimResult:
    """:func:`simulate` as one call of the compiled closed loop (a batch: the loop over scenarios in parallel)."""
    from smc_control import closed_loop

    wall0 = time.perf_counter()
    ref = reference_table(trajectory, n, dt_s)
    c = constants(dt_s)
    x = plant.state_vector  # type: ignore[attr-defined]  # the plant's own state: the run moves it on
    st = law.kernel_state()  # type: ignore[attr-defined]
    batch = plant.batch
    one, many = closed_loop.loops_for(plant, law, params)
    rows = 1 if batch is None else batch
    out = np.empty((1, n, 4)) if batch is None else _anonymous((batch, n, 4))
    # the loops take rows: one run is a batch of one (views of the plant's and the law's own vectors)
    x_r, c_r, st_r, p_r = (a if batch is not None else a[None] for a in (x, c, st, params))
    (one if batch is None else many)(x_r, c_r, st_r, p_r, ref, dt_s, delay_periods, out, np.zeros((rows, 2)))
    traces = out.transpose(1, 2, 0)  # (N, 4, B) as a view: no copy of the batch's traces
    if batch is None:
        pos, vel, cmd, sld = (traces[:, i, :] for i in range(4))
    else:
        pos, vel, cmd, sld = (traces[:, i:i + 1, :] for i in range(4))
    law.load_kernel_state(st)  # type: ignore[attr-defined]
    plant.t_s += (n - 1) * dt_s
    wall = time.perf_counter() - wall0
    return SimResult(
        t_s=np.arange(n) * dt_s, reference=ref[:, :1].copy(), position=pos, velocity=vel, command=cmd, sliding=sld,
        joint_names=tuple(plant.joint_names[j] for j in plant.controlled_joints),
        input_names=tuple(plant.input_names), command_unit=plant.input_mode, segments=trajectory.segments(),
        wall_s=wall, sim_s=(n - 1) * dt_s, batch=batch)


def _anonymous(shape: tuple[int, ...]) -> np.ndarray:
    """An uninitialised float array in anonymous memory (``mmap``), for a batch's traces: numpy asks the kernel
    for huge pages on large arrays, and where the kernel then compacts memory at the first touch of a page,
    filling 1.6 GB took 3.2 to 6.4 s here (load 4 to 8) against 0.7 s for this mapping."""
    count = int(np.prod(shape))
    return np.frombuffer(mmap.mmap(-1, max(1, count * 8)), dtype=float, count=count).reshape(shape)


def _simulate(plant: Plant, law: Law, trajectory: Trajectory, n: int, dt_s: float, delay_periods: int,
              latency_s: float, n_pre: int = 0) -> SimResult:
    """The body of :func:`simulate` (arguments checked, ``n`` samples after ``n_pre`` of pre-roll)."""
    ctrl = plant.controlled_joints
    convert = command_converter(plant, law)
    batch = plant.batch
    t_rec: list[float] = []
    # one run: lists of the rows the objects return (columns picked at the end); a batch: arrays
    traces: list[Any] = [[] for _ in TRACES] if batch is None else [_ArrayRows(name, n, batch)
                                                                   for name in TRACES]
    p_rec, v_rec, s_rec, u_rec = traces
    held = plant.safe_input()
    # bound methods: this loop is the offline hot path (tens of microseconds a period)
    measure, law_step, plant_step = plant.measure, law.step, plant.step
    t_add, p_add, v_add, s_add, u_add = (t_rec.append, p_rec.append, v_rec.append, s_rec.append, u_rec.append)
    last = n - 1
    wall0 = time.perf_counter()
    # the reference at every t_k = k dt in one call, as the rows the law takes (a tuple per joint of floats)
    table = trajectory.sample_array(np.arange(n) * dt_s)
    refs = [tuple(map(tuple, row)) for row in table.tolist()]
    if n_pre:
        first = tuple((r[0],) + (0.0,) * (len(r) - 1) for r in refs[0])  # held, as a preview before its start
        held = _loop(n_pre, n_pre, dt_s, delay_periods, latency_s, held, convert, measure,
                     (first,) * n_pre, law_step, plant_step, None, t0_s=-n_pre * dt_s)
    _loop(n, last, dt_s, delay_periods, latency_s, held, convert, measure, refs, law_step, plant_step,
          (t_add, p_add, v_add, s_add, u_add))
    wall = time.perf_counter() - wall0
    names = tuple(plant.joint_names[j] for j in ctrl)
    reference = np.ascontiguousarray(table[:, :, 0])
    return SimResult(
        t_s=np.asarray(t_rec), reference=reference,
        position=_pick(_columns(p_rec, batch), ctrl), velocity=_pick(_columns(v_rec, batch), ctrl),
        command=_columns(u_rec, batch), sliding=_columns(s_rec, batch), joint_names=names,
        input_names=tuple(plant.input_names), command_unit=plant.input_mode,
        segments=trajectory.segments(), wall_s=wall, sim_s=(n - 1) * dt_s, batch=plant.batch,
    )


def _pick(trace: np.ndarray, joints: tuple[int, ...]) -> np.ndarray:
    """The controlled joints' columns (the array itself, not a copy, when that is all of them)."""
    if tuple(joints) == tuple(range(trace.shape[1])):
        return trace
    return trace[:, list(joints)]


def _loop(n: int, last: int, dt_s: float, delay_periods: int, latency_s: float, held: Any, convert: Any,
          measure: Any, refs: Any, law_step: Any, plant_step: Any, adders: tuple[Any, ...] | None,
          t0_s: float = 0.0) -> Any:
    """The periods of :func:`simulate` (its hot path: locals only): ``n`` samples from ``t0_s``, the plant stepped
    after each but the ``last``, the law given ``refs[k]``; recorded by ``adders`` (None: not recorded, the
    pre-roll). Returns the command held at the end."""
    t_add, p_add, v_add, s_add, u_add = adders if adders is not None else (lambda row: None,) * 5
    for k in range(n):
        t = t0_s + k * dt_s
        m = measure()
        out = law_step(t, m.position, refs[k], dt_s)
        cmd = out.command if convert is None else convert(out.command)
        applied = held if delay_periods else cmd
        # rows are kept as the tuples the objects return; columns are picked once at the end
        t_add(t)
        p_add(m.position)
        v_add(m.velocity)
        s_add(out.sliding)
        u_add(applied)
        if k < last:
            if latency_s > 0.0:
                plant_step(held, latency_s)
                plant_step(applied, dt_s - latency_s)
            else:
                plant_step(applied, dt_s)
        held = cmd
    return held


def _columns(rows: Any, batch: int | None) -> np.ndarray:
    """A trace as an (N, K[, B]) array: rows of floats (one run), or :class:`_ArrayRows`."""
    if batch is None:
        return np.fromiter(itertools.chain.from_iterable(rows), dtype=float).reshape(len(rows), -1)
    return rows.array()


def run(sc: Scenario, batch: int | None = None) -> SimResult:
    """Build and simulate a scenario (``duration_s`` defaults to the trajectory's own)."""
    plant, law, traj = build(sc, batch=batch)
    duration = sc.duration_s if sc.duration_s is not None else traj.duration_s
    return simulate(plant, law, traj, duration, sc.dt_s, sc.delay_periods, sc.latency_s, sc.pre_roll_s)
