"""The offline simulator: a fixed-period closed loop, like the nodes run it.

Each period k (t_k = k dt): the plant is measured (what ``/joint_states`` would carry),
the reference is sampled at t_k (the nodes evaluate it at the sample's stamp too), the
law steps, and the command is held over [t_k, t_k+1) (zero-order hold) while the plant
integrates with its own substeps. With ``delay_periods=1`` the command computed from
sample k is applied one period later, which is what the nodes do when a reply misses
its period.

A batch is the same loop with every signal a (B,) array: plant parameters, conditions,
law gains or model parameters vary across scenarios, and no Python loop runs over them.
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

from smc_control.laws.base import Law
from smc_control.scenario import DEFAULT_DT_S, make_law, make_plant, make_trajectory
from smc_control.sim_result import SimResult
from smc_plant_sim.plants.base import Plant
from smc_plant_sim.trajectory_base import Trajectory

__all__ = ["Scenario", "SimResult", "build", "reference_table", "run", "simulate"]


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
    from smc_control import closed_loop, kernels

    wall0 = time.perf_counter()
    ref = reference_table(trajectory, n, dt_s)
    c = constants(dt_s)
    x = plant.state_vector  # type: ignore[attr-defined]  # the plant's own state: the run moves it on
    st = law.kernel_state()  # type: ignore[attr-defined]
    batch = plant.batch
    lp = kernels.LP
    one, many = closed_loop.egr_loops(int(params[..., lp.REACH].flat[0]), int(params[..., lp.ORDER].flat[0]))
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
