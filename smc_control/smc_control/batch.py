"""Batches of scenarios as arrays: a grid over plant parameters, conditions, model
mismatch or gains. Axis names are scoped like ``smc sim --param``: ``plant.temperature_c``,
``plant.load_torque_nm``, ``law.k1``, ``config.lambda_per_s``, ``model.sigma1``...

A batch the compiled closed loop covers (the EGR valve with a reaching-law kernel, see
:func:`smc_control.simulator.simulate`) runs as one call of the batch loop of
:func:`smc_control.kernels.egr_loops`: a ``prange`` loop over the scenarios, spread over numba's
threads (``workers``), every scenario independent of the others, so the result does not depend on
the thread count. Other batches run
as one array loop over time with (B,) arrays. Work across processes or machines goes through the
campaign's executor, which calls :func:`run_batch` per chunk.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import replace
from typing import Any

import numba
import numpy as np

from smc_control.metrics import compute_metrics_batch
from smc_control.simulator import Scenario, SimResult, build, simulate
from smc_msgs_py.schema import ParameterError

__all__ = ["default_workers", "grid", "run_batch"]

_MAX_THREADS: int = numba.config.NUMBA_NUM_THREADS  # type: ignore[attr-defined]
SCOPED = {"plant": "plant_params", "law": "law_params", "model": "model_params", "trajectory": "trajectory_params"}


def grid(axes: Mapping[str, Sequence[float]]) -> dict[str, np.ndarray]:
    """The cartesian product of the axes, each flattened to a (B,) array."""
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
    """``base`` with every axis put in its scope as a (B,) array."""
    scoped: dict[str, dict[str, Any]] = {k: dict(getattr(base, a)) for k, a in SCOPED.items()}
    for name, arr in values.items():
        scope, dot, bare = name.partition(".")
        if not dot or scope not in SCOPED:
            raise ParameterError(f"batch axis {name!r}: expected SCOPE.NAME with SCOPE in {', '.join(SCOPED)}")
        scoped[scope][bare] = np.asarray(arr, dtype=float)
    changes: dict[str, Any] = {SCOPED[k]: v for k, v in scoped.items()}
    return replace(base, **changes)


def run_batch(base: Scenario, values: Mapping[str, np.ndarray], *,
              workers: int | None = None) -> tuple[SimResult, list[dict[str, Any]]]:
    """Simulate every scenario of ``values`` (name -> (B,) array) at once; return the batch
    result and each scenario's metrics (plus its axis values).

    ``workers``: threads of the compiled batch loop (default :func:`default_workers`); the
    result does not depend on it."""
    batch = _batch_size(values)
    if workers is not None and workers < 1:
        raise ParameterError(f"workers = {workers}: must be at least 1")
    sc = _scenario(base, values)
    plant, law, traj = build(sc, batch=batch)
    duration = sc.duration_s if sc.duration_s is not None else traj.duration_s
    with _threads(min(default_workers(batch) if workers is None else workers, _MAX_THREADS)):
        result = simulate(plant, law, traj, duration, sc.dt_s, sc.delay_periods, sc.latency_s, sc.pre_roll_s)
    metrics = compute_metrics_batch(result.t_s, result.reference, result.position, result.command, result.segments,
                                    result.joint_names)
    for b, m in enumerate(metrics):
        m["sim_s"] = result.sim_s
        m["wall_s"] = result.wall_s
        m["scenario"] = {name: float(np.asarray(arr)[b]) for name, arr in values.items()}
    return result, metrics
