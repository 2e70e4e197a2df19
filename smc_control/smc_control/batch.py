"""Batches of scenarios as arrays: a grid over plant parameters, conditions, model
mismatch or gains, simulated in one loop over time with (B,) arrays (no Python loop over
scenarios). Axis names are scoped like ``smc sim --param``: ``plant.temperature_c``,
``plant.load_torque_nm``, ``law.k1``, ``config.lambda_per_s``, ``model.sigma1``...

A large batch is cut into contiguous shards, one process per core (``workers``): each
shard is the same array loop on its slice of the grid, writing its traces into memory
shared with the caller, so the result is the one of a single process, number for number
(every scenario of a batch is independent of the others). A batch that draws measurement
noise stays in one process (the draws of one random stream over the whole batch would
differ from per-shard streams), as does a batch over trajectory parameters, and one started
from a process that runs other Python threads (shards are forked) or on a system without
``fork``.
"""

from __future__ import annotations

import itertools
import multiprocessing
import os
import threading
import time
import traceback
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from smc_control.laws.base import Law
from smc_control.metrics import compute_metrics_batch
from smc_control.simulator import Scenario, SimResult, anonymous_array, build, simulate
from smc_msgs_py.schema import ParameterError
from smc_plant_sim.plants.base import Plant

__all__ = ["MIN_SHARD", "default_workers", "grid", "run_batch"]

SCOPED = {"plant": "plant_params", "law": "law_params", "model": "model_params", "trajectory": "trajectory_params"}
MIN_SHARD = 128
"""Scenarios per process below which another process costs more than it saves (a process
start and the per-period numpy call overhead, about 150 us, are paid once per shard)."""


def grid(axes: Mapping[str, Sequence[float]]) -> dict[str, np.ndarray]:
    """The cartesian product of the axes, each flattened to a (B,) array."""
    names = list(axes)
    combos = list(itertools.product(*(list(axes[n]) for n in names)))
    return {n: np.array([c[i] for c in combos], dtype=float) for i, n in enumerate(names)}


def default_workers(batch: int) -> int:
    """One process per available core, each with at least :data:`MIN_SHARD` scenarios."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(cores, batch // MIN_SHARD))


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

    ``workers``: processes to spread the batch over (default :func:`default_workers`);
    the result does not depend on it."""
    batch = _batch_size(values)
    if workers is not None and workers < 1:
        raise ParameterError(f"workers = {workers}: must be at least 1")
    sc = _scenario(base, values)
    n_workers = min(default_workers(batch) if workers is None else workers, batch)
    plant, law, traj = build(sc, batch=batch)
    duration = sc.duration_s if sc.duration_s is not None else traj.duration_s
    noisy = bool(np.any(np.asarray(getattr(plant.params, "noise_std_rad", 0.0)) > 0.0))
    per_scenario_reference = any(k.startswith("trajectory.") for k in values)
    # forking a process that runs other Python threads (an executor, a GUI) can deadlock the child
    fork = "fork" in multiprocessing.get_all_start_methods() and threading.active_count() == 1
    if n_workers > 1 and fork and not noisy and not per_scenario_reference:
        result, metrics = _run_sharded(sc, values, plant, law, n_workers, duration)
    else:
        result = simulate(plant, law, traj, duration, sc.dt_s, sc.delay_periods, sc.latency_s)
        metrics = _metrics(result)
    for b, m in enumerate(metrics):
        m["sim_s"] = result.sim_s
        m["wall_s"] = result.wall_s
        m["scenario"] = {name: float(np.asarray(arr)[b]) for name, arr in values.items()}
    return result, metrics


def _metrics(result: SimResult) -> list[dict[str, Any]]:
    return compute_metrics_batch(result.t_s, result.reference, result.position, result.command, result.segments,
                                 result.joint_names)


def _shard_allocator(arrays: Mapping[str, np.ndarray], lo: int, hi: int) -> Any:
    """The allocator of the shard of columns [lo, hi): views of the parent's shared (N, K, B) traces."""
    def alloc(name: str, shape: tuple[int, ...]) -> np.ndarray:
        view = arrays[name][:, :, lo:hi]
        if view.shape != shape:
            raise RuntimeError(f"shard trace {name}: shape {shape}, shared memory has {view.shape}")
        return view
    return alloc


def _run_sharded(sc: Scenario, values: Mapping[str, np.ndarray], plant: Plant, law: Law, n_workers: int,
                 duration: float) -> tuple[SimResult, list[dict[str, Any]]]:
    """The batch as ``n_workers`` forked processes on contiguous slices of the grid. ``plant`` and ``law``
    (the whole batch's, built by the caller) give the traces' sizes: the parent allocates them in
    anonymous shared memory before forking, and each shard writes its own columns."""
    batch = int(plant.batch or 1)
    n = round(duration / sc.dt_s) + 1
    dims = {"position": len(plant.joint_names), "velocity": len(plant.joint_names),
            "sliding": len(law.diffs), "command": len(plant.input_names)}
    arrays = {name: anonymous_array((n, k, batch)) for name, k in dims.items()}
    bounds = np.linspace(0, batch, n_workers + 1).round().astype(int)
    ctx = multiprocessing.get_context("fork")
    jobs = []
    wall0 = time.perf_counter()
    for lo, hi in itertools.pairwise(bounds.tolist()):
        recv, send = ctx.Pipe(duplex=False)
        shard = {k: np.asarray(v)[lo:hi] for k, v in values.items()}
        alloc = _shard_allocator(arrays, lo, hi)
        proc = ctx.Process(target=_shard_main, args=(sc, shard, hi - lo, duration, alloc, send), daemon=True)
        proc.start()
        send.close()
        jobs.append((proc, recv))
    metrics: list[dict[str, Any]] = []
    first: SimResult | None = None
    errors = []
    for proc, recv in jobs:
        try:
            status, payload = recv.recv()
        except EOFError:
            status, payload = "error", "the shard process ended without a result"
        proc.join()
        if status == "error":
            errors.append(payload)
        else:
            shard_result, shard_metrics = payload
            first = first or shard_result
            metrics.extend(shard_metrics)
    if errors:
        raise RuntimeError("batch shard failed:\n" + "\n".join(errors))
    assert first is not None
    wall = time.perf_counter() - wall0
    ctrl = list(plant.controlled_joints)
    position, velocity = arrays["position"], arrays["velocity"]
    if ctrl != list(range(position.shape[1])):
        position, velocity = position[:, ctrl], velocity[:, ctrl]
    result = replace(first, position=position, velocity=velocity, command=arrays["command"],
                     sliding=arrays["sliding"], wall_s=wall, batch=batch)
    return result, metrics


def _shard_main(sc: Scenario, shard: Mapping[str, np.ndarray], size: int, duration: float, alloc: Any,
                send: Any) -> None:
    """One shard (in a forked process): simulate, write traces to shared memory, send metrics."""
    try:
        sub = _scenario(sc, shard)  # the batch's scenario with every axis cut to the shard
        plant, law, traj = build(sub, batch=size)
        result = simulate(plant, law, traj, duration, sub.dt_s, sub.delay_periods, sub.latency_s, alloc=alloc)
        metrics = _metrics(result)
        # the traces are in shared memory: send only what is small
        light = replace(result, position=np.empty(0), velocity=np.empty(0), command=np.empty(0),
                        sliding=np.empty(0))
        send.send(("ok", (light, metrics)))
    except BaseException:  # report every failure to the parent, which raises it
        send.send(("error", traceback.format_exc()))
    finally:
        send.close()
