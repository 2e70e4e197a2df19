"""Batches of scenarios as arrays: a grid over plant parameters, conditions, model
mismatch or gains, simulated in one loop over time with (B,) arrays (no Python loop over
scenarios). Axis names are scoped like ``smc sim --param``: ``plant.temperature_c``,
``plant.load_torque_nm``, ``law.k1``, ``config.lambda_per_s``, ``model.sigma1``...
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from smc_control.simulator import Scenario, SimResult, run
from smc_msgs_py.schema import ParameterError

__all__ = ["grid", "run_batch"]

SCOPED = {"plant": "plant_params", "law": "law_params", "model": "model_params", "trajectory": "trajectory_params"}


def grid(axes: Mapping[str, Sequence[float]]) -> dict[str, np.ndarray]:
    """The cartesian product of the axes, each flattened to a (B,) array."""
    names = list(axes)
    combos = list(itertools.product(*(list(axes[n]) for n in names)))
    return {n: np.array([c[i] for c in combos], dtype=float) for i, n in enumerate(names)}


def run_batch(base: Scenario, values: Mapping[str, np.ndarray]) -> tuple[SimResult, list[dict[str, Any]]]:
    """Simulate every scenario of ``values`` (name -> (B,) array) at once; return the batch
    result and each scenario's metrics (plus its axis values)."""
    sizes = {np.asarray(v).shape for v in values.values()}
    if len(sizes) != 1 or len(next(iter(sizes))) != 1:
        raise ParameterError(f"batch axes must be (B,) arrays of one length; got shapes {sorted(sizes)}")
    batch = next(iter(sizes))[0]
    scoped: dict[str, dict[str, Any]] = {k: dict(getattr(base, a)) for k, a in SCOPED.items()}
    for name, arr in values.items():
        scope, dot, bare = name.partition(".")
        if not dot or scope not in SCOPED:
            raise ParameterError(f"batch axis {name!r}: expected SCOPE.NAME with SCOPE in {', '.join(SCOPED)}")
        scoped[scope][bare] = np.asarray(arr, dtype=float)
    changes: dict[str, Any] = {SCOPED[k]: v for k, v in scoped.items()}
    sc = replace(base, **changes)
    result = run(sc, batch=batch)
    metrics = []
    for b in range(batch):
        m = result.metrics(b)
        m.pop("segments", None)
        m["scenario"] = {name: float(np.asarray(arr)[b]) for name, arr in values.items()}
        metrics.append(m)
    return result, metrics
