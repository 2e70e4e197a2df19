"""Batches of scenarios as arrays: a grid over plant parameters, conditions, model
mismatch or gains. Axes are named as the nodes name the parameters (:mod:`smc_control.parameters`):
``plant.temperature_c``, ``plant.load_torque_nm``, ``controller.super_twisting.k1``,
``controller.model.resistance_20c_ohm``...

A batch the compiled closed loop covers (the EGR valve with a reaching-law kernel, see
:func:`smc_control.simulator.simulate`) runs as one call of the batch loop of
:func:`smc_control.closed_loop.egr_loops`: a ``prange`` loop over the scenarios, spread over numba's
threads (``workers``), every scenario independent of the others, so the result does not depend on
the thread count. Other batches run
as one array loop over time with (B,) arrays. Work across processes or machines goes through the
campaign's executor, which calls :func:`run_batch` per chunk.
"""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import Any

import numba
import numpy as np

from smc_control.limits import check_limit
from smc_control.metrics import compute_metrics_batch
from smc_control.simulator import Scenario, SimResult, build, simulate
from smc_msgs_py.schema import ParameterError

__all__ = ["check_batch_memory", "default_workers", "grid", "grid_size", "run_batch", "trace_bytes"]

_MAX_THREADS: int = numba.config.NUMBA_NUM_THREADS  # type: ignore[attr-defined]


def grid_size(axes: Mapping[str, Sequence[float]]) -> int:
    """The number of scenarios of the cartesian product of the axes (nothing allocated)."""
    return math.prod(len(v) for v in axes.values())


def grid(axes: Mapping[str, Sequence[float]], what: str = "grid") -> dict[str, np.ndarray]:
    """The cartesian product of the axes, each flattened to a (B,) array; refused (ParameterError) before anything
    is built when it has more scenarios than ``SMC_MAX_GRID`` (``what`` names it in the message)."""
    check_limit("SMC_MAX_GRID", grid_size(axes), what)
    names = list(axes)
    combos = list(itertools.product(*(list(axes[n]) for n in names)))
    return {n: np.array([c[i] for c in combos], dtype=float) for i, n in enumerate(names)}


def default_workers(batch: int) -> int:
    """Threads for a batch: one per available core (numba's own count), never more than scenarios."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(cores, _MAX_THREADS, batch))


@contextmanager
def _threads(n: int) -> Iterator[None]:
    before = numba.get_num_threads()
    numba.set_num_threads(n)
    try:
        yield
    finally:
        numba.set_num_threads(before)


def _batch_size(values: Mapping[str, np.ndarray]) -> int:
    sizes = {np.asarray(v).shape for v in values.values()}
    if len(sizes) != 1 or len(next(iter(sizes))) != 1:
        raise ParameterError(f"batch axes must be (B,) arrays of one length; got shapes {sorted(sizes)}")
    return int(next(iter(sizes))[0])


def _scenario(base: Scenario, values: Mapping[str, np.ndarray]) -> Scenario:
    """``base`` with every axis in its place as a (B,) array."""
    from smc_control.parameters import with_values

    return with_values(base, {name: np.asarray(arr, dtype=float) for name, arr in values.items()}, "batch axis")


def _trace_bytes(plant: Any, n_samples: int, batch: int) -> int:
    """Bytes of a batch's traces: position, velocity and sliding per controlled joint, command per input."""
    signals = 3 * len(plant.controlled_joints) + len(plant.input_names)
    return 8 * n_samples * signals * batch


def _samples(sc: Scenario, duration_s: float) -> int:
    return round(duration_s / sc.dt_s) + 1


def trace_bytes(base: Scenario, batch: int) -> int:
    """The bytes the traces of a batch of ``batch`` scenarios of ``base`` will take (samples x signals x
    scenarios x 8), estimated from one unbatched build (nothing of the batch's size is allocated)."""
    plant, _, traj = build(base)
    duration = base.duration_s if base.duration_s is not None else traj.duration_s
    return _trace_bytes(plant, _samples(base, duration), batch)


def check_batch_memory(base: Scenario, batch: int, what: str) -> None:
    """ParameterError when a batch of ``batch`` scenarios of ``base`` would hold more traces than
    ``SMC_MAX_BATCH_BYTES``."""
    check_limit("SMC_MAX_BATCH_BYTES", trace_bytes(base, batch), f"{what} ({batch} scenarios)")


def run_batch(base: Scenario, values: Mapping[str, np.ndarray], *,
              workers: int | None = None) -> tuple[SimResult, list[dict[str, Any]]]:
    """Simulate every scenario of ``values`` (name -> (B,) array) at once; return the batch
    result and each scenario's metrics (plus its axis values).

    ``workers``: threads of the compiled batch loop (default :func:`default_workers`); the
    result does not depend on it.

    Refused (ParameterError) before the traces are allocated: a batch whose traces would take more than
    ``SMC_MAX_BATCH_BYTES`` (:mod:`smc_control.limits`)."""
    batch = _batch_size(values)
    if workers is not None and workers < 1:
        raise ParameterError(f"workers = {workers}: must be at least 1")
    sc = _scenario(base, values)
    plant, law, traj = build(sc, batch=batch)
    duration = sc.duration_s if sc.duration_s is not None else traj.duration_s
    check_limit("SMC_MAX_BATCH_BYTES", _trace_bytes(plant, _samples(sc, duration), batch),
                f"run_batch ({batch} scenarios)")
    with _threads(min(default_workers(batch) if workers is None else workers, _MAX_THREADS)):
        result = simulate(plant, law, traj, duration, sc.dt_s, sc.delay_periods, sc.latency_s, sc.pre_roll_s)
    metrics = compute_metrics_batch(result.t_s, result.reference, result.position, result.command, result.segments,
                                    result.joint_names)
    for b, m in enumerate(metrics):
        m["sim_s"] = result.sim_s
        m["wall_s"] = result.wall_s
        m["scenario"] = {name: float(np.asarray(arr)[b]) for name, arr in values.items()}
    return result, metrics
