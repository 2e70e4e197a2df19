"""Two array backends for the Python implementation of the core (what has no compiled kernel yet).

The compiled kernels (numba) serve the plants (``smc_plant_sim.kernels``: EGR valve,
``smc_plant_sim.sea_kernel``, ``smc_plant_sim.spherical_kernel``), the reaching-law laws on a single joint
(``smc_control.kernels``) and the metrics. The rest (the nominal models the laws use, the multi-joint,
adaptive, PBSMC, PID and backstepping laws, and batches of them) is written once against an ``ops``
namespace: ``SCALAR`` works on Python floats through :mod:`math`, ``ARRAY`` on ``numpy`` arrays of shape
``(B,)`` (a batch of scenarios, one operation for all of them). Arithmetic operators and the builtin
``abs`` work on both; anything else goes through ``ops``. Such code must not branch in Python
on values (``if x > 0``): use ``ops.where``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["ARRAY", "SCALAR", "ArrayOps", "Ops", "ScalarOps", "ops_for"]


class ScalarOps:
    """Operations on Python floats."""

    is_batch = False
    exp = staticmethod(math.exp)
    expm1 = staticmethod(math.expm1)
    cbrt = staticmethod(math.cbrt)
    sqrt = staticmethod(math.sqrt)
    tanh = staticmethod(math.tanh)
    sin = staticmethod(math.sin)
    cos = staticmethod(math.cos)
    atan = staticmethod(math.atan)
    isfinite = staticmethod(math.isfinite)

    @staticmethod
    def sign(x: float) -> float:
        return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)

    @staticmethod
    def clip(x: float, lo: float, hi: float) -> float:
        m = lo if x < lo else x
        return hi if m > hi else m

    @staticmethod
    def where(cond: Any, a: Any, b: Any) -> Any:
        return a if cond else b

    @staticmethod
    def maximum(a: float, b: float) -> float:
        return a if a > b else b

    @staticmethod
    def minimum(a: float, b: float) -> float:
        return a if a < b else b

    @staticmethod
    def full(value: float, like: Any = None) -> float:
        return float(value)


class ArrayOps:
    """Operations on numpy arrays of shape (B,)."""

    is_batch = True
    exp = staticmethod(np.exp)
    expm1 = staticmethod(np.expm1)
    cbrt = staticmethod(np.cbrt)
    sqrt = staticmethod(np.sqrt)
    tanh = staticmethod(np.tanh)
    sin = staticmethod(np.sin)
    cos = staticmethod(np.cos)
    atan = staticmethod(np.arctan)
    isfinite = staticmethod(np.isfinite)
    sign = staticmethod(np.sign)
    where = staticmethod(np.where)
    maximum = staticmethod(np.maximum)
    minimum = staticmethod(np.minimum)

    def __init__(self, batch: int) -> None:
        self.batch = batch

    @staticmethod
    def clip(x: Any, lo: Any, hi: Any) -> Any:
        # np.clip costs several microseconds of Python on small arrays: two ufuncs are cheaper
        return np.minimum(np.maximum(x, lo), hi)

    def full(self, value: Any, like: Any = None) -> np.ndarray:
        return np.broadcast_to(np.asarray(value, dtype=float), (self.batch,)).copy()


Ops = ScalarOps | ArrayOps
SCALAR = ScalarOps()
ARRAY = ArrayOps


def ops_for(batch: int | None) -> Ops:
    """The backend for one scenario (``None``) or a batch of ``batch`` scenarios."""
    if batch is None:
        return SCALAR
    if batch < 1:
        raise ValueError(f"batch = {batch}: must be at least 1")
    return ArrayOps(batch)
